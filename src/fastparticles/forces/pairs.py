"""The pair stage: every pair force of a scene over one Verlet neighbour list.

:class:`PairStage` is bound once for all the scene's ``LennardJones``,
``Contact`` and ``PairForce`` records (``forces.KINDS`` names it for all
three kinds; ``bind_stages`` binds a shared stage once, with the entries of
every kind it serves).  It owns the neighbour list
(``kernels.neighbors.build``): the list covers ``range + skin``, where the
range is the longest of the records' (a Contact's is twice the largest
radius), and is rebuilt inside ``add_forces`` whenever a particle has moved
more than ``skin / 2`` since the last build (``kernels.cells.moved_beyond``,
minimum image on periodic axes), never on a schedule.  The pair kernels sum
only pairs within their own cutoff, so the forces do not depend on the skin
or on when the list was rebuilt.

A float64 scene whose pair forces are all Lennard-Jones gets a half list
(``kernels.neighbors.build_half``: each pair once, in the row of its lower
slot), searched in the cells of the last sort and summed by
``kernels.pairs.lj_forces_halflist`` in the full list's order (the same
bits); Contact, PairForce and float32 kernels read full rows, so scenes
with them keep the full list.

Locality: the stage keeps its own copy of the particles in cell order (slot
``s`` holds the user's particle ``order[s]``; the permutation is internal).
At every evaluation the positions (velocities, forces so far) are gathered
into slot order, the kernels run there, and the forces are scattered back:
every array the user sees keeps the user's order.  The cells are
``range * (1 + SKIN_FRACTION) / 2`` wide whatever the skin (searched as deep
as ``range + skin`` needs, :func:`.kernels.cells.reach`), and the order is
renewed only when a particle has moved more than :data:`REORDER_SHIFT` cells
since the last sort (checked at every evaluation), so the order, and with it
the order each particle sums its pairs in (ascending slot), depend on the
positions only: the bits do not depend on the skin, on when the list was
rebuilt, or on the thread count.  Between sorts the list's rows come out
ascending without a sort but for the few particles that changed cells.

The skin: the largest ``skin`` given on a record, else :data:`SKIN_FRACTION`
times the range (0.3 for LAMMPS's ``in.lj`` cutoff 2.5; for spheres 0.24 of a
radius), cut down on a periodic box to what fits ``range + skin <= L / 2``.
"""

from __future__ import annotations

import math

import numpy as np

from ..kernels import cells as kc
from ..kernels import neighbors as kn
from ..kernels import pairs as kp
from ..threads import get_threads
from .base import Stage, Stiffness
from .pair_records import Contact, LennardJones, PairForce

__all__ = ["PairStage", "check_domain", "SKIN_FRACTION", "LJ_CURVATURE", "REORDER_SHIFT"]

#: Default Verlet skin as a fraction of the pair range.
SKIN_FRACTION = 0.12
#: Displacement, in cell widths, after which the cell order is renewed.
REORDER_SHIFT = 0.5
#: ``U''(r_min) sigma^2 / epsilon`` of Lennard-Jones at its minimum
#: ``r_min = 2^(1/6) sigma``: ``72 / 2^(1/3)`` (docs/numerics.md).
LJ_CURVATURE = 72.0 / 2.0 ** (1.0 / 3.0)

_KINDS = (LennardJones, Contact, PairForce)


def _box_of(model, box):
    box = box if box is not None else (model.box[0] if model.box else None)
    if box is None:
        return None, None, (False, False, False)
    return box.lo, box.hi, box.periodic


def _range_skin(records, radius_max, box_len):
    """``(range, skin, explicit)`` of the records; the default skin is cut
    to fit half the shortest periodic length ``box_len`` (inf: none)."""
    rng = max((r.range(radius_max) for r in records), default=0.0)
    given = [r.skin for r in records if r.skin is not None]
    if given:
        return rng, max(given), True
    skin = SKIN_FRACTION * rng
    if math.isfinite(box_len):
        skin = max(0.0, min(skin, 0.5 * box_len - rng))
    return rng, skin, False


