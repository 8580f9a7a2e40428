"""The neighbour search's passes over a grid of cells (``kernels.neighbors``
has the pipeline): the stencil of each particle (the cells within ``reach``
cells per axis, as ascending ranges, skipping those beyond the list's range),
the count pass, the fill pass (two-pass and one-pass into rows of a guessed
capacity) and the row compaction.  Each particle's row is written only by
its own iteration, in a fixed order: the same list for any thread count.
"""

import numpy as np

from .._jit import jit, prange, twin
from ._lanes import box_scalars, separation
from .cells import CELL_MARGIN, axis_cell


@jit
def _axis_ranges(x, o, inv, n, per, m):
    # Along one axis: the position t in cell units (cells.axis_cell, as in
    # cell_ids) and the cells within ``m`` of the particle's cell as three
    # half-open ranges [a, b), disjoint and ascending (so the cells are
    # visited in ascending order and never twice, also when the periodic
    # stencil wraps or the axis has fewer than 2 m + 1 cells).
    t, c = axis_cell(x, o, inv, n, per)
    if per:
        if 2 * m + 1 >= n:
            return t, 0, n, 0, 0, 0, 0
        lo = c - m
        hi = c + m + 1
        return (t, 0, max(hi - n, 0), max(lo, 0), min(hi, n), n + lo if lo < 0 else n, n)
    return t, 0, 0, max(c - m, 0), min(c + m + 1, n), n, n


@jit
def _gap(t, q, n, per):
    # Distance in cell units from t to cell q (0 inside it), never more than
    # the distance to any particle binned there: on a free axis the first
    # and last cells also hold the particles beyond the grid (clamped), so
    # they are open outwards; on a periodic axis, the nearest image.
    if n == 1:
        return 0.0
    if per:
        g = max(max(q - t, t - q - 1.0), 0.0)
        g1 = max(max(q + n - t, t - q - n - 1.0), 0.0)
        g2 = max(max(q - n - t, t - q + n - 1.0), 0.0)
        return min(min(g, g1), g2)
    g = 0.0
    if q > 0 and q - t > g:
        g = q - t
    if q < n - 1 and t - q - 1.0 > g:
        g = t - q - 1.0
    return g


@jit
def _pick(k, a0, a1, a2):
    if k == 0:
        return a0
    if k == 1:
        return a1
    return a2


@jit
def _count_cell(si, xi, yi, zi, x_, y_, z_, a, b, Lx, Ly, Lz, ix, iy, iz, rl2):
    # Hits among slots a..b-1 (not si): a branch-free integer reduction,
    # which the compiler vectorises (no float reassociation involved).
    k = 0
    for s in range(a, b):
        lx, ly, lz = separation(xi, yi, zi, x_[s], y_[s], z_[s], Lx, Ly, Lz, ix, iy, iz)
        k += (lx * lx + ly * ly + lz * lz < rl2) & (s != si)
    return k


@jit
def _fill_cell(si, xi, yi, zi, x_, y_, z_, a, b, order, Lx, Ly, Lz, ix, iy, iz, rl2, out, base,
               k, limit):
    # Write the hits among slots a..b-1 (not si) from out[base + k] on:
    # every candidate is stored in the next free slot and k advances only on
    # a hit (no branch to mispredict); a full row (``limit`` entries) takes
    # no more stores but goes on counting: k ends as the row's true length.
    for s in range(a, b):
        lx, ly, lz = separation(xi, yi, zi, x_[s], y_[s], z_[s], Lx, Ly, Lz, ix, iy, iz)
        if k < limit:
            out[base + k] = order[s]
        k += (lx * lx + ly * ly + lz * lz < rl2) & (s != si)
    return k


@jit
def _axis_gaps(t, n, per, size, a0, b0, a1, b1, a2, b2, G, o):
    # G[o + k] = the squared distance [m^2] from t to the k-th cell of the
    # three ranges (in their order): computed once per particle, so the
    # stencil loops below only look them up.
    k = o
    for r in range(3):
        for q in range(_pick(r, a0, a1, a2), _pick(r, b0, b1, b2)):
            g = _gap(t, q, n, per) * size
            G[k] = g * g
            k += 1


