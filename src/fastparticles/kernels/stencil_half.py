"""The half Verlet list: each pair once, in the row of its lower index.

For a caller that keeps its particles in the cell order of a grid (the
pair stage's slots): slot ``s`` was stored under the cell it was in at the
last sort, so the slots of cell ``c`` are ``start[c]:start[c + 1]`` and the
cells' slot ranges ascend with the cells' linear index.  The particles are
searched *in those cells*, not in the cells they are in now, so no binning
pass runs and the partners ``j > i`` of slot ``i`` are exactly those in the
cells after its own (in linear order) and after it in its own cell: only
that half of the stencil is searched, and the rows come out ascending with
no sort.  Since a particle may have left its cell by up to ``shift`` (the
largest displacement since the sort), a cell is searched when its nearest
point is within ``cutoff + skin + shift``; the pair test itself uses the
positions now, so the list holds exactly the pairs ``j > i`` with
``r^2 < (cutoff + skin)^2``: the upper part of the full list's rows
(``kernels.stencil``) for the same positions.
"""

import numpy as np

from .._jit import jit, prange, twin
from ._lanes import box_scalars, separation
from .cells import CELL_MARGIN
from .stencil import CHUNK, _axis_gaps, _axis_ranges, _count_cell, _gap_scratch, _pick


@jit
def _fill_run(xi, yi, zi, x_, y_, z_, a, b, Lx, Ly, Lz, ix, iy, iz, rl2, out, base, k, limit):
    # Write the hits among slots a..b-1 from out[base + k] on, as
    # stencil._fill_cell (branch-free; a full row goes on counting).
    for s in range(a, b):
        lx, ly, lz = separation(xi, yi, zi, x_[s], y_[s], z_[s], Lx, Ly, Lz, ix, iy, iz)
        if k < limit:
            out[base + k] = s
        k += lx * lx + ly * ly + lz * lz < rl2
    return k


@jit
def _scan_half(i, xc, origin, inv_size, start, ncell, periodic, reach, L, inv_L, rl2, rlw,
               far2, out, base, limit, G):
    # The partners j > i of slot i: count (limit < 0) or write them, as
    # stencil._scan but over the cells after i's own only (whole planes and
    # rows of cells whose slots all precede i are skipped before any test)
    # and with the cells searched out to ``rlw`` (the list's range plus the
    # largest displacement since the sort), each x-run trimmed to the cells
    # within ``far2[c]`` (the range plus the cell's own largest move,
    # squared): a cell whose particles moved less is searched less far.
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    px, py, pz = periodic[0], periodic[1], periodic[2]
    xi = xc[0, i]
    yi = xc[1, i]
    zi = xc[2, i]
    tx, xa0, xb0, xa1, xb1, xa2, xb2 = _axis_ranges(xi, origin[0], inv_size[0], nx, px, reach[0])
    ty, ya0, yb0, ya1, yb1, ya2, yb2 = _axis_ranges(yi, origin[1], inv_size[1], ny, py, reach[1])
    tz, za0, zb0, za1, zb1, za2, zb2 = _axis_ranges(zi, origin[2], inv_size[2], nz, pz, reach[2])
    W = G.shape[0] // 3
    _axis_gaps(tx, nx, px, 1.0 / inv_size[0] if nx > 1 else 0.0, xa0, xb0, xa1, xb1, xa2, xb2,
               G, 0)
    _axis_gaps(ty, ny, py, 1.0 / inv_size[1] if ny > 1 else 0.0, ya0, yb0, ya1, yb1, ya2, yb2,
               G, W)
    _axis_gaps(tz, nz, pz, 1.0 / inv_size[2] if nz > 1 else 0.0, za0, zb0, za1, zb1, za2, zb2,
               G, 2 * W)
    far = np.float64(rlw) * np.float64(rlw) * (1 + 16 * CELL_MARGIN)
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    x_ = xc[0]
    y_ = xc[1]
    z_ = xc[2]
    write = limit >= 0
    first = i + 1  # the first slot that may be listed
    k = 0
    kz = 2 * W
    for rz in range(3):
        for qz in range(_pick(rz, za0, za1, za2), _pick(rz, zb0, zb1, zb2)):
            gz = G[kz]
            kz += 1
            if gz > far or start[(qz + 1) * ny * nx] <= first:
                continue
            ky = W
            for ry in range(3):
                for qy in range(_pick(ry, ya0, ya1, ya2), _pick(ry, yb0, yb1, yb2)):
                    gzy = gz + G[ky]
                    ky += 1
                    by = (qz * ny + qy) * nx
                    if gzy > far or start[by + nx] <= first:
                        continue
                    kx = 0
                    for rx in range(3):
                        qa = _pick(rx, xa0, xa1, xa2)
                        qb = _pick(rx, xb0, xb1, xb2)
                        ka = kx
                        kx += qb - qa
                        while qa < qb and gzy + G[ka] > far2[by + qa]:
                            qa += 1
                            ka += 1
                        kb = ka + (qb - qa) - 1
                        while qa < qb and gzy + G[kb] > far2[by + qb - 1]:
                            qb -= 1
                            kb -= 1
                        if qa == qb:
                            continue
                        a = max(start[by + qa], first)
                        b = start[by + qb]
                        if a >= b:
                            continue
                        if write:
                            k = _fill_run(xi, yi, zi, x_, y_, z_, a, b, Lx, Ly, Lz, ix, iy, iz,
                                          rl2, out, base, k, limit)
                        else:
                            k += _count_cell(-1, xi, yi, zi, x_, y_, z_, a, b, Lx, Ly, Lz, ix,
                                             iy, iz, rl2)
    return k


