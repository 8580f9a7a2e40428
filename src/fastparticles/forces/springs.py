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
        _checks.pairs(pairs, "Springs.pairs", n, shape_desc="(n_springs, 2)")
        if self.rest is None:
            x64 = xs.astype(np.float64)
            rest = np.linalg.norm(x64[:, pairs[:, 0]] - x64[:, pairs[:, 1]], axis=0)
        else:
            rest = self.rest
        return (pairs, self.ks, self.kd, rest)

    def __len__(self) -> int:
        return self.pairs.shape[0]

    def __repr__(self) -> str:
        return f"Springs({len(self)} springs)"


class SpringSet:
    """All spring sets of a scene, concatenated, with the CSR incidence."""

    def __init__(self, model, dtype):
        sets = model.springs
        pairs = np.concatenate([p for p, *_ in sets])
        self.count = pairs.shape[0]
        self.sets = len(sets)
        self.a = np.ascontiguousarray(pairs[:, 0])
        self.b = np.ascontiguousarray(pairs[:, 1])
        self.ks = np.concatenate([s[1] for s in sets]).astype(dtype)
        self.kd = np.concatenate([s[2] for s in sets]).astype(dtype)
        self.rest = np.concatenate([s[3] for s in sets]).astype(dtype)
        # CSR incidence: for particle i, entries ptr[i]:ptr[i+1] list its
        # springs in spring order, sign +1 at end a and -1 at end b.
        ends = np.concatenate([self.a, self.b])
        springs = np.concatenate([np.arange(self.count)] * 2)
        signs = np.concatenate([np.ones(self.count), -np.ones(self.count)]).astype(dtype)
        order = np.lexsort((springs, ends))
        self.spring = np.ascontiguousarray(springs[order])
        self.sign = np.ascontiguousarray(signs[order])
        self.ptr = np.zeros(model.n + 1, np.int64)
        np.cumsum(np.bincount(ends, minlength=model.n), out=self.ptr[1:])
        self._dtype = dtype
        self._fs = None
        # For the one-pass kernel (forces.derivative_springs): per incidence
        # the other end, the rest length and an index into small (ks, kd)
        # tables, so a step streams 13 bytes per incidence (float64) and
        # writes no per-spring array.
        idx = np.int32 if model.n < 2**31 else np.int64
        other = np.concatenate([self.b, self.a])[order]
        self.other = np.ascontiguousarray(other.astype(idx))
        self.rest_inc = np.ascontiguousarray(self.rest[self.spring])
        self.ks_t, self.kd_t, cls = self._tables(sets, dtype)
        self.cls = np.ascontiguousarray(cls[self.spring])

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
            cls = np.concatenate([np.full(len(s[0]), c) for c, s in enumerate(live)])
        else:
            ks, kd, cls = self.ks, self.kd, np.arange(self.count)
        small = np.uint8 if ks.shape[0] <= 256 else np.int32
        return np.ascontiguousarray(ks), np.ascontiguousarray(kd), cls.astype(small)


class SpringsStage(Stage):
    """Every spring set of the scene: per-spring forces, then a CSR gather
    (``kernels.forces.spring_forces`` / ``spring_gather``); the Plan's
    one-pass kernel takes :attr:`set`'s incidence arrays instead."""

    name = "springs"
    lane = "springs"
    couples = True

    def __init__(self, springs, n):
        self.set = springs
        self.velocity_dependent = bool(np.any(springs.kd != 0))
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
        s, n = self.set, w.shape[0]
        a, b = s.a, s.b
        ks = s.ks.astype(np.float64)
        kd = s.kd.astype(np.float64)
        wa, wb = w[a], w[b]
        g = np.sqrt(wa * wb)
        rows = np.bincount(a, ks * (wa + g), n) + np.bincount(b, ks * (wb + g), n)
        drows = np.bincount(a, kd * (wa + g), n) + np.bincount(b, kd * (wb + g), n)
        i = int(np.argmax(rows))
        if not rows[i] > 0:
            return Stiffness(rows, float(drows.max()), None, None)
        at = np.flatnonzero((a == i) | (b == i))
        j = int(at[np.argmax(ks[at])])
        d = dict(particle=i, spring=j, ks=float(ks[j]), kd=float(kd[j]),
                 pair=(int(a[j]), int(b[j])), mass=float(mass[i]))
        omega = math.sqrt(max(float(rows[i]), 0.0))
        cause = (f"the stiffest spring is spring {j} (ks = {d['ks']:g} N/m, "
                 f"kd = {d['kd']:g} N s/m, between particles {d['pair'][0]} and "
                 f"{d['pair'][1]}; particle {i} of mass {d['mass']:g} kg), "
                 f"omega_max = {omega:.4g} rad/s")
        return Stiffness(rows, float(drows.max()), cause, d)
