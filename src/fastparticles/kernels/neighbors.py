"""Cell lists and a Verlet neighbor list, free or periodic on each axis.

The pipeline of :func:`build`:

1. ``extent``: one pass for the particles' bounding box and a finite check
   (NaN or inf positions are refused before any grid is sized from them).
2. The grid is sized in Python (scalars only): cell size at least
   ``cutoff + skin``; on a free axis the grid spans the particles' actual
   extent, on a periodic axis exactly the box (``floor(L / (cutoff + skin))``
   cells, at least 1).  The total cell count is capped (default ``N``, at
   most 2**24): when the particles are sparse or a few are far away, the cell
   size grows instead, so memory stays O(N) and empty space costs nothing.
3. ``cell_ids`` (parallel), then ``counting_sort``: count per cell, exclusive
   prefix sum, scatter.  The scatter is serial and in particle index order,
   so the sort is stable and the order within a cell is the particles' index
   order, for any thread count.  It is O(N) with one pass of random
   increments: against the neighbor passes (27 cells x about 18 particles
   per cell of distance tests per particle in an LJ liquid) it is well under
   1% of the build (0.1 ms of about 200 ms at N = 32,000, measured), so a
   parallel per-block count was not worth its O(blocks x cells) memory.
   ``gather`` then copies the positions into cell order, so the neighbor
   passes read each cell's particles from contiguous memory.
4. ``neighbor_count`` (parallel), a prefix sum (so the list's size is known
   before it is filled), ``neighbor_fill`` (parallel): a *full* list, each
   particle lists every ``j != i`` with ``r^2 < (cutoff + skin)^2``, ``j``
   ascending.  Of the 27 neighbouring cells, those whose nearest point is
   beyond ``cutoff + skin`` from the particle are skipped (about a quarter
   of the distance tests in a liquid).  Rows come out sorted when the
   particles are stored in cell order; else an insertion sort (the library
   sort for long rows) sorts them.  Pair kernels then sum each particle's
   pairs in a fixed order
   that depends only on the set of pairs: the bits do not depend on the
   thread count, the cell size or the skin.

Distances use the minimum image on periodic axes, ``l -= L * rint(l / L)``,
written with the precomputed ``1/L`` as ``l - L * rint(l * inv_L)``; on free
axes ``L = inv_L = 0``, which leaves ``l`` unchanged (``l - 0 * 0 = l``) so
one branch-free expression serves both.  It is valid while
``cutoff + skin <= L / 2`` (checked by :func:`build`).

Locality: ``NeighborList.order`` is the cell-order permutation (particles
listed cell by cell).  A caller may keep its particles internally in that
order for cache locality; arrays the user sees must keep the user's order,
so the caller maps back (``x_user[order] = x_internal``).
"""

import math

import numpy as np

from .._jit import jit, prange, twin

#: Relative margin on the cell size: the cell of a particle is computed in
#: float64 from its position, the pair test in the positions' dtype; with
#: the cell a little larger than ``cutoff + skin`` a pair that passes the
#: test is never two cells apart, even with float32 rounding.
CELL_MARGIN = 1e-6

#: Upper bound on the number of cells, whatever the particle count.
MAX_CELLS = 1 << 24


# --- small kernels ---------------------------------------------------------

@jit
def extent(xs):
    """Bounding box of finite positions; ``ok`` False if any is NaN or inf.

    Parameters
    ----------
    xs : ndarray, shape (3, N)
        Positions [m].

    Returns
    -------
    ok : bool
        All positions finite.
    mins, maxs : ndarray of float64, shape (3,)
        Per-axis minimum and maximum [m] (0 when N = 0; meaningless if not ok).
    """
    n = xs.shape[1]
    mins = np.zeros(3)
    maxs = np.zeros(3)
    ok = True
    for a in range(3):
        lo = np.inf
        hi = -np.inf
        for i in range(n):
            v = np.float64(xs[a, i])
            if not (abs(v) < np.inf):  # NaN compares False: caught too
                ok = False
                break
            if v < lo:
                lo = v
            if v > hi:
                hi = v
        if not ok:
            break
        if n > 0:
            mins[a] = lo
            maxs[a] = hi
    return ok, mins, maxs


