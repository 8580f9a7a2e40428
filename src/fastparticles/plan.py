"""Which stages a scene runs each step, built from what the scene contains.

A force kind that is absent has no stage and launches no kernel; the plan is
rebuilt whenever the scene changes.  ``str(plan)`` names only what runs.
"""

import math

import numpy as np

from .kernels import collisions as kc
from .kernels import forces as kf

__all__ = ["Plan"]


class _Springs:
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


class _Planes:
    def __init__(self, planes, dtype):
        self.count = len(planes)
        self.pp = np.array([p.point for p in planes], dtype=dtype).reshape(-1, 3)
        self.pn = np.array([p.normal for p in planes], dtype=dtype).reshape(-1, 3)
        self.kr = np.array([p.restitution for p in planes], dtype=dtype)
        self.mu = np.array([p.friction for p in planes], dtype=dtype)


class Plan:
    """The stages one scene runs, and the launches that run them.

    Built by ``Scene``; integrators call :meth:`derivative`,
    :meth:`before_step` and :meth:`after_step` and nothing else, so no force
    code lives in an integrator.
    """

    def __init__(self, model, method=None):
        dt = model.dtype
        self.n = model.n
        self.dtype = dt
        self.method = method
        self.mass = model.mass
        self.inv_mass = model.inv_mass
        g = np.sum([f.g for f in model.gravity], axis=0) if model.gravity else None
        self.gravity = None if g is None or not np.any(g) else tuple(dt.type(c) for c in g)
        k = sum(f.k for f in model.drag)
        self.drag = dt.type(k) if k > 0 else None
        self.springs = _Springs(model, dt) if model.springs and sum(
            len(p) for p, *_ in model.springs) else None
        self.fields = [f.fn for f in model.fields]
        self.planes = _Planes(model.planes, dt) if model.planes else None
        self.pins = np.flatnonzero(model.pinned) if model.pinned.any() else None
        # Serial kernels for small scenes: thread start-up costs more there.
        n = self.n
        self._clear = kf.clear.pick(n)
        self._gravity = kf.gravity.pick(n)
        self._drag = kf.drag.pick(n)
        self._field = kf.field.pick(n)
        self._accel = kf.accel.pick(n)
        self._collide = kc.planes.pick(n)
        if self.springs is not None:
            self._spring_forces = kf.spring_forces.pick(self.springs.count)
            self._spring_gather = kf.spring_gather.pick(n)
        if not self.fields:
            # One pass for the whole derivative; without springs its CSR is
            # empty (one launch instead of clear, gravity, drag and accel).
            self._one_pass = kf.derivative_springs.pick(n)
            sp = self.springs
            self._csr = ((sp.ptr, sp.other, sp.rest_inc, sp.cls, sp.ks_t, sp.kd_t)
                         if sp is not None else
                         (np.zeros(n + 1, np.int64), np.zeros(0, np.int32), np.zeros(0, dt),
                          np.zeros(0, np.uint8), np.zeros(0, dt), np.zeros(0, dt)))

    # -- what runs ---------------------------------------------------------
    @property
    def independent(self):
        """True when no force couples particles or depends on time: each
        particle can then be advanced on its own (time fusion)."""
        return self.springs is None and not self.fields

    def force_stages(self):
        out = []
        if self.gravity is not None:
            out.append("gravity")
        if self.drag is not None:
            out.append("drag")
        if self.springs is not None:
            out.append("springs")
        if self.fields:
            out.append("force_fields")
        return out

    @property
    def stages(self):
        """Stage names in run order, for the plan's method (or the generic
        explicit path when no method was given)."""
        from .integrators import get

        integ = get(self.method or "euler")
        out = ["pins"] if self.pins is not None else []
        if integ.fused_with(self):
            out.append(f"fused_{integ.name}")
            return out
        out += ["clear_forces"] + self.force_stages() + ["gather_accel", integ.name]
        if self.planes is not None:
            out.append("planes")
        return out

    def __str__(self):
        from .integrators import get

        integ = get(self.method or "euler")
        lines = [f"Plan: {self.n} particles, {self.dtype.name}, method {integ.name}"]
        if self.pins is not None:
            lines.append(f"  before each step: pins (hold {self.pins.size} particles)")
        detail = {s: self._describe(s) for s in self.force_stages()}
        planes = f"planes ({self.planes.count})" if self.planes is not None else None
        if integ.fused_with(self):
            parts = [detail[s] for s in self.force_stages()] + ([planes] if planes else [])
            lines.append(f"  fused {integ.name}: one pass per particle over all steps: "
                         + (", ".join(parts) if parts else "free flight"))
            return "\n".join(lines)
        chain = ["clear forces"] + [detail[s] for s in self.force_stages()] + ["a = f / m"]
        lines.append("  derivative: " + " -> ".join(chain))
        lines.append(f"  step: {integ.name}")
        if planes:
            lines.append(f"  after each step: {planes}")
        return "\n".join(lines)

    __repr__ = __str__

    def _describe(self, stage):
        if stage == "gravity":
            return "gravity g = ({:g}, {:g}, {:g})".format(*self.gravity)
        if stage == "drag":
            return f"drag k = {self.drag:g}"
        if stage == "springs":
            return f"springs ({self.springs.count} in {self.springs.sets} set(s), CSR gather)"
        return f"force fields ({len(self.fields)})"

    # -- the launches --------------------------------------------------------
    def derivative(self, xs, vs, t, f, a):
        """The notes' derivative evaluation at state (xs, vs, t): clear ``f``,
        let every force present add into it, gather ``a = f / m``.

        Without force fields this is one pass over the particles
        (``forces.derivative_springs``), with the same bits as the stages.
        """
        if not self.fields:
            zero = self.dtype.type(0)
            gx, gy, gz = self.gravity if self.gravity is not None else (zero, zero, zero)
            k = self.drag if self.drag is not None else zero
            self._one_pass(xs, vs, self.mass, self.inv_mass, gx, gy, gz, k,
                           self.drag is not None, *self._csr, f, a)
            return
        self.derivative_stages(xs, vs, t, f, a)

    def derivative_stages(self, xs, vs, t, f, a):
        """The derivative as separate stages, one kernel per force (the
        reference that the one-pass kernels are tested against)."""
        self._clear(f)
        if self.gravity is not None:
            gx, gy, gz = self.gravity
            self._gravity(self.mass, gx, gy, gz, f)
        if self.drag is not None:
            self._drag(vs, self.drag, f)
        if self.springs is not None:
            s = self.springs
            self._spring_forces(xs, vs, s.a, s.b, s.ks, s.kd, s.rest, s.fs)
            self._spring_gather(s.fs, s.ptr, s.spring, s.sign, f)
        for fn in self.fields:
            self._field(xs, vs, t, fn, f)
        self._accel(f, self.inv_mass, a)

    def free_params(self):
        """Gravity, drag and planes as the fused kernels take them
        (absent ones as zeros / empty arrays)."""
        zero = self.dtype.type(0)
        g = self.gravity if self.gravity is not None else (zero, zero, zero)
        k = self.drag if self.drag is not None else zero
        p = self.planes if self.planes is not None else _Planes([], self.dtype)
        return (*g, k, p.pp, p.pn, p.kr, p.mu)

    def before_step(self, xs, vs):
        """Pinned particles hold still: their velocity is zeroed."""
        if self.pins is not None:
            vs[:, self.pins] = 0

    def v_rest(self, dt):
        """Normal speed below which a contact is resting: the speed gravity
        adds in two steps, so a particle at rest stays put."""
        g = 0.0 if self.gravity is None else math.hypot(*(float(c) for c in self.gravity))
        with np.errstate(over="ignore"):
            return self.dtype.type(min(2.0 * g * dt, np.finfo(self.dtype).max))

    def after_step(self, xs, vs, dt, drift=0.0):
        """Collisions with every plane, after each step of every method;
        ``drift`` [s] as in ``kernels.collisions.collide_one``."""
        if self.planes is not None:
            p = self.planes
            self._collide(xs, vs, self.inv_mass, p.pp, p.pn, p.kr, p.mu, self.v_rest(dt),
                          self.dtype.type(drift))