def check_domain(model, box=None, record=None, radius_max=0.0):
    """ValueError when the scene's pair range plus skin exceeds half a
    periodic length of its box (the minimum image would miss pairs); with
    ``box``, ``record`` or ``radius_max`` (of particles about to be added)
    the scene as it would be once that is added."""
    records = [r for k in _KINDS for r in getattr(model, k.KIND)]
    if record is not None:
        records.append(record)
    lo, hi, per = _box_of(model, box)
    if lo is None or not any(per) or not records:
        return
    half = min(0.5 * (hi[a] - lo[a]) for a in range(3) if per[a])
    rmax = max(float(model.radius.max()) if model.radius.size else 0.0, radius_max)
    rng, skin, explicit = _range_skin(records, rmax, 2 * half)
    if rng + skin > half:
        top = max(records, key=lambda r: r.range(rmax))
        field = (f"{type(top).__name__}.cutoff" if not isinstance(top, Contact)
                 else "radius (Contact pairs reach twice the largest radius)")
        raise ValueError(f"{field}: the pair range {rng:g} m plus the neighbour skin "
                         f"{skin:g} m exceeds half the periodic box length {half:g} m (the "
                         "minimum image would miss pairs); use a larger Box or a shorter "
                         "range" + (" or a smaller skin" if explicit else ""))