@twin
def wrap(xs, lo, hi, periodic):
    """Wrap positions into the box on periodic axes, in place.

    ``x -= L * floor((x - lo) / L)`` with ``L = hi - lo``.  Rounding may
    leave a coordinate equal to ``hi``; the cell lists tolerate that.

    Parameters
    ----------
    xs : ndarray, shape (3, N)
        Positions [m], modified in place.
    lo, hi : ndarray, shape (3,)
        Box corners [m].
    periodic : ndarray of bool, shape (3,)
        Which axes wrap; the others are left untouched.
    """
    for a in range(3):
        if periodic[a]:
            o = lo[a]
            L = hi[a] - lo[a]
            for i in prange(xs.shape[1]):
                xs[a, i] -= L * np.floor((xs[a, i] - o) / L)


@jit
def min_image(l, L, inv_L):
    """Minimum-image component: ``l - L * rint(l / L)``; identity when
    ``L = inv_L = 0`` (a free axis).  Every kernel uses this one expression
    so the list's test and the pair kernels' test agree bit for bit."""
    return l - L * np.rint(l * inv_L)


@jit
def moved_beyond(xs, xs0, L, inv_L, half_skin):
    """True when any particle moved more than ``half_skin`` since ``xs0``.

    Displacements use the minimum image on periodic axes (``L``, ``inv_L``
    as in :func:`min_image`).  A NaN displacement counts as moved, so a blown
    up state triggers a rebuild, and the rebuild's finite check reports it.

    Parameters
    ----------
    xs, xs0 : ndarray, shape (3, N)
        Positions now and at the build [m].
    L, inv_L : ndarray, shape (3,)
        Box lengths [m] and their inverses [1/m]; 0 on free axes.
    half_skin : float
        Half the skin [m].
    """
    h2 = half_skin * half_skin
    Lx, Ly, Lz = L[0], L[1], L[2]
    ix, iy, iz = inv_L[0], inv_L[1], inv_L[2]
    for i in range(xs.shape[1]):
        dx = min_image(xs[0, i] - xs0[0, i], Lx, ix)
        dy = min_image(xs[1, i] - xs0[1, i], Ly, iy)
        dz = min_image(xs[2, i] - xs0[2, i], Lz, iz)
        if not (dx * dx + dy * dy + dz * dz <= h2):
            return True
    return False


@jit
def _axis_cell(x, o, inv, n, per):
    # Cell coordinate along one axis, in float64; on periodic axes the
    # position is wrapped on the fly, so unwrapped input is binned right.
    t = (np.float64(x) - o) * inv
    if per:
        t -= n * np.floor(t / n)
    c = int(t) if t > 0 else 0
    return c if c < n else n - 1


@twin
def cell_ids(xs, origin, inv_size, ncell, periodic, cid):
    """Linear cell index of each particle, ``(cz * ny + cy) * nx + cx``.

    Parameters
    ----------
    xs : ndarray, shape (3, N)
        Positions [m] (finite).
    origin : ndarray of float64, shape (3,)
        Grid corner [m] (box ``lo`` on periodic axes).
    inv_size : ndarray of float64, shape (3,)
        Inverse cell size [1/m] (0 on an axis of zero extent).
    ncell : ndarray of int64, shape (3,)
        Cells per axis.
    periodic : ndarray of bool, shape (3,)
    cid : ndarray of int64, shape (N,)
        Out: cell of each particle.
    """
    ox, oy, oz = origin[0], origin[1], origin[2]
    sx, sy, sz = inv_size[0], inv_size[1], inv_size[2]
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    px, py, pz = periodic[0], periodic[1], periodic[2]
    for i in prange(xs.shape[1]):
        cx = _axis_cell(xs[0, i], ox, sx, nx, px)
        cy = _axis_cell(xs[1, i], oy, sy, ny, py)
        cz = _axis_cell(xs[2, i], oz, sz, nz, pz)
        cid[i] = (cz * ny + cy) * nx + cx


