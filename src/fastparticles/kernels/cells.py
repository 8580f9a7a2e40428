"""Cell lists: particles binned into a grid of cells, in cell order.

The first steps of a neighbor list build (``kernels.neighbors``, whose
docstring has the whole pipeline): ``extent`` (bounding box and finite
check), ``grid`` (cells per axis, sized in Python from scalars), ``cell_ids``
and the stable ``counting_sort`` (:func:`bin_particles` runs the three),
``gather`` (positions in cell order); and the periodic box: ``wrap``,
``image_arrays`` (``L``, ``1/L`` for the minimum image, ``_lanes.min_image``)
and ``moved_beyond`` (the Verlet rebuild test).
"""

import math

import numpy as np

from .._jit import jit, prange, twin
from ._lanes import box_scalars, separation


#: Relative margin on the cell size: the cell of a particle is computed in
#: float64 from its position, the pair test in the positions' dtype; with
#: the cell a little larger than ``cutoff + skin`` a pair that passes the
#: test is never two cells apart, even with float32 rounding.
CELL_MARGIN = 1e-6

#: Upper bound on the number of cells, whatever the particle count.
MAX_CELLS = 1 << 24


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

    ``x -= L * floor((x - lo) / L)`` with ``L = hi - lo``; a coordinate
    that rounding leaves at ``hi`` (``x`` a hair below ``lo``: ``x + L``
    rounds up) becomes ``lo``, so the result is in ``[lo, hi)``.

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
            top = hi[a]
            L = hi[a] - lo[a]
            for i in prange(xs.shape[1]):
                w = xs[a, i] - L * np.floor((xs[a, i] - o) / L)
                xs[a, i] = o if w >= top else w


@jit
def moved_beyond(xs, xs0, L, inv_L, half_skin):
    """True when any particle moved more than ``half_skin`` since ``xs0``.

    Displacements use the minimum image on periodic axes (``L``, ``inv_L``
    as in :func:`_lanes.min_image`).  A NaN displacement counts as moved, so a blown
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
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    for i in range(xs.shape[1]):
        dx, dy, dz = separation(xs[0, i], xs[1, i], xs[2, i], xs0[0, i], xs0[1, i], xs0[2, i],
                                Lx, Ly, Lz, ix, iy, iz)
        if not (dx * dx + dy * dy + dz * dz <= h2):
            return True
    return False


@jit
def axis_cell(x, o, inv, n, per):
    """Along one axis: ``(t, c)``, the position in cell units from the
    origin ``o`` (float64) and the cell ``c`` in ``[0, n)``; on a periodic
    axis the position is wrapped on the fly, so unwrapped input is binned
    right.  The one spelling of a particle's cell (``cell_ids`` and the
    neighbor list's stencil agree exactly)."""
    t = (np.float64(x) - o) * inv
    if per:
        t -= n * np.floor(t / n)
    c = int(t) if t > 0 else 0
    return t, (c if c < n else n - 1)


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
        cx = axis_cell(xs[0, i], ox, sx, nx, px)[1]
        cy = axis_cell(xs[1, i], oy, sy, ny, py)[1]
        cz = axis_cell(xs[2, i], oz, sz, nz, pz)[1]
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


@twin
def gather(xs, order, xc):
    """``xc[:, s] = xs[:, order[s]]``: positions (3, N) in cell order."""
    for s in prange(xs.shape[1]):
        i = order[s]
        xc[0, s] = xs[0, i]
        xc[1, s] = xs[1, i]
        xc[2, s] = xs[2, i]


@twin
def scatter(xc, rank, xs):
    """``xs[:, i] = xc[:, rank[i]]``: (3, N) back from cell order (``rank``
    the inverse of the gather's ``order``; each i writes its own column)."""
    for i in prange(xs.shape[1]):
        s = rank[i]
        xs[0, i] = xc[0, s]
        xs[1, i] = xc[1, s]
        xs[2, i] = xc[2, s]


def reach(rl, inv_size):
    """Cells to search on each side of a particle's cell, per axis (3,)
    int64: the fewest ``m`` with ``m`` cells at least ``rl`` [m] wide (1
    when the cells are ``rl (1 + CELL_MARGIN)`` or wider, as :func:`grid`
    makes them for a list's own range; 1 on an axis of one cell)."""
    out = np.ones(3, np.int64)
    for a in range(3):
        if inv_size[a] > 0:
            out[a] = max(1, math.ceil(float(rl) * (1 + 0.5 * CELL_MARGIN) * float(inv_size[a])))
    return out


@jit
def exclusive_sum(cnt, ptr):
    """``ptr[0] = 0``, ``ptr[i + 1] = ptr[i] + cnt[i]`` (serial)."""
    ptr[0] = 0
    for i in range(cnt.shape[0]):
        ptr[i + 1] = ptr[i] + cnt[i]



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


def box_arrays(lo, hi, periodic):
    """``lo``, ``hi`` (3,) float64 and ``periodic`` (3,) bool, checked:
    a periodic axis needs finite ``lo < hi``."""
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


def bin_particles(xs, cell_min, lo, hi, per, max_cells):
    """Bin the particles (3, N) into cells of at least ``cell_min`` [m]
    (times ``1 + CELL_MARGIN``): returns ``origin, inv_size, order, start,
    ncell`` (:func:`grid`, :func:`counting_sort`).  Raises ValueError for
    NaN or inf positions."""
    ok, mins, maxs = extent(xs)
    if not ok:
        raise ValueError("positions contain NaN or inf: no neighbor list can be built "
                         "(the state has blown up)")
    ncell, origin, inv_size = grid(mins, maxs, lo, hi, per, cell_min * (1 + CELL_MARGIN),
                                   max_cells)
    n = xs.shape[1]
    ntot = int(ncell.prod())
    cid = np.empty(n, np.int64)
    cell_ids.pick(n)(xs, origin, inv_size, ncell, per, cid)
    order = np.empty(n, np.int64)
    start = np.empty(ntot + 1, np.int64)
    counting_sort(cid, ntot, order, start)
    return origin, inv_size, order, start, ncell