class PairStage(Stage):
    """Every pair force of the scene, over one shared Verlet list."""

    name = "pairs"
    couples = True
    may_raise = True  # user pair functions; the list is rebuilt (allocates) as it goes

    def __init__(self, lj, contacts, users, model):
        dt, n = model.dtype, model.n
        self.n, self.dtype = n, dt
        self.radius = model.radius
        rmax = float(model.radius.max()) if n else 0.0
        self.lo, self.hi, self.per = _box_of(model, None)
        per = np.array(self.per, bool)
        lens = [self.hi[a] - self.lo[a] for a in range(3) if per[a]]
        self.range, self.skin, _ = _range_skin(lj + contacts + users, rmax,
                                               min(lens) if lens else math.inf)
        self.L, self.inv_L = kc.image_arrays(self.lo if per.any() else np.zeros(3),
                                             self.hi if per.any() else np.zeros(3), per, dt)
        self.periodic = per
        T = dt.type
        self.lj = [(T(r.cutoff * r.cutoff), T(r.epsilon), T(r.sigma),
                    T(kp.lj_shift(r.epsilon, r.sigma, r.cutoff) if r.shift else 0.0), r)
                   for r in lj]
        self.contacts = [(T(r.stiffness), T(r.damping), T(r.friction), r) for r in contacts]
        self.users = [(T(r.cutoff * r.cutoff), r.fn, r) for r in users]
        self.velocity_dependent = bool(users) or any(r.damping > 0 for r in contacts)
        # float64: each pair computed once per block of slots (one block per
        # thread), the same bits as the full-list kernel at 0.4x its time;
        # float32 sums in float64 registers, which the half list's stores
        # into f would round, so it keeps the full list
        self._lj_half = half = dt == np.float64
        # LJ alone (float64): a half list, each pair once in the row of its
        # lower slot (half the search, half the memory); contact and user
        # pair kernels read full rows, so scenes with them keep the full list
        self._half_list = half and not (contacts or users)
        lj_kernel = (kp.lj_forces_halflist if self._half_list else
                     kp.lj_forces_half if half else kp.lj_forces)
        self._lj = lj_kernel.pick(n)
        self._lj_blocks = half and self._lj is lj_kernel.parallel
        self._contact = kp.contact_forces.pick(n)
        self._user = kp.pair_forces.pick(n)
        self._gather = kc.gather.pick(n)
        self._scatter = kc.scatter.pick(n)
        self.needs_v = bool(contacts or users)
        # the cell width and the order's grid never depend on the skin;
        # half-width cells (searched 2 cells deep) test about half as many
        # candidates as cells of the full range
        self.cell = 0.5 * self.range * (1.0 + SKIN_FRACTION)
        self.order = None  # slot -> user index, renewed by _sort
        self.row_max = None  # the last list's longest row
        self.caps = None  # half list: each slot's last row length plus a margin
        self.nl = None
        self.builds = 0  # list builds so far (a statistic; tests read it)
        self.sorts = 0  # cell-order renewals so far (a statistic)

    @classmethod
    def bind(cls, entries, model):
        lj = [e for e in entries if isinstance(e, LennardJones)]
        users = [e for e in entries if isinstance(e, PairForce)]
        has_r = model.n > 0 and bool(model.radius.max() > 0)
        contacts = [e for e in entries if isinstance(e, Contact)] if has_r else []
        if not (lj or contacts or users):
            return None
        return cls(lj, contacts, users, model)

    def _sort(self, xs):
        """Renew the cell order from ``xs`` (user order, finite)."""
        per = self.periodic
        order, self.grid = kn.cell_grid(xs, self.cell, self.lo if per.any() else None,
                                        self.hi if per.any() else None, per)
        if self.caps is not None:  # each particle's row capacity, to its new slot
            user = np.empty_like(self.caps)
            user[self.order] = self.caps
            self.caps = user[order]
        self.order = order
        self.rank = np.empty_like(order)
        self.rank[order] = np.arange(order.shape[0])
        self.radius_c = np.ascontiguousarray(self.radius[order])
        self.x_at_sort = xs.copy()
        self.xc = np.empty_like(xs)
        self.vc = np.empty_like(xs)
        self.fc = np.empty_like(xs)
        if self._half_list:  # the slots of each cell, for the half list's search
            self._gather(xs, order, self.xc)
            origin, inv_size, ncell = self.grid
            ntot = int(ncell.prod())
            cid = np.empty(order.shape[0], np.int64)
            kc.cell_ids.pick(self.n)(self.xc, origin, inv_size, ncell, per, cid)
            self.start = np.empty(ntot + 1, np.int64)
            kc.counting_sort(cid, ntot, np.empty_like(order), self.start)
        self.nl = None
        self.sorts += 1

    def history(self):
        """The positions of the last cell-order renewal: the order, and so each
        particle's summation order, is a function of them (``_sort``), and so
        are the later renewals; a checkpoint keeps them so that a resumed run
        has the bits of the uninterrupted one."""
        return None if self.order is None else {"x_at_sort": self.x_at_sort}

    def restore_history(self, arrays):
        x = np.ascontiguousarray(arrays["x_at_sort"], self.dtype)
        if x.shape != (3, self.n) or not kc.extent(x)[0]:
            raise ValueError(f"x_at_sort: must be ({3}, {self.n}) finite positions")
        self._sort(x)

    def neighbors(self, xs):
        """The Verlet list valid at ``xs`` in slot indices (rebuilt when a
        particle moved more than skin/2 since the last build), with
        ``self.xc`` the positions in slot order; None when a position is
        not finite (the caller then returns NaN, for the guard)."""
        if self.order is None or kc.moved_beyond(xs, self.x_at_sort, self.L, self.inv_L,
                                                 REORDER_SHIFT * self.cell):
            if not kc.extent(xs)[0]:
                return None
            self._sort(xs)
        self._gather(xs, self.order, self.xc)
        nl = self.nl
        # the list's copy of the positions is in slot order, as xc is (a
        # renewed order drops the list)
        if nl is not None and not kc.moved_beyond(self.xc, nl.xs_at_build, self.L,
                                                  self.inv_L, 0.5 * self.skin):
            return nl
        if not kc.extent(xs)[0]:
            return None
        # the last list's longest row plus a margin: one pass, no count
        cap = 0 if self.row_max is None else int(1.15 * self.row_max) + 8
        self.nl = nl = None  # the old list's memory is free for the new one
        if self._half_list:  # each cell searched as far as its particles have moved
            far2 = np.empty(self.start.shape[0] - 1)
            shift = kn.search_radii.pick(self.n)(xs, self.x_at_sort, self.order, self.start,
                                                 self.L, self.inv_L, self.range + self.skin, far2)
            self.nl = kn.build_half(self.xc, self.grid, self.start, self.range, self.skin,
                                    self.periodic, self.L, self.inv_L, far2, shift, self.caps)
            rows = np.diff(self.nl.ptr)
            self.caps = rows + (rows >> 3) + 8
        else:
            self.nl = kn.build_in_grid(self.xc, self.grid, self.range, self.skin,
                                       self.periodic, self.L, self.inv_L, cap)
        self.row_max = int(np.diff(self.nl.ptr).max(initial=0))
        self.builds += 1
        return self.nl

    def lj_into(self, fc):
        """Add the Lennard-Jones forces of the current list into ``fc`` (3, N),
        in slot order (``self.xc``): the LJ part of :meth:`add_forces`, also
        what the benchmarks time."""
        nl, L, iL = self.nl, self.L, self.inv_L
        nb = get_threads() if self._lj_blocks else 1
        for rc2, eps, sig, _, _ in self.lj:
            if self._lj_half:
                self._lj(self.xc, nl.ptr, nl.nbr, L, iL, rc2, eps, sig, nb, fc)
            else:
                self._lj(self.xc, nl.ptr, nl.nbr, L, iL, rc2, eps, sig, fc)

    def add_forces(self, xs, vs, t, f):
        nl = self.neighbors(xs)
        if nl is None:  # blown up: NaN forces, so the guard reports it
            f[...] = np.nan
            return
        ptr, nbr, L, iL = nl.ptr, nl.nbr, self.L, self.inv_L
        xc, fc, order = self.xc, self.fc, self.order
        # the forces so far, in slot order: each slot adds its pairs to them
        # in the same order as it would in place (gather and scatter are copies)
        self._gather(f, order, fc)
        if self.needs_v:
            self._gather(vs, order, self.vc)
        self.lj_into(fc)
        for k, g, mu, _ in self.contacts:
            self._contact(xc, self.vc, self.radius_c, ptr, nbr, L, iL, k, g, g, mu, fc)
        for rc2, fn, _ in self.users:
            self._user(xc, self.vc, ptr, nbr, L, iL, rc2, fn, fc)
        self._scatter(fc, self.rank, f)

    def describe(self):
        kinds = ([f"Lennard-Jones eps = {r.epsilon:g}, sigma = {r.sigma:g}, cutoff = "
                  f"{r.cutoff:g}{' (shifted)' if r.shift else ''}" for *_, r in self.lj]
                 + [f"contact kn = {r.stiffness:g}, gn = {r.damping:g}, mu = {r.friction:g}"
                    for *_, r in self.contacts]
                 + [f"pair force {getattr(r.fn, '__name__', 'fn')} cutoff = {r.cutoff:g}"
                    for *_, r in self.users])
        box = "".join("xyz"[a] for a in range(3) if self.periodic[a])
        return (f"neighbor list (Verlet, range {self.range:g} + skin {self.skin:g}, rebuilt "
                f"when a particle moves > skin/2{', periodic ' + box if box else ''}) -> "
                + "; ".join(kinds))

    def energy(self, xs, mass):
        if not (self.lj or self.contacts):
            return None
        nl = self.neighbors(xs)
        if nl is None:
            return math.nan
        e = np.zeros(self.n)
        pot = 0.0
        ptr, nbr, L, iL, xc = nl.ptr, nl.nbr, self.L, self.inv_L, self.xc
        for rc2, eps, sig, shift, _ in self.lj:
            pot += float(kp.lj_energy.pick(self.n)(xc, ptr, nbr, L, iL, rc2, eps, sig, shift, e))
        for k, _, _, _ in self.contacts:
            pot += float(kp.contact_energy.pick(self.n)(xc, self.radius_c, ptr, nbr, L, iL, k,
                                                        e))
        return pot

    def stiffness(self, w, mass):
        """``omega^2 <= 2 K w_i`` per particle: a pair of particles of mass m
        on a spring K vibrates at ``omega^2 = 2 K / m``; K is the contact
        stiffness, and for Lennard-Jones the curvature at the minimum,
        ``LJ_CURVATURE epsilon / sigma^2``.  Contact damping adds the rate
        ``2 gn w`` (normal and tangential)."""
        K = sum(float(r.stiffness) for *_, r in self.contacts)
        K += sum(LJ_CURVATURE * r.epsilon / (r.sigma * r.sigma) for *_, r in self.lj)
        gn = sum(float(r.damping) for *_, r in self.contacts)
        rows = 2.0 * K * w
        rate = 2.0 * gn * float(w.max()) if w.size else 0.0
        if self.users and not K:
            return Stiffness(None, 0.0, "pair forces may add stiffness the estimate does "
                             "not see", None)
        wmax = float(w.max()) if w.size else 0.0
        if not wmax > 0:
            return Stiffness(rows, rate, None, None)
        cause = (f"pair stiffness K = {K:g} N/m (contact kn, Lennard-Jones curvature "
                 f"72 eps / (2^(1/3) sigma^2)) on the lightest free mass {1 / wmax:g} kg: "
                 f"omega = sqrt(2 K / m) = {math.sqrt(2 * K * wmax):.4g} rad/s")
        return Stiffness(rows, rate, cause, None)