@twin
def half_count(xc, origin, inv_size, start, ncell, periodic, reach, L, inv_L, rl2, rlw, far2,
               cnt):
    """Pass 1 of the half list: ``cnt[i]`` (N,) int64, the partners ``j > i``.

    Parameters as :func:`half_fill`, less ``ptr`` and ``nbr``.
    """
    empty = np.zeros(0, np.int32)
    n = xc.shape[1]
    for c in prange((n + CHUNK - 1) // CHUNK):  # each chunk writes its own counts
        G = _gap_scratch(reach)
        for i in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            cnt[i] = _scan_half(i, xc, origin, inv_size, start, ncell, periodic, reach, L,
                                inv_L, rl2, rlw, far2, empty, 0, -1, G)


@twin
def half_fill(xc, origin, inv_size, start, ncell, periodic, reach, L, inv_L, rl2, rlw, far2,
              ptr, nbr, cnt):
    """Pass 2 of the half list: row ``i`` holds every ``j > i`` with
    ``r^2 < rl2``, ascending, and ``cnt[i]`` its length.

    Parameters
    ----------
    xc : ndarray, shape (3, N)
        Positions now [m], slot ``s`` stored under the cell of ``start``.
    origin, inv_size : ndarray of float64, shape (3,)
        The grid (:func:`.cells.cell_ids`).
    start : ndarray of int64, shape (ncell.prod() + 1,)
        Slots of cell ``c``: ``start[c]:start[c + 1]`` (the sort's).
    ncell : ndarray of int64, shape (3,)
    periodic : ndarray of bool, shape (3,)
    reach : ndarray of int64, shape (3,)
        Cells searched on each side per axis, for the range ``rlw``
        (:func:`.cells.reach`).
    L, inv_L : ndarray, shape (3,)
        Box lengths [m] and inverses [1/m], 0 on free axes.
    rl2 : float
        ``(cutoff + skin)^2`` [m^2]: pairs with ``r^2 < rl2`` are listed.
    rlw : float
        ``cutoff + skin`` plus the largest displacement of a particle
        since it was stored under its cell [m].
    far2 : ndarray of float64, shape (ncell.prod(),)
        Per cell, the squared distance [m^2] within which its particles
        are searched: ``(cutoff + skin + d)^2`` with ``d`` the largest
        displacement of its particles, and a margin
        (:func:`search_radii`).
    ptr : ndarray of int64, shape (N + 1,)
        Row ``i`` goes to ``nbr[ptr[i]:ptr[i + 1]]``: the prefix sum of
        :func:`half_count` (exact), or of guessed capacities, where a longer
        row keeps its first ``ptr[i + 1] - ptr[i]`` entries.
    nbr : ndarray of int32, shape (ptr[N],)
        Out: the partners ``j > i`` of i.
    cnt : ndarray of int64, shape (N,)
        Out: the true length of each row.
    """
    n = xc.shape[1]
    for c in prange((n + CHUNK - 1) // CHUNK):
        G = _gap_scratch(reach)
        for i in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            cnt[i] = _scan_half(i, xc, origin, inv_size, start, ncell, periodic, reach, L,
                                inv_L, rl2, rlw, far2, nbr, ptr[i], ptr[i + 1] - ptr[i], G)


@twin
def half_fill_rows(xc, origin, inv_size, start, ncell, periodic, reach, L, inv_L, rl2, rlw,
                   far2, rows, ptr, nbr):
    """:func:`half_fill` of the rows ``rows`` (int64) only, into exact
    ``ptr``: the rows that did not fit their guessed capacity."""
    for r in prange(rows.shape[0]):
        i = rows[r]
        _scan_half(i, xc, origin, inv_size, start, ncell, periodic, reach, L, inv_L, rl2, rlw,
                   far2, nbr, ptr[i], ptr[i + 1] - ptr[i], _gap_scratch(reach))


@twin
def compact_fitting(buf, off, ptr, nbr):
    """``nbr[ptr[i]:ptr[i + 1]] = buf[off[i]:...]`` for each row that fit
    its capacity ``off[i + 1] - off[i]`` (the others are filled again)."""
    for i in prange(ptr.shape[0] - 1):
        a = ptr[i]
        m = ptr[i + 1] - a
        if m <= off[i + 1] - off[i]:
            o = off[i]
            for k in range(m):
                nbr[a + k] = buf[o + k]


@twin
def search_radii(xs, xs0, order, start, L, inv_L, rl, far2):
    """Per cell, ``far2[c] = (rl + d_c)^2`` with a margin, ``d_c`` [m] the
    largest displacement since ``xs0`` of the particles stored in cell
    ``c`` (slots ``start[c]:start[c + 1]``, slot ``s`` the particle
    ``order[s]`` of ``xs``, ``xs0``: the caller's order, minimum image);
    returns the largest ``d_c``.  Each cell writes its own entry."""
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    ntot = start.shape[0] - 1
    dmax = np.zeros(ntot)
    for c in prange(ntot):
        m = 0.0
        for s in range(start[c], start[c + 1]):
            p = order[s]
            dx, dy, dz = separation(xs[0, p], xs[1, p], xs[2, p], xs0[0, p], xs0[1, p],
                                    xs0[2, p], Lx, Ly, Lz, ix, iy, iz)
            m = max(m, np.float64(dx * dx + dy * dy + dz * dz))
        d = np.sqrt(m)
        dmax[c] = d
        far2[c] = (rl + d) * (rl + d) * (1 + 16 * CELL_MARGIN)
    return dmax.max() if ntot > 0 else 0.0