@jit
def counting_sort(cid, ntot, order, start):
    """Stable counting sort of particles by cell.

    Parameters
    ----------
    cid : ndarray of int64, shape (N,)
        Cell of each particle, in ``[0, ntot)``.
    ntot : int
        Number of cells.
    order : ndarray of int64, shape (N,)
        Out: particle indices cell by cell, index order within a cell.
    start : ndarray of int64, shape (ntot + 1,)
        Out: ``order[start[c]:start[c + 1]]`` are the particles of cell c.
    """
    for c in range(ntot + 1):
        start[c] = 0
    for i in range(cid.shape[0]):
        start[cid[i] + 1] += 1
    for c in range(ntot):
        start[c + 1] += start[c]
    # Scatter in index order with a running cursor per cell (kept in the
    # first slots' counts: cursor c = start[c] + placed so far).
    fill = start[:ntot].copy()
    for i in range(cid.shape[0]):
        c = cid[i]
        order[fill[c]] = i
        fill[c] += 1


@jit
def _axis_stencil(x, o, inv, n, per):
    # Along one axis: the particle's cell, the distinct neighbouring cells
    # (ascending; never the same cell twice when the axis has fewer than 3
    # cells) and the gap [m] from the particle to each of them (0 for its
    # own cell).  The cell is computed exactly as in ``_axis_cell``.
    t = (np.float64(x) - o) * inv
    if per:
        t -= n * np.floor(t / n)
    c = int(t) if t > 0 else 0
    if c >= n:
        c = n - 1
    if n == 1:
        return 1, c, c, c, 0.0, 0.0, 0.0
    f = min(max(t - c, 0.0), 1.0)
    size = 1.0 / inv  # n >= 2: a finite, positive extent
    gl = f * size
    gr = (1.0 - f) * size
    if per:
        if n >= 3:
            if c == 0:
                return 3, 0, 1, n - 1, 0.0, gr, gl
            if c == n - 1:
                return 3, 0, n - 2, n - 1, gr, gl, 0.0
            return 3, c - 1, c, c + 1, gl, 0.0, gr
        g = min(gl, gr)  # two cells: the other one is on both sides
        if c == 0:
            return 2, 0, 1, 1, 0.0, g, 0.0
        return 2, 0, 1, 1, g, 0.0, 0.0
    if c == 0:
        return 2, 0, 1, 1, 0.0, gr, 0.0
    if c == n - 1:
        return 2, c - 1, c, c, gl, 0.0, 0.0
    return 3, c - 1, c, c + 1, gl, 0.0, gr


@jit
def _pick(k, a0, a1, a2):
    if k == 0:
        return a0
    if k == 1:
        return a1
    return a2