@jit
def _scan(si, xc, origin, inv_size, order, start, ncell, periodic, reach, L, inv_L, rl2, out,
          base, limit, G):
    # Visit the cells within ``reach`` cells per axis of the particle in
    # slot si (z, y, x ascending) and test each particle in them; count
    # (``limit < 0``), or write the ``limit`` hits (pass 1's count) to
    # ``out[base:base + limit]``.  The count and fill passes share this code
    # so they agree exactly on which pairs are in.  Positions are read from
    # the cell-ordered copy ``xc`` (slot s holds particle order[s]): a
    # cell's particles are contiguous there, and the same values give the
    # same distances as the caller's array.  ``G``: scratch of
    # ``3 * (2 * max(reach) + 1)`` (the cells' squared gaps per axis).
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    px, py, pz = periodic[0], periodic[1], periodic[2]
    xi = xc[0, si]
    yi = xc[1, si]
    zi = xc[2, si]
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
    # A cell whose nearest point is beyond the list's range is skipped (the
    # corner and edge cells, often): the margin keeps a cell that rounding
    # could put a listed pair in.
    far = np.float64(rl2) * (1 + 16 * CELL_MARGIN)
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    x_ = xc[0]
    y_ = xc[1]
    z_ = xc[2]
    write = limit >= 0
    k = 0
    kz = 2 * W
    for rz in range(3):
        for qz in range(_pick(rz, za0, za1, za2), _pick(rz, zb0, zb1, zb2)):
            gz = G[kz]
            kz += 1
            if gz > far:
                continue
            ky = W
            for ry in range(3):
                for qy in range(_pick(ry, ya0, ya1, ya2), _pick(ry, yb0, yb1, yb2)):
                    gzy = gz + G[ky]
                    ky += 1
                    if gzy > far:
                        continue
                    by = (qz * ny + qy) * nx
                    # Along x the cells of a range are consecutive, so are
                    # their particles: one run per range, trimmed at both
                    # ends to the cells within reach (the gap grows away
                    # from the particle, so those form one sub-range).
                    kx = 0
                    for rx in range(3):
                        qa = _pick(rx, xa0, xa1, xa2)
                        qb = _pick(rx, xb0, xb1, xb2)
                        ka = kx
                        kx += qb - qa
                        while qa < qb and gzy + G[ka] > far:
                            qa += 1
                            ka += 1
                        kb = ka + (qb - qa) - 1
                        while qa < qb and gzy + G[kb] > far:
                            qb -= 1
                            kb -= 1
                        if qa == qb:
                            continue
                        a = start[by + qa]
                        b = start[by + qb]
                        if write:
                            k = _fill_cell(si, xi, yi, zi, x_, y_, z_, a, b, order, Lx, Ly, Lz,
                                           ix, iy, iz, rl2, out, base, k, limit)
                        else:
                            k += _count_cell(si, xi, yi, zi, x_, y_, z_, a, b, Lx, Ly, Lz, ix,
                                             iy, iz, rl2)
    return k


@jit
def _sort_row(nbr, a, b):
    # The row is at most 27 ascending runs (one per cell, index order within
    # a cell), and cells are visited in ascending linear order: when the
    # particles are stored in cell order it is sorted already but for the
    # periodic wrap.  Insertion sort is linear on such rows and needs no
    # memory; a long, badly mixed row (a dense cluster over several cells)
    # goes to the library sort, O(n log n).
    for k in range(a + 1, b):
        v = nbr[k]
        m = k - 1
        if nbr[m] <= v:
            continue
        if b - a > 512:
            nbr[a:b] = np.sort(nbr[a:b])
            return
        while m >= a and nbr[m] > v:
            nbr[m + 1] = nbr[m]
            m -= 1
        nbr[m + 1] = v


#: Particles per parallel iteration of the search passes: each iteration
#: allocates ``_scan``'s scratch once.
CHUNK = 64


