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
4. The search passes (``kernels.stencil``): ``neighbor_count`` (parallel),
   a prefix sum (so the list's size is known before it is filled),
   ``neighbor_fill`` (parallel): a *full* list, each particle lists every
   ``j != i`` with ``r^2 < (cutoff + skin)^2``, ``j`` ascending.  Each
   particle searches the cells within ``reach`` cells per axis
   (``cells.reach``: 1 when the cells are ``cutoff + skin`` wide, 2 for the
   pair stage's half-width cells), those whose nearest point is beyond
   ``cutoff + skin`` skipped; along x the cells of a range are consecutive,
   so their particles are read as one run.  Rows come out sorted when the
   particles are stored in the grid's cell order; else an insertion sort
   (the library sort for long rows) sorts them.  With a guess of the
   longest row (:func:`build_in_grid`'s ``cap``) the count pass is skipped:
   one pass fills rows of that capacity (``neighbor_fill_capped``), then
   ``compact_rows``.  Pair kernels sum each particle's pairs in a fixed
   order that depends only on the set of pairs: the bits do not depend on
   the thread count, the cell size or the skin.
5. :func:`build_half` instead (``kernels.stencil_half``): the *half* list
   (row i holds the ``j > i``) for a caller whose particles are stored in
   the cell order of a grid; searched in the cells they were stored
   under, so no binning and no sort, and only the cells after a
   particle's own.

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

# min_image is named here too (neighbors.min_image, as the docstrings say).
from ._lanes import box_scalars, min_image, separation  # noqa: F401
# The cell lists, named here too (the build's first steps; see cells.py).
from .cells import (CELL_MARGIN, MAX_CELLS, axis_cell, bin_particles, box_arrays,  # noqa: F401
                    cell_ids, counting_sort, exclusive_sum, extent, gather, grid,
                    image_arrays, moved_beyond, reach, wrap)
# The search passes, named here too (the build's last steps; see stencil.py).
from .stencil import (compact_rows, neighbor_count, neighbor_fill,  # noqa: F401
                      neighbor_fill_capped)
from .stencil_half import (compact_fitting, half_count, half_fill,  # noqa: F401
                           half_fill_rows, search_radii)


# --- Python layer ------------------------------------------------------------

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

    #: True for a half list (:func:`build_half`: row i holds only j > i).
    half = False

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
    lo_, hi_, per = box_arrays(lo, hi, periodic)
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
    return cell_grid(xs, cell_min, lo, hi, periodic, max_cells)[0]


def cell_grid(xs, cell_min, lo=None, hi=None, periodic=None, max_cells=None):
    """:func:`cell_order` and its grid ``(origin, inv_size, ncell)`` (for
    :func:`build_in_grid`)."""
    _, _, lo_, hi_, per, max_cells = _check(xs, cell_min, 0.0, lo, hi, periodic, max_cells)
    origin, inv_size, order, _, ncell = bin_particles(xs, float(cell_min), lo_, hi_, per,
                                                      max_cells)
    return order, (origin, inv_size, ncell)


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
    origin, inv_size, order, start, ncell = bin_particles(xs, rl, lo_, hi_, per, max_cells)
    L, inv_L = image_arrays(lo_, hi_, per, xs.dtype)
    nl = _lists(xs, (origin, inv_size, ncell), order, start, per, L, inv_L, rl)
    nl.cutoff, nl.skin, nl.lo, nl.hi, nl.periodic = cutoff, skin, lo_, hi_, per
    return nl


def _reach(rl, inv_size, ncell):
    # cells.reach, 1 on an axis of one cell: a nearly flat axis (extent
    # 1e-12, or 1e-300) is one cell that narrow, and rl / width cells would
    # size the gap scratch (a MemoryError) or overflow; one cell is all
    # there is to search
    return reach(rl, np.where(ncell > 1, inv_size, 0.0))


def _lists(xs, grid_, order, start, per, L, inv_L, rl, cap=0):
    # The count and fill passes over particles binned into grid_ (order,
    # start from the counting sort); a NeighborList less its box fields.
    origin, inv_size, ncell = grid_
    n = xs.shape[1]
    rl2 = xs.dtype.type(rl) * xs.dtype.type(rl)
    reach_ = _reach(rl, inv_size, ncell)
    xc = np.empty_like(xs)
    gather.pick(n)(xs, order, xc)
    cnt = np.empty(n, np.int64)
    ptr = np.empty(n + 1, np.int64)
    nbr = None
    if cap > 0:  # one pass into rows of a guessed capacity, kept if every row fits
        buf = np.empty(n * int(cap), np.int32)
        neighbor_fill_capped.pick(n)(xc, origin, inv_size, order, start, ncell, per, reach_, L,
                                     inv_L, rl2, int(cap), buf, cnt)
        if n == 0 or cnt.max() <= cap:
            exclusive_sum(cnt, ptr)
            nbr = np.empty(int(ptr[n]), np.int32)
            compact_rows.pick(n)(buf, int(cap), ptr, nbr)
        del buf
    elif cap == 0:  # no guess: count first, so the list's size is known
        neighbor_count.pick(n)(xc, origin, inv_size, order, start, ncell, per, reach_, L,
                               inv_L, rl2, cnt)
    if nbr is None:  # the counts are exact now
        exclusive_sum(cnt, ptr)
        nbr = np.empty(int(ptr[n]), np.int32)
        neighbor_fill.pick(n)(xc, origin, inv_size, order, start, ncell, per, reach_, L, inv_L,
                              rl2, ptr, nbr)
    nl = NeighborList()
    nl.ptr, nl.nbr, nl.order, nl.cell_start, nl.ncell = ptr, nbr, order, start, ncell
    nl.L, nl.inv_L = L, inv_L
    nl.xs_at_build = xs.copy()
    return nl


def build_half(xs, grid_, start, cutoff, skin, periodic, L, inv_L, far2, shift, caps=None):
    """The half Verlet list of ``xs``: row ``i`` holds the ``j > i`` with
    ``r < cutoff + skin``, ascending (``kernels.stencil_half``), for a caller
    whose particle ``s`` was stored under the cell of slot ``s`` in ``start``
    and has moved at most ``shift`` [m] since.  No checks.

    Parameters
    ----------
    xs : ndarray, shape (3, N)
        Positions now [m], finite, in the slot order of ``start``.
    grid_ : tuple
        ``(origin, inv_size, ncell)`` from :func:`cell_grid`.
    start : ndarray of int64, shape (ncell.prod() + 1,)
        The slots of cell ``c`` are ``start[c]:start[c + 1]``.
    cutoff, skin : float
        [m].
    periodic : ndarray of bool, shape (3,)
    L, inv_L : ndarray, shape (3,)
        :func:`image_arrays` of the box, in the positions' dtype.
    far2 : ndarray of float64, shape (ncell.prod(),)
        Per cell, how far its particles are searched [m^2]
        (:func:`.stencil_half.search_radii`).
    shift : float
        The largest displacement of a particle since it was stored [m]
        (what :func:`.stencil_half.search_radii` returns).
    caps : ndarray of int64, shape (N,), optional
        A guess of each row's length (say the last list's rows plus a
        margin): one pass fills rows of these capacities, the rows that
        did not fit are filled again once their length is known.  Omitted:
        count, then fill.  Rows vary about twice as much in a half list as
        in a full one, so one capacity for all rows would take about twice
        the list's memory; per-row capacities take little more than it.

    Returns
    -------
    NeighborList
        With ``half`` True and ``order`` None (the slots are the order).
    """
    origin, inv_size, ncell = grid_
    n = xs.shape[1]
    rl = cutoff + skin
    rl2 = xs.dtype.type(rl) * xs.dtype.type(rl)
    rlw = float(rl) + float(shift)
    reach_ = _reach(rlw, inv_size, ncell)
    cnt = np.empty(n, np.int64)
    ptr = np.empty(n + 1, np.int64)
    args = (xs, origin, inv_size, start, ncell, periodic, reach_, L, inv_L, rl2, rlw, far2)
    if caps is not None and caps.shape == (n,):
        caps = np.maximum(caps, 0)  # a row's capacity is never negative
        off = np.empty(n + 1, np.int64)
        exclusive_sum(caps, off)
        buf = np.empty(int(off[n]), np.int32)
        half_fill.pick(n)(*args, off, buf, cnt)
        exclusive_sum(cnt, ptr)
        nbr = np.empty(int(ptr[n]), np.int32)
        compact_fitting.pick(n)(buf, off, ptr, nbr)
        del buf
        over = np.flatnonzero(cnt > caps)
        if over.size:
            half_fill_rows.pick(n)(*args, over, ptr, nbr)
    else:
        half_count.pick(n)(*args, cnt)
        exclusive_sum(cnt, ptr)
        nbr = np.empty(int(ptr[n]), np.int32)
        half_fill.pick(n)(*args, ptr, nbr, cnt)
    nl = NeighborList()
    nl.ptr, nl.nbr, nl.order, nl.cell_start, nl.ncell = ptr, nbr, None, start, ncell
    nl.L, nl.inv_L, nl.half = L, inv_L, True
    nl.cutoff, nl.skin, nl.periodic = cutoff, skin, periodic
    nl.xs_at_build = xs.copy()
    return nl


def build_in_grid(xs, grid_, cutoff, skin, periodic, L, inv_L, cap=0):
    """The Verlet list of ``xs`` in a given grid (no checks: for a caller
    that keeps its particles in the grid's cell order, :func:`cell_grid`).

    Rows are ascending; when ``xs`` is in the cell order of ``grid_`` (no
    particle has left the cell it was sorted into) they come out so without
    a sort, and each one that has left costs a few insertion steps.  The
    grid stays valid while particles move: on a free axis the particles
    beyond it are binned into its first or last cells (correct, slower as
    they pile up), so the caller re-sorts after large displacements.

    Parameters
    ----------
    xs : ndarray, shape (3, N)
        Positions [m], finite.
    grid_ : tuple
        ``(origin, inv_size, ncell)`` from :func:`cell_grid`.
    cutoff, skin : float
        [m]; any size relative to the cells (``reach`` cells are searched).
    periodic : ndarray of bool, shape (3,)
    L, inv_L : ndarray, shape (3,)
        :func:`image_arrays` of the box, in the positions' dtype.
    cap : int, optional
        A guess of the longest row (say the last list's plus a margin): the
        list is then filled in one pass into rows of that capacity and
        compacted, the count pass skipped; when a row is longer, its true
        length is known by then and the rows are filled again.  0: count,
        then fill.

    Returns
    -------
    NeighborList
        Without ``lo``, ``hi`` (the caller's box).
    """
    origin, inv_size, ncell = grid_
    n = xs.shape[1]
    ntot = int(ncell.prod())
    cid = np.empty(n, np.int64)
    cell_ids.pick(n)(xs, origin, inv_size, ncell, periodic, cid)
    order = np.empty(n, np.int64)
    start = np.empty(ntot + 1, np.int64)
    counting_sort(cid, ntot, order, start)
    nl = _lists(xs, grid_, order, start, periodic, L, inv_L, cutoff + skin, cap)
    nl.cutoff, nl.skin, nl.periodic = cutoff, skin, periodic
    return nl