@jit
def _scan(si, i, xc, origin, inv_size, order, start, ncell, periodic, L, inv_L, rl2, out,
          base, limit):
    # Visit particle i's neighbouring cells (z, y, x ascending) and test each
    # particle in them; count (``limit < 0``), or write the ``limit`` hits
    # (pass 1's count) to ``out[base:base + limit]``.  The count and fill
    # passes share this code so they agree exactly on which pairs are in.
    # Positions are read from the cell-ordered copy ``xc`` (slot s holds
    # particle order[s]; i is in slot si): a cell's particles are contiguous
    # there, whatever the caller's order, and the same values give the same
    # distances as ``xs``.
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    xi = xc[0, si]
    yi = xc[1, si]
    zi = xc[2, si]
    kx, x0, x1, x2, gx0, gx1, gx2 = _axis_stencil(xi, origin[0], inv_size[0], nx, periodic[0])
    ky, y0, y1, y2, gy0, gy1, gy2 = _axis_stencil(yi, origin[1], inv_size[1], ny, periodic[1])
    kz, z0, z1, z2, gz0, gz1, gz2 = _axis_stencil(zi, origin[2], inv_size[2], nz, periodic[2])
    # A cell whose nearest point is beyond the list's range is skipped (the
    # corner and edge cells, often): the margin keeps a cell that rounding
    # could put a listed pair in.
    far = np.float64(rl2) * (1 + 16 * CELL_MARGIN)
    Lx, Ly, Lz = L[0], L[1], L[2]
    ix, iy, iz = inv_L[0], inv_L[1], inv_L[2]
    x_ = xc[0]
    y_ = xc[1]
    z_ = xc[2]
    write = limit >= 0
    k = 0
    if limit == 0:
        return 0
    for pz in range(kz):
        bz = _pick(pz, z0, z1, z2) * ny
        g = _pick(pz, gz0, gz1, gz2)
        gz = g * g
        for py in range(ky):
            by = (bz + _pick(py, y0, y1, y2)) * nx
            g = _pick(py, gy0, gy1, gy2)
            gzy = gz + g * g
            if gzy > far:
                continue
            for px in range(kx):
                g = _pick(px, gx0, gx1, gx2)
                if gzy + g * g > far:
                    continue
                cc = by + _pick(px, x0, x1, x2)
                for s in range(start[cc], start[cc + 1]):
                    if s == si:
                        continue
                    lx = min_image(xi - x_[s], Lx, ix)
                    ly = min_image(yi - y_[s], Ly, iy)
                    lz = min_image(zi - z_[s], Lz, iz)
                    hit = lx * lx + ly * ly + lz * lz < rl2
                    if write:
                        # Store every candidate in the next free slot and
                        # advance only on a hit (no branch to mispredict:
                        # about 25% faster).  The pass-1 count says when the
                        # row is full: stop there, so no store leaves the row.
                        out[base + k] = order[s]
                        k += hit
                        if k == limit:
                            return k
                    elif hit:
                        k += 1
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


@twin
def neighbor_count(xc, origin, inv_size, order, start, ncell, periodic, L, inv_L, rl2, cnt):
    """Pass 1: number of neighbours of each particle, ``cnt`` (N,) int64.

    Parameters are those of :func:`neighbor_fill`, less ``ptr`` and ``nbr``.
    """
    empty = np.zeros(0, np.int32)
    # Particles taken cell by cell: neighbouring iterations read the same
    # cells.  Each iteration writes only its own particle's count.
    for si in prange(xc.shape[1]):
        i = order[si]
        cnt[i] = _scan(si, i, xc, origin, inv_size, order, start, ncell, periodic, L, inv_L,
                       rl2, empty, 0, -1)


