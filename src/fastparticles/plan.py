"""Which stages a scene runs each step, built from what the scene contains.

One Plan per scene contents (not per method): a force kind that is absent
has no stage and launches no kernel; the plan is rebuilt whenever the scene
changes.  The Plan owns every kernel launch of a step (the derivative, the
fused free-particle runs, the fused update, the planes); methods reach it
only through the system protocol (``methods.base.ParticleSystem``).
``plan.describe(method)`` (and ``str`` of ``plan.view(method)``) names only
what runs for that method; the plan reads the method's ``name`` and
``fused_flag`` and imports no method module.
"""

from collections import namedtuple

import math

import numpy as np

from .kernels import collisions as kc
from .kernels import forces as kf
from .kernels import fused as kfused
from .kernels import guard as kguard

__all__ = ["Plan", "PlanView", "Contacts", "ImplicitOperator"]

#: The planes as the adaptive method's contact events take them.
Contacts = namedtuple("Contacts", "inv_mass pp pn kr mu")
#: What implicit Euler's CG solve needs (``kernels.implicit.cg_solve``).
ImplicitOperator = namedtuple(
    "ImplicitOperator", "mass inv_mass kdrag count a b ks kd rest ptr spring sign")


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

    Built by ``Scene`` once per scene contents; every method steps it through
    ``methods.base.ParticleSystem``, which calls only the launches below, so
    no force code lives in a method.

    Parameters
    ----------
    model : Model
    default : method object
        The method ``str(plan)`` and ``plan.stages`` describe (a plain
        ``scene.plan()``); ``describe(method)`` describes any other.
    """

    def __init__(self, model, default):
        dt = model.dtype
        self.n = model.n
        self.dtype = dt
        self.default = default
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
        #: Analyses of this plan by other modules (``stability``), by key:
        #: computed once per plan, and gone with it when the scene changes.
        self.cache = {}
        self._pick_kernels()

    def _pick_kernels(self):
        # Serial kernels for small scenes: thread start-up costs more there.
        n, dt = self.n, self.dtype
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
        zero = dt.type(0)
        self._g3 = self.gravity if self.gravity is not None else (zero, zero, zero)
        self._k = self.drag if self.drag is not None else zero
        p = self.planes if self.planes is not None else _Planes([], dt)
        self._planes4 = (p.pp, p.pn, p.kr, p.mu)

    # -- what the scene contains ------------------------------------------------
    @property
    def independent(self):
        """True when no force couples particles or depends on time: each
        particle can then be advanced on its own (time fusion)."""
        return self.springs is None and not self.fields

    @property
    def has_planes(self):
        """Whether ``after_step`` may change the state (collision planes)."""
        return self.planes is not None

    @property
    def velocity_dependent(self):
        """Whether some force reads v (drag, spring damping, force fields)."""
        s = self.springs
        return bool(self.drag is not None or self.fields or (
            s is not None and np.any(s.kd != 0)))

    @property
    def gravity_norm(self):
        """``|g|`` [m/s^2], 0 without gravity."""
        g = self.gravity
        return math.hypot(*(float(q) for q in g)) if g is not None else 0.0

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

    # -- what runs, for a method ----------------------------------------------
    def fused_for(self, method):
        """Whether ``method`` runs as one fused pass over this plan."""
        return method.fused_flag is not None and self.independent

    def stages_for(self, method):
        """Stage names in run order for ``method``."""
        out = ["pins"] if self.pins is not None else []
        if self.fused_for(method):
            out.append(f"fused_{method.name}")
            return out
        out += ["clear_forces"] + self.force_stages() + ["gather_accel", method.name]
        if self.planes is not None:
            out.append("planes")
        return out

    @property
    def stages(self):
        """Stage names in run order, for the plan's default method."""
        return self.stages_for(self.default)

    def describe(self, method):
        """What runs each step for ``method``, one line per phase."""
        lines = [f"Plan: {self.n} particles, {self.dtype.name}, method {method.name}"]
        if self.pins is not None:
            lines.append(f"  before each step: pins (hold {self.pins.size} particles)")
        detail = [self._describe(s) for s in self.force_stages()]
        planes = f"planes ({self.planes.count})" if self.planes is not None else None
        if self.fused_for(method):
            parts = detail + ([planes] if planes else [])
            lines.append(f"  fused {method.name}: one pass per particle over all steps: "
                         + (", ".join(parts) if parts else "free flight"))
            return "\n".join(lines)
        chain = ["clear forces"] + detail + ["a = f / m"]
        lines.append("  derivative: " + " -> ".join(chain))
        lines.append(f"  step: {method.name}")
        if planes:
            lines.append(f"  after each step: {planes}")
        return "\n".join(lines)

    def __str__(self):
        return self.describe(self.default)

    __repr__ = __str__

    def view(self, method):
        """This plan as seen by ``method`` (its ``str`` and ``stages``)."""
        return PlanView(self, method)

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
            gx, gy, gz = self._g3
            self._one_pass(xs, vs, self.mass, self.inv_mass, gx, gy, gz, self._k,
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
        """Gravity, drag and planes as the fused kernels take them (absent
        ones as zeros / empty arrays): ``(gx, gy, gz, k, pp, pn, kr, mu)``,
        for timing the kernels alone (``bench.threshold``)."""
        return (*self._g3, self._k, *self._planes4)

    def plane_params(self):
        """The planes as the fused kernels take them, ``(pp, pn, kr, mu)``."""
        return self._planes4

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

    def free_run(self, xs, vs, dt, n, symplectic):
        """``n`` time-fused explicit steps of independent particles
        (``kernels.fused.explicit_free``).  Chunking a run in steps gives the
        same bits as one call (every value goes through memory in the dtype
        either way)."""
        kernel = kfused.explicit_free.pick(self.n)
        kernel(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], self.mass, self.inv_mass, *self._g3,
               self._k, *self._planes4, self.v_rest(dt), self.dtype.type(dt), n, symplectic,
               self.drag is not None)

    def free_run_guarded(self, xs, vs, dt, n, symplectic, sx, sv, out0, out1, slice_size):
        """:meth:`free_run` as one launch of ``kernels.guard.fused_guarded``:
        slices of ``slice_size`` particles, each copied to the snapshot
        ``sx, sv`` and scanned before and after its steps while in cache.
        Returns ``(xmax0, vmax0, bad0, xmax1, vmax1, bad1)``."""
        return kguard.fused_guarded.pick(self.n)(
            xs, vs, sx, sv, self.mass, self.inv_mass, *self._g3, self._k, *self._planes4,
            self.v_rest(dt), self.dtype.type(dt), n, symplectic, self.drag is not None,
            slice_size, out0, out1)

    def free_bounds(self, xmax, vmax, span):
        """Bounds ``(max|x|, max|v|)`` after ``span`` [s] of free flight from
        the maxima ``xmax``, ``vmax``: ``|v|`` grows by at most ``|g|`` per
        second (drag and planes never add speed), ``|x|`` by at most twice
        ``|v|`` (the contact and friction corrections); None when they would
        not stay well inside the dtype's range."""
        if self.planes is not None:
            xmax = max(xmax, float(np.abs(self.planes.pp).max()))
        vbound = vmax + self.gravity_norm * span
        xbound = xmax + 2.0 * vbound * span
        if not max(vbound, xbound) < math.sqrt(float(np.finfo(self.dtype).max)):
            return None
        return xbound, vbound

    def fused_update(self, xs, vs, a, dt, symplectic):
        """One explicit Euler update from the acceleration ``a`` and the
        planes, in one pass (``kernels.fused.explicit_update``): the same
        operations as the method's step and :meth:`after_step`."""
        kernel = kfused.explicit_update.pick(self.n)
        kernel(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], a[0], a[1], a[2], self.inv_mass,
               *self._planes4, self.v_rest(dt), self.dtype.type(dt), symplectic)

    def contacts(self):
        """The planes for contact events (:class:`Contacts`), or None."""
        p = self.planes
        if p is None:
            return None
        return Contacts(self.inv_mass, p.pp, p.pn, p.kr, p.mu)

    def implicit_operator(self):
        """The arrays of implicit Euler's CG solve (:class:`ImplicitOperator`):
        masses, drag, and the springs with their CSR incidence (empty
        without springs)."""
        op = self.cache.get("implicit_operator")
        if op is None:
            s, dt = self.springs, self.dtype
            kdrag = self.drag if self.drag is not None else dt.type(0)
            if s is not None:
                op = ImplicitOperator(self.mass, self.inv_mass, kdrag, s.count, s.a, s.b, s.ks,
                                      s.kd, s.rest, s.ptr, s.spring, s.sign)
            else:
                none = np.zeros(0, np.int64)
                zero = np.zeros(0, dt)
                op = ImplicitOperator(self.mass, self.inv_mass, kdrag, 0, none, none, zero,
                                      zero, zero, np.zeros(self.n + 1, np.int64), none, zero)
            self.cache["implicit_operator"] = op
        return op


class PlanView:
    """A :class:`Plan` as seen by one method (``scene.plan(method)``): its
    ``str`` and ``stages`` are that method's; everything else is the plan's
    (one Plan, and one set of CSR structures, per scene contents)."""

    def __init__(self, plan, method):
        self.plan = plan
        self.method = method

    @property
    def stages(self):
        return self.plan.stages_for(self.method)

    def __getattr__(self, name):
        return getattr(self.plan, name)

    def __str__(self):
        return self.plan.describe(self.method)

    __repr__ = __str__
