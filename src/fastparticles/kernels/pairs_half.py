"""The Lennard-Jones forces with each pair computed once (``lj_forces_half``):
the bits of ``pairs.lj_forces`` over the same full list, in blocks of slots
(see the kernel's docstring).  Arguments as in ``pairs``."""

import numpy as np

from .._jit import inline, jit, prange, twin
from ._lanes import box_scalars, lj_factor, separation


@jit
def _first_above(nbr, lo, hi, v):
    """First ``k`` in ``[lo, hi)`` with ``nbr[k] > v`` (``hi`` if none); the
    row ``nbr[lo:hi]`` is ascending."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if nbr[mid] > v:
            hi = mid
        else:
            lo = mid + 1
    return lo


@inline
def _lj_terms(nbr, a, b, xi, yi, zi, x_, y_, z_, box, rc2, s2, c24, gx, gy, gz):
    # g[:, q] = the LJ force on i from j = nbr[a + q] [N], q < b - a.  The
    # partners' positions are copied out first: LLVM vectorises the
    # arithmetic over contiguous arrays, not over indexed loads, and
    # lane-wise IEEE operations give the scalar loop's bits.
    Lx, Ly, Lz, ix, iy, iz = box
    for q in range(b - a):
        j = nbr[a + q]
        gx[q] = x_[j]
        gy[q] = y_[j]
        gz[q] = z_[j]
    for q in range(b - a):
        lx, ly, lz = separation(xi, yi, zi, gx[q], gy[q], gz[q], Lx, Ly, Lz, ix, iy, iz)
        ff = lj_factor(lx * lx + ly * ly + lz * lz, s2, c24, rc2)
        gx[q] = ff * lx
        gy[q] = ff * ly
        gz[q] = ff * lz


@inline
def _add_terms(gx, gy, gz, m, f0, f1, f2, i):
    # f[:, i] += g[:, q] for q < m, in order (a float64 sum)
    fx = f0[i]
    fy = f1[i]
    fz = f2[i]
    for q in range(m):
        fx += gx[q]
        fy += gy[q]
        fz += gz[q]
    f0[i] = fx
    f1[i] = fy
    f2[i] = fz


@twin
def lj_forces_half(xs, ptr, nbr, L, inv_L, rc2, eps, sigma, nblocks, f):
    """:func:`lj_forces` with each pair inside a block of slots computed once.

    The slots are cut into ``nblocks`` runs (one per thread).  A block first
    adds to each of its particles the pairs with a partner before the block
    (the start of its ascending row), from its own side; then it sweeps its
    rows in ascending order, computing each pair ``(i, j > i)`` once: ``g``
    goes to ``i``, and ``-g`` to ``j`` when ``j`` is in the block (else j's
    block computes the pair from its side).  ``-g`` is exactly j's term for
    i (the minimum image of ``-l`` is ``-l``), so each particle still adds
    its pairs to ``f[:, i]`` in ascending partner order: the bits equal
    :func:`lj_forces`' for any ``nblocks`` and thread count.  Needs a
    symmetric list with ascending rows (:func:`.neighbors.build`) and
    float64 (a float32 ``f`` would round each ``-g``: use :func:`lj_forces`).

    Parameters
    ----------
    nblocks : int
        Number of slot blocks, >= 1 (the thread count; 1 when serial).
    (others as :func:`lj_forces`)
    """
    box = box_scalars(L, inv_L)
    n = xs.shape[1]
    nblocks = max(nblocks, 1)  # 0 blocks would add nothing
    for b in prange(nblocks):
        _lj_block(xs, ptr, nbr, box, rc2, sigma * sigma, 24.0 * eps, b * n // nblocks,
                  (b + 1) * n // nblocks, False, f)


@twin
def lj_forces_halflist(xs, ptr, nbr, L, inv_L, rc2, eps, sigma, nblocks, f):
    """:func:`lj_forces_half` over a *half* list (row i holds only the
    ``j > i``, ascending: :func:`.neighbors.build_half`), the same bits.

    A block takes the pairs of its particles with partners before the
    block from the earlier blocks' rows, scanned in ascending row order and
    computed from the particle's side: each particle still adds its pairs
    in ascending partner order, so the bits are :func:`lj_forces`' over the
    full list of the same pairs, for any ``nblocks`` and thread count.
    Arguments as :func:`lj_forces_half`.
    """
    box = box_scalars(L, inv_L)
    n = xs.shape[1]
    nblocks = max(nblocks, 1)
    for b in prange(nblocks):
        _lj_block(xs, ptr, nbr, box, rc2, sigma * sigma, 24.0 * eps, b * n // nblocks,
                  (b + 1) * n // nblocks, True, f)


@jit
def _before_block_rows(xs, ptr, nbr, box, rc2, s2, c24, lo, hi, f):
    # The pairs (p < lo, j in [lo, hi)) of a half list, added to f[:, j]
    # from j's side, p ascending: j's first terms in the full list's order.
    Lx, Ly, Lz, ix, iy, iz = box
    x_ = xs[0]
    y_ = xs[1]
    z_ = xs[2]
    for p in range(lo):
        e = ptr[p + 1]
        if e == ptr[p] or nbr[e - 1] < lo:
            continue
        xp = x_[p]
        yp = y_[p]
        zp = z_[p]
        for k in range(_first_above(nbr, ptr[p], e, lo - 1), e):
            j = nbr[k]
            if j >= hi:
                break
            lx, ly, lz = separation(x_[j], y_[j], z_[j], xp, yp, zp, Lx, Ly, Lz, ix, iy, iz)
            ff = lj_factor(lx * lx + ly * ly + lz * lz, s2, c24, rc2)
            f[0, j] += ff * lx
            f[1, j] += ff * ly
            f[2, j] += ff * lz


@jit
def _lj_block(xs, ptr, nbr, box, rc2, s2, c24, lo, hi, half, f):
    # lj_forces_half (half: lj_forces_halflist) for the slots [lo, hi),
    # writing only f[:, lo:hi]; a function of its own so the parallel copy
    # runs the serial copy's code
    x_ = xs[0]
    y_ = xs[1]
    z_ = xs[2]
    f0 = f[0]
    f1 = f[1]
    f2 = f[2]
    m = 0
    for i in range(lo, hi):
        m = max(m, ptr[i + 1] - ptr[i])
    g = np.empty((3, m), xs.dtype)
    gx = g[0]
    gy = g[1]
    gz = g[2]
    if half:  # partners before the block: in the earlier rows
        _before_block_rows(xs, ptr, nbr, box, rc2, s2, c24, lo, hi, f)
    else:  # partners before the block, from i's side
        for i in range(lo, hi):
            a = ptr[i]
            e = _first_above(nbr, a, ptr[i + 1], lo - 1)
            _lj_terms(nbr, a, e, x_[i], y_[i], z_[i], x_, y_, z_, box, rc2, s2, c24, gx, gy, gz)
            _add_terms(gx, gy, gz, e - a, f0, f1, f2, i)
    for i in range(lo, hi):  # partners after i: each pair once
        end = ptr[i + 1]
        a = ptr[i] if half else _first_above(nbr, ptr[i], end, i)
        _lj_terms(nbr, a, end, x_[i], y_[i], z_[i], x_, y_, z_, box, rc2, s2, c24, gx, gy, gz)
        for q in range(_first_above(nbr, a, end, hi - 1) - a):  # j in this block
            j = nbr[a + q]
            f0[j] -= gx[q]
            f1[j] -= gy[q]
            f2[j] -= gz[q]
        _add_terms(gx, gy, gz, end - a, f0, f1, f2, i)
