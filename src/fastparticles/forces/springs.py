"""Damped springs: the record, the CSR structure of a scene's springs and
their stage."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .. import _checks
from ..kernels import energy as ke
from ..kernels import forces as kf
from .base import Record, Stage, Stiffness, frozen

__all__ = ["Springs", "SpringSet"]


class Springs(Record):
    """A set of damped springs (Hooke's law with damping, as in the notes).

    For a spring between particles a and b, ``l = x_a - x_b``:
    ``f_a = -[ks (|l| - r) + kd (ldot . l) / |l|] l / |l|``, ``f_b = -f_a``,
    and no force while ``|l| = 0``.

    Parameters
    ----------
    pairs : array_like of int, shape (n_springs, 2)
        Particle indices (a, b) of each spring; checked against the scene when
        added (no negatives, no self-springs).
    ks : float or array_like, shape (n_springs,)
        Spring stiffness [N/m], ``>= 0``.
    kd : float or array_like, shape (n_springs,)
        Spring damping [N s/m], ``>= 0``.
    rest : None, float or array_like, shape (n_springs,)
        Rest length [m], ``>= 0``; ``None`` takes the lengths at the moment the
        springs are added to a scene (each time they are added).

    Notes
    -----
    Immutable once made (see the module's notes): ``pairs``, ``ks``, ``kd``
    and ``rest`` are read-only copies of the arrays passed, ``ks`` and ``kd``
    broadcast to shape (n_springs,).
    """

    __slots__ = ("pairs", "ks", "kd", "rest")
    pairs: npt.NDArray[np.int64]
    ks: npt.NDArray[np.float64]
    kd: npt.NDArray[np.float64]
    rest: npt.NDArray[np.float64] | None
    _FIELDS = ("pairs", "ks", "kd", "rest")
    KIND = "springs"
    FITS = ("ks", "kd", "rest")

    def __init__(self, pairs: npt.ArrayLike, ks: npt.ArrayLike = 500.0, kd: npt.ArrayLike = 0.5,
                 rest: npt.ArrayLike | None = None) -> None:
        p = _checks.pairs(pairs, "Springs.pairs", shape_desc="(n_springs, 2)")
        m = p.shape[0]
        self._set(
            pairs=frozen(p),
            ks=frozen(_checks.per_item(ks, "Springs.ks", m, np.float64, low=0.0)),
            kd=frozen(_checks.per_item(kd, "Springs.kd", m, np.float64, low=0.0)),
            rest=None if rest is None else frozen(
                _checks.per_item(rest, "Springs.rest", m, np.float64, low=0.0)))

    def entry(self, n, xs):
        """``(pairs, ks, kd, rest)`` with the rest lengths resolved [m]
        (``rest=None``: the lengths at ``xs`` now); ValueError when a pair
        names a particle the scene does not have."""
        pairs = self.pairs
        if pairs.size and pairs.max() >= n:  # the rest was checked when made
            _checks.pairs(pairs, "Springs.pairs", n, shape_desc="(n_springs, 2)")
        if self.rest is None:
            rest = np.empty(pairs.shape[0])
            kf.spring_lengths(xs, pairs, rest)  # no (3, M) temporaries
        else:
            rest = self.rest
        return (pairs, self.ks, self.kd, rest)

    def __len__(self) -> int:
        return self.pairs.shape[0]

    def __repr__(self) -> str:
        return f"Springs({len(self)} springs)"


class SpringSet:
    """All spring sets of a scene, concatenated, with the CSR incidence.

    Built in O(M) (a counting sort, ``kernels.forces.spring_incidence``)
    with no temporary larger than one per-spring array.  Kept: ``a``, ``b``
    (int32 below 2**31 particles), ``ptr`` (N+1,) and per incidence ``inc``
    (``s`` at end a, ``~s`` at end b), ``other``, ``rest_inc``, ``cls``
    with the class tables ``ks_t``, ``kd_t``: what the one-pass kernel
    reads.  The per-spring ``ks``, ``kd``, ``rest`` (the staged and implicit
    paths, the energy), ``spring``, ``sign`` and ``fs`` are made on first use.
    """

    def __init__(self, model, dtype):
        sets = self._sets = list(model.springs)
        n = model.n
        self.count = m = sum(p.shape[0] for p, *_ in sets)
        self.sets = len(sets)
        idx = np.int32 if max(n, 2 * m) < 2**31 else np.int64
        self.a = np.empty(m, idx)
        self.b = np.empty(m, idx)
        lo = 0
        for p, *_ in sets:  # filled in place: no concatenated copies
            self.a[lo:lo + p.shape[0]] = p[:, 0]
            self.b[lo:lo + p.shape[0]] = p[:, 1]
            lo += p.shape[0]
        self.ptr = np.zeros(n + 1, np.int64)
        kf.spring_rows_ptr(self.a, self.b, self.ptr)
        self._dtype = dtype
        self._fs = self._spring = self._sign = self._ks = self._kd = self._rest = None
        # For the one-pass kernel (forces.derivative_springs): per incidence
        # the other end, the rest length and an index into small (ks, kd)
        # tables, so a step streams 13 bytes per incidence (float64) and
        # writes no per-spring array.
        self.ks_t, self.kd_t, cls = self._tables(sets, dtype)
        self.inc = np.empty(2 * m, idx)
        self.other = np.empty(2 * m, idx)
        self.rest_inc = np.empty(2 * m, dtype)
        self.cls = np.empty(2 * m, cls.dtype)
        pos, lo = self.ptr[:-1].copy(), 0
        for p, _, _, rest in sets:
            kf.spring_incidence(self.a, self.b, pos, lo, rest, cls, self.inc, self.other,
                                self.rest_inc, self.cls)
            lo += p.shape[0]

    def _joined(self, k):
        out = np.empty(self.count, self._dtype)
        lo = 0
        for entry in self._sets:
            out[lo:lo + entry[k].shape[0]] = entry[k]
            lo += entry[k].shape[0]
        return out

    @property
    def ks(self):
        """Stiffness of each spring [N/m], (M,) in the dtype."""
        if self._ks is None:
            self._ks = self._joined(1)
        return self._ks

    @property
    def kd(self):
        """Damping of each spring [N s/m], (M,) in the dtype."""
        if self._kd is None:
            self._kd = self._joined(2)
        return self._kd

    @property
    def rest(self):
        """Rest length of each spring [m], (M,) in the dtype."""
        if self._rest is None:
            self._rest = self._joined(3)
        return self._rest

    @property
    def damped(self):
        """Whether some spring has ``kd != 0`` in the dtype (``kd >= 0``, so
        the largest decides; no per-spring array is made)."""
        return any(p.shape[0] and self._dtype.type(kd.max()) != 0 for p, _, kd, _ in self._sets)

    @property
    def spring(self):
        """Per incidence its spring, int (2M,) (CSR order)."""
        if self._spring is None:
            inc = self.inc
            self._spring = np.where(inc >= 0, inc, ~inc)
        return self._spring

    @property
    def sign(self):
        """Per incidence +1 at end a, -1 at end b, (2M,) in the dtype."""
        if self._sign is None:
            self._sign = np.where(self.inc >= 0, self._dtype.type(1), self._dtype.type(-1))
        return self._sign

    def rows(self, w):
        """Gershgorin rows ``(rows, drows)`` (N,) float64 of the stiffness
        estimate (``kernels.forces.spring_rows``), from each set's arrays."""
        n = w.shape[0]
        ra, rb, da, db = (np.zeros(n) for _ in range(4))
        cast, lo = np.empty(1, self._dtype), 0
        w = np.ascontiguousarray(w, np.float64)
        for p, ks, kd, _ in self._sets:
            kf.spring_rows(self.a, self.b, lo, ks, kd, w, cast, ra, rb, da, db)
            lo += p.shape[0]
        ra += rb
        da += db
        return ra, da

    @property
    def fs(self):
        """Per-spring force on end a, (3, M) [N]: scratch of the staged
        derivative only (the one-pass kernel writes none), so allocated on
        first use: 24 bytes per spring (float64) that most scenes never need."""
        if self._fs is None:
            self._fs = np.zeros((3, self.count), self._dtype)
        return self._fs

    def _tables(self, sets, dtype):
        # One (ks, kd) class per spring set with uniform parameters; otherwise
        # one class per spring.
        if all(np.all(s[1] == s[1][0]) and np.all(s[2] == s[2][0]) for s in sets if len(s[0])):
            live = [s for s in sets if len(s[0])]
            ks = np.array([s[1][0] for s in live], dtype)
            kd = np.array([s[2][0] for s in live], dtype)
            small = np.uint8 if ks.shape[0] <= 256 else np.int32
            cls = np.repeat(np.arange(len(live), dtype=small), [len(s[0]) for s in live])
            return np.ascontiguousarray(ks), np.ascontiguousarray(kd), cls
        return self.ks, self.kd, np.arange(self.count, dtype=self.a.dtype)


class SpringsStage(Stage):
    """Every spring set of the scene: per-spring forces, then a CSR gather
    (``kernels.forces.spring_forces`` / ``spring_gather``); the Plan's
    one-pass kernel takes :attr:`set`'s incidence arrays instead."""

    name = "springs"
    implicit = True  # the CG operator carries the spring Jacobian
    lane = "springs"
    couples = True

    def __init__(self, springs, n):
        self.set = springs
        self.velocity_dependent = springs.damped
        self._forces = kf.spring_forces.pick(springs.count)
        self._gather = kf.spring_gather.pick(n)

    @classmethod
    def bind(cls, entries, model):
        if not (entries and sum(len(p) for p, *_ in entries)):
            return None
        return cls(SpringSet(model, model.dtype), model.n)

    def add_forces(self, xs, vs, t, f):
        s = self.set
        self._forces(xs, vs, s.a, s.b, s.ks, s.kd, s.rest, s.fs)
        self._gather(s.fs, s.ptr, s.spring, s.sign, f)

    def describe(self):
        return f"springs ({self.set.count} in {self.set.sets} set(s), CSR gather)"

    def energy(self, xs, mass):
        s = self.set
        return ke.spring_potential(xs, s.a, s.b, s.ks, s.rest)

    def stiffness(self, w, mass):
        """Gershgorin on ``M^-1/2 K M^-1/2``: ``omega^2 <= max_i sum_s ks_s
        (w_i + sqrt(w_i w_j))``, and the same with ``kd`` for the damping."""
        s = self.set
        a, b = s.a, s.b
        rows, drows = s.rows(w)
        i = int(np.argmax(rows))
        if not rows[i] > 0:
            return Stiffness(rows, float(drows.max()), None, None)
        row = s.inc[s.ptr[i]:s.ptr[i + 1]]
        at = np.where(row >= 0, row, ~row)  # particle i's springs, in spring order
        ks_at = s.ks_t[s.cls[s.ptr[i]:s.ptr[i + 1]]]  # their ks, without a per-spring array
        q = int(np.argmax(ks_at))
        j = int(at[q])
        kd_j = s.kd_t[s.cls[s.ptr[i] + q]]
        d = dict(particle=i, spring=j, ks=float(ks_at[q]), kd=float(kd_j),
                 pair=(int(a[j]), int(b[j])), mass=float(mass[i]))
        omega = math.sqrt(max(float(rows[i]), 0.0))
        cause = (f"the stiffest spring is spring {j} (ks = {d['ks']:g} N/m, "
                 f"kd = {d['kd']:g} N s/m, between particles {d['pair'][0]} and "
                 f"{d['pair'][1]}; particle {i} of mass {d['mass']:g} kg), "
                 f"omega_max = {omega:.4g} rad/s")
        return Stiffness(rows, float(drows.max()), cause, d)