@jit
def _gap_scratch(reach):
    return np.empty(3 * (2 * max(reach[0], max(reach[1], reach[2])) + 1))


@twin
def neighbor_count(xc, origin, inv_size, order, start, ncell, periodic, reach, L, inv_L, rl2,
                   cnt):
    """Pass 1: number of neighbours of each particle, ``cnt`` (N,) int64.

    Parameters are those of :func:`neighbor_fill`, less ``ptr`` and ``nbr``.
    """
    empty = np.zeros(0, np.int32)
    n = xc.shape[1]
    # Particles taken cell by cell: neighbouring iterations read the same
    # cells.  Each iteration writes only its own particles' counts (order is
    # a permutation).
    for c in prange((n + CHUNK - 1) // CHUNK):
        G = _gap_scratch(reach)
        for si in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            cnt[order[si]] = _scan(si, xc, origin, inv_size, order, start, ncell, periodic,
                                   reach, L, inv_L, rl2, empty, 0, -1, G)


@twin
def neighbor_fill(xc, origin, inv_size, order, start, ncell, periodic, reach, L, inv_L, rl2,
                  ptr, nbr):
    """Pass 2: the full neighbor list, ``j`` ascending per particle.

    Parameters
    ----------
    xc : ndarray, shape (3, N)
        Positions [m] in cell order, ``xc[:, s] = xs[:, order[s]]``
        (:func:`gather`).
    origin, inv_size : ndarray of float64, shape (3,)
        The grid, as given to :func:`cell_ids`.
    order, start : ndarray of int64
        From :func:`counting_sort`.
    ncell : ndarray of int64, shape (3,)
        Cells per axis.
    periodic : ndarray of bool, shape (3,)
    reach : ndarray of int64, shape (3,)
        Cells searched on each side of a particle's cell per axis
        (:func:`.cells.reach`: 1 when the cells are at least ``cutoff +
        skin`` wide).
    L, inv_L : ndarray, shape (3,)
        Box lengths [m] and inverses [1/m], 0 on free axes.
    rl2 : float
        ``(cutoff + skin)^2`` [m^2]; pairs with ``r^2 < rl2`` are listed.
    ptr : ndarray of int64, shape (N + 1,)
        Row pointers (prefix sum of :func:`neighbor_count`).
    nbr : ndarray of int32, shape (ptr[N],)
        Out: neighbours of i in ``nbr[ptr[i]:ptr[i + 1]]``, ascending.
    """
    n = xc.shape[1]
    for c in prange((n + CHUNK - 1) // CHUNK):
        G = _gap_scratch(reach)
        for si in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            i = order[si]
            a = ptr[i]
            b = ptr[i + 1]
            _scan(si, xc, origin, inv_size, order, start, ncell, periodic, reach, L, inv_L, rl2,
                  nbr, a, b - a, G)
            _sort_row(nbr, a, b)


@twin
def neighbor_fill_capped(xc, origin, inv_size, order, start, ncell, periodic, reach, L, inv_L,
                         rl2, cap, buf, cnt):
    """One-pass fill: row i into ``buf[i * cap:(i + 1) * cap]`` (at most
    ``cap`` entries) and its true length into ``cnt[i]``; the caller checks
    ``cnt.max() <= cap`` and compacts (:func:`compact_rows`).  Parameters
    as :func:`neighbor_fill`."""
    n = xc.shape[1]
    for c in prange((n + CHUNK - 1) // CHUNK):
        G = _gap_scratch(reach)
        for si in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            i = order[si]
            cnt[i] = _scan(si, xc, origin, inv_size, order, start, ncell, periodic, reach, L,
                           inv_L, rl2, buf, i * cap, cap, G)


@twin
def compact_rows(buf, cap, ptr, nbr):
    """``nbr[ptr[i]:ptr[i + 1]] = buf[i * cap:...]``, each row then sorted
    (a linear check when it is sorted already)."""
    for i in prange(ptr.shape[0] - 1):
        a = ptr[i]
        m = ptr[i + 1] - a
        for k in range(m):
            nbr[a + k] = buf[i * cap + k]
        _sort_row(nbr, a, a + m)