@twin
def neighbor_fill(xc, origin, inv_size, order, start, ncell, periodic, L, inv_L, rl2, ptr,
                  nbr):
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
    L, inv_L : ndarray, shape (3,)
        Box lengths [m] and inverses [1/m], 0 on free axes.
    rl2 : float
        ``(cutoff + skin)^2`` [m^2]; pairs with ``r^2 < rl2`` are listed.
    ptr : ndarray of int64, shape (N + 1,)
        Row pointers (prefix sum of :func:`neighbor_count`).
    nbr : ndarray of int32, shape (ptr[N],)
        Out: neighbours of i in ``nbr[ptr[i]:ptr[i + 1]]``, ascending.
    """
    for si in prange(xc.shape[1]):
        i = order[si]
        a = ptr[i]
        b = ptr[i + 1]
        _scan(si, i, xc, origin, inv_size, order, start, ncell, periodic, L, inv_L, rl2, nbr, a,
              b - a)
        _sort_row(nbr, a, b)


@twin
def gather(xs, order, xc):
    """``xc[:, s] = xs[:, order[s]]``: positions (3, N) in cell order."""
    for s in prange(xs.shape[1]):
        i = order[s]
        xc[0, s] = xs[0, i]
        xc[1, s] = xs[1, i]
        xc[2, s] = xs[2, i]


@jit
def exclusive_sum(cnt, ptr):
    """``ptr[0] = 0``, ``ptr[i + 1] = ptr[i] + cnt[i]`` (serial)."""
    ptr[0] = 0
    for i in range(cnt.shape[0]):
        ptr[i + 1] = ptr[i] + cnt[i]


# --- Python layer ------------------------------------------------------------

def image_arrays(lo, hi, periodic, dtype):
    """``L`` and ``1/L`` per axis in ``dtype``, both 0 on free axes.

    Parameters
    ----------
    lo, hi : array_like, shape (3,)
        Box corners [m].
    periodic : array_like of bool, shape (3,)
    dtype : numpy dtype
        The positions' dtype (so kernels compute in one precision).
    """
    L = np.zeros(3, dtype)
    inv = np.zeros(3, dtype)
    for a in range(3):
        if periodic[a]:
            L[a] = hi[a] - lo[a]
            inv[a] = 1 / L[a]
    return L, inv


def _box(lo, hi, periodic):
    if periodic is None:
        periodic = (False, False, False)
    per = np.array(periodic, dtype=bool).reshape(-1)
    if per.shape != (3,):
        raise ValueError(f"periodic must be 3 booleans, got {periodic!r}")
    if per.any():
        if lo is None or hi is None:
            raise ValueError("a periodic box needs lo and hi (3 values each)")
    lo_ = np.zeros(3) if lo is None else np.array(lo, dtype=np.float64).reshape(-1)
    hi_ = np.zeros(3) if hi is None else np.array(hi, dtype=np.float64).reshape(-1)
    if lo_.shape != (3,) or hi_.shape != (3,):
        raise ValueError(f"box lo and hi must have 3 values each, got {lo!r}, {hi!r}")
    for a in range(3):
        if per[a] and not (np.isfinite(lo_[a]) and np.isfinite(hi_[a]) and hi_[a] > lo_[a]):
            raise ValueError(f"periodic axis {a} needs finite lo < hi, got "
                             f"lo={lo_[a]!r}, hi={hi_[a]!r}")
    return lo_, hi_, per


def grid(mins, maxs, lo, hi, per, cell_min, max_cells):
    """Cells per axis, grid origin and inverse cell size.

    The cell size is at least ``cell_min`` on every axis; while the total
    exceeds ``max_cells`` it grows by 2**(1/3) (a bounded loop: each step
    halves the total roughly, and a count of 1 per axis always fits).

    Returns
    -------
    ncell : ndarray of int64, shape (3,)
    origin, inv_size : ndarray of float64, shape (3,)
    """
    # Python floats: an extent that overflows is inf, without a warning
    ext = [(float(hi[a]) - float(lo[a])) if per[a] else (float(maxs[a]) - float(mins[a]))
           for a in range(3)]
    c = cell_min
    for _ in range(10_000):
        nc = []
        for a in range(3):
            e = ext[a]
            if not math.isfinite(e) or e <= 0 or not math.isfinite(c):
                k = 1.0  # zero extent, or an extent that overflowed: one slab
            else:
                k = max(1.0, min(math.floor(e / c), float(max_cells)))
            nc.append(k)
        if nc[0] * nc[1] * nc[2] <= max_cells:
            break
        c *= 2.0 ** (1.0 / 3.0)
    else:  # not reachable for finite input; one cell is always correct
        nc = [1.0, 1.0, 1.0]
    ncell = np.array(nc, dtype=np.int64)
    origin = np.array([lo[a] if per[a] else mins[a] for a in range(3)])
    inv_size = np.array([ncell[a] / ext[a] if (math.isfinite(ext[a]) and ext[a] > 0) else 0.0
                         for a in range(3)])
    return ncell, origin, inv_size


class NeighborList:
    """A built Verlet list (see :func:`build`); plain arrays, read-only use.

    Attributes
    ----------
    ptr : ndarray of int64, shape (N + 1,)
        Row pointers.
    nbr : ndarray of int32, shape (ptr[N],)
        Neighbours of i in ``nbr[ptr[i]:ptr[i + 1]]``, ascending.
    order : ndarray of int64, shape (N,)
        Cell-order permutation (the counting sort's order).
    cell_start : ndarray of int64, shape (ncell.prod() + 1,)
    ncell : ndarray of int64, shape (3,)
    cutoff, skin : float
        [m]; the list holds every pair with ``r < cutoff + skin``.
    lo, hi : ndarray of float64, shape (3,)
    periodic : ndarray of bool, shape (3,)
    L, inv_L : ndarray, shape (3,)
        In the positions' dtype, 0 on free axes (see :func:`min_image`).
    xs_at_build : ndarray, shape (3, N)
        Copy of the positions the list was built from.
    """

    def needs_rebuild(self, xs):
        """True when any particle moved more than ``skin / 2`` since the build."""
        return needs_rebuild(xs, self.xs_at_build, self.skin, self.L, self.inv_L)


def needs_rebuild(xs, xs_at_build, skin, L=None, inv_L=None):
    """True when any particle moved more than ``skin / 2`` since the build.

    Parameters
    ----------
    xs, xs_at_build : ndarray, shape (3, N)
        Positions now and at the build [m].
    skin : float
        [m].
    L, inv_L : ndarray, shape (3,), optional
        From :func:`image_arrays` for minimum-image displacements on periodic
        axes; omitted: all axes free.
    """
    if L is None:
        L = np.zeros(3, xs.dtype)
        inv_L = np.zeros(3, xs.dtype)
    if xs.shape != xs_at_build.shape:
        return True  # particles added or removed: the list is stale
    return bool(moved_beyond(xs, xs_at_build, L, inv_L, 0.5 * skin))


def _check(xs, cutoff, skin, lo, hi, periodic, max_cells):
    if not (isinstance(xs, np.ndarray) and xs.ndim == 2 and xs.shape[0] == 3
            and xs.dtype in (np.float32, np.float64)):
        raise TypeError("xs must be a float32/float64 array of shape (3, N)")
    cutoff = float(cutoff)
    skin = float(skin)
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise ValueError(f"cutoff must be finite and > 0, got {cutoff!r}")
    if not (math.isfinite(skin) and skin >= 0):
        raise ValueError(f"skin must be finite and >= 0, got {skin!r}")
    lo_, hi_, per = _box(lo, hi, periodic)
    rl = cutoff + skin
    for a in range(3):
        if per[a] and rl > 0.5 * (hi_[a] - lo_[a]):
            raise ValueError(
                f"cutoff + skin = {cutoff!r} + {skin!r} exceeds half the periodic box "
                f"on axis {a} (box lo={lo_[a]!r}, hi={hi_[a]!r}, L/2="
                f"{0.5 * (hi_[a] - lo_[a])!r}): the minimum image would miss pairs; "
                f"enlarge the box or shorten the cutoff")
    n = xs.shape[1]
    if max_cells is None:
        max_cells = max(1, min(MAX_CELLS, n))
    max_cells = int(max_cells)
    if max_cells < 1:
        raise ValueError(f"max_cells must be >= 1, got {max_cells!r}")
    return cutoff, skin, lo_, hi_, per, max_cells


def _cells(xs, rl, lo, hi, per, max_cells):
    ok, mins, maxs = extent(xs)
    if not ok:
        raise ValueError("positions contain NaN or inf: no neighbor list can be built "
                         "(the state has blown up)")
    ncell, origin, inv_size = grid(mins, maxs, lo, hi, per, rl * (1 + CELL_MARGIN),
                                   max_cells)
    n = xs.shape[1]
    ntot = int(ncell.prod())
    cid = np.empty(n, np.int64)
    cell_ids.pick(n)(xs, origin, inv_size, ncell, per, cid)
    order = np.empty(n, np.int64)
    start = np.empty(ntot + 1, np.int64)
    counting_sort(cid, ntot, order, start)
    return origin, inv_size, order, start, ncell


def cell_order(xs, cell_min, lo=None, hi=None, periodic=None, max_cells=None):
    """The cell-order permutation of the particles (no neighbor list).

    ``xs[:, order]`` lists the particles cell by cell of a grid with cells of
    at least ``cell_min`` [m], index order within a cell: the order
    :func:`build` uses.  For a caller that stores its particles in this order
    internally (locality); the user's arrays keep the user's order.

    Returns
    -------
    order : ndarray of int64, shape (N,)
    """
    _, _, lo_, hi_, per, max_cells = _check(xs, cell_min, 0.0, lo, hi, periodic, max_cells)
    return _cells(xs, float(cell_min), lo_, hi_, per, max_cells)[2]


def build(xs, cutoff, skin, lo=None, hi=None, periodic=None, max_cells=None):
    """Build the full Verlet neighbor list of ``xs``.

    Parameters
    ----------
    xs : ndarray, shape (3, N), float32 or float64
        Positions [m]; on periodic axes they need not be wrapped (the cell
        of a particle is computed from its wrapped coordinate), but
        :func:`wrap` at each rebuild keeps round-off small.
    cutoff : float
        Interaction cutoff [m], > 0.
    skin : float
        Verlet skin [m], >= 0: the list holds every pair with
        ``r^2 < (cutoff + skin)^2`` (strict: a pair exactly at
        ``cutoff + skin`` is not listed, as in LAMMPS).
    lo, hi : array_like, shape (3,), optional
        Box corners [m]; needed when any axis is periodic, ignored on free
        axes (there the grid spans the particles' extent).
    periodic : array_like of bool, shape (3,), optional
        Default: all free.  On a periodic axis ``cutoff + skin <= L / 2``.
    max_cells : int, optional
        Cap on the number of cells (default ``min(N, 2**24)``, at least 1).

    Returns
    -------
    NeighborList

    Raises
    ------
    ValueError
        Bad cutoff, skin or box, ``cutoff + skin > L / 2`` on a periodic
        axis, or non-finite positions (the caller reports the latter as an
        instability).
    """
    cutoff, skin, lo_, hi_, per, max_cells = _check(xs, cutoff, skin, lo, hi, periodic,
                                                    max_cells)
    n = xs.shape[1]
    if n >= 2**31 - 1:
        raise ValueError(f"at most 2**31 - 2 particles, got {n}")
    rl = cutoff + skin
    origin, inv_size, order, start, ncell = _cells(xs, rl, lo_, hi_, per, max_cells)
    L, inv_L = image_arrays(lo_, hi_, per, xs.dtype)
    rl2 = xs.dtype.type(rl) * xs.dtype.type(rl)
    xc = np.empty_like(xs)
    gather.pick(n)(xs, order, xc)
    cnt = np.empty(n, np.int64)
    neighbor_count.pick(n)(xc, origin, inv_size, order, start, ncell, per, L, inv_L, rl2, cnt)
    ptr = np.empty(n + 1, np.int64)
    exclusive_sum(cnt, ptr)
    nbr = np.empty(int(ptr[n]), np.int32)
    neighbor_fill.pick(n)(xc, origin, inv_size, order, start, ncell, per, L, inv_L, rl2, ptr, nbr)
    nl = NeighborList()
    nl.ptr, nl.nbr, nl.order, nl.cell_start, nl.ncell = ptr, nbr, order, start, ncell
    nl.cutoff, nl.skin, nl.lo, nl.hi, nl.periodic = cutoff, skin, lo_, hi_, per
    nl.L, nl.inv_L = L, inv_L
    nl.xs_at_build = xs.copy()
    return nl
