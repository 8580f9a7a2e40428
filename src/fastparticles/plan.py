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

from .forces import bind_stages
from .kernels import cells as kcells
from .kernels import collisions as kc
from .kernels import forces as kf
from .kernels import fused as kfused
from .kernels import guard as kguard
from . import plan_compiled as _compiled
from .plan_view import PlanView
from .planes import PlaneSet as _Planes

__all__ = ["Plan", "PlanView", "Contacts", "ImplicitOperator"]

#: Scenes with springs and this many particles, up to ``STAGED_SPRINGS[1]``,
#: take the staged derivative (each spring once, then the CSR gather) instead
#: of the one-pass kernel (each spring at both ends): measured 1.2-2x faster
#: there on the bench cloth, 0.8x at 1e6 where the per-spring array's traffic
#: costs more than the second square root and division saves
#: (``bench/spring_layouts.py``, docs/performance-springs.md).  Same bits.
STAGED_SPRINGS = (1_000, 500_000)

#: Whether fixed-step methods run their chunks of steps as one compiled call
#: where the scene allows (:meth:`Plan.compiled_chunk`); False: every step
#: from Python, as before (same bits either way; tests compare the two).
COMPILED = True

#: The planes as the adaptive method's contact events take them (``planes``: the
#: record ``(pp, pn, kr, mu)`` of ``kernels.contacts``, the Plan's stored one).
Contacts = namedtuple("Contacts", "inv_mass pp pn kr mu planes")
#: What implicit Euler's CG solve needs (``kernels.implicit.cg_solve``).
ImplicitOperator = namedtuple(
    "ImplicitOperator", "mass inv_mass kdrag count a b ks kd rest ptr spring sign")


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
        #: The force stages (``forces``), in stage order.
        self.forces = bind_stages(model)
        lanes = {st.lane: st for st in self.forces if st.lane is not None}
        #: Whether the one-pass derivative kernel carries every force
        #: (``kernels.forces.derivative_springs``: gravity, drag, springs).
        self.one_pass = len(lanes) == len(self.forces)
        # The fused kernels' parameters (None where the lane is absent).
        self.gravity = lanes["gravity"].g if "gravity" in lanes else None
        self.drag = lanes["drag"].k if "drag" in lanes else None
        self.springs = lanes["springs"].set if "springs" in lanes else None
        self.planes = _Planes(model.planes, dt) if model.planes else None
        self.pins = np.flatnonzero(model.pinned) if model.pinned.any() else None
        #: Radii (N,) when planes must stop the spheres' surfaces (some
        #: radius > 0 and planes present), else None: the point path.
        self.radius = model.radius if (model.planes and model.radius.any()) else None
        #: The periodic wrap ``(lo, hi, periodic)`` in the dtype, or None
        #: (no Box, or one with no periodic axis).
        box = model.box[0] if model.box else None
        self.wrap = ((np.array(box.lo, dt), np.array(box.hi, dt), np.array(box.periodic))
                     if box is not None and any(box.periodic) else None)
        #: Analyses of this plan by other modules (``stability``), by key:
        #: computed once per plan, and gone with it when the scene changes.
        self.cache = {}
        self._pick_kernels()

    def _pick_kernels(self):
        # Serial kernels for small scenes: thread start-up costs more there.
        n, dt = self.n, self.dtype
        self._clear = kf.clear.pick(n)
        self._accel = kf.accel.pick(n)
        self._collide = kc.planes.pick(n)
        self._collide_r = kc.planes_radius.pick(n)
        self._wrap = kcells.wrap.pick(n)
        self._one_pass = None
        staged = self.springs is not None and STAGED_SPRINGS[0] <= n < STAGED_SPRINGS[1]
        if self.one_pass and not staged:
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
        none = _Planes([], dt)
        self._no_planes = (none.pp, none.pn, none.kr, none.mu)
        # The kernels' parameter records, built once per scene contents (a
        # tuple built per call costs ~0.7 us a launch; a stored one ~0.1 us).
        self.planes_record = self._planes4
        self.grav_drag_record = (*self._g3, self._k, self.drag is not None)

    # -- what the scene contains ------------------------------------------------
    @property
    def independent(self):
        """True when no force couples particles or depends on time, and no
        step needs the sphere-plane path or the periodic wrap: each particle
        can then be advanced on its own (time fusion)."""
        return (not any(st.couples or st.time_dependent for st in self.forces)
                and self.radius is None and self.wrap is None)

    @property
    def has_planes(self):
        """Whether ``after_step`` may change the state (collision planes)."""
        return self.planes is not None

    @property
    def may_raise(self):
        """Whether evaluating the derivative may raise (``Stage.may_raise``)."""
        return any(st.may_raise for st in self.forces)

    @property
    def velocity_dependent(self):
        """Whether some force reads v (drag, spring damping, force fields)."""
        return any(st.velocity_dependent for st in self.forces)

    @property
    def gravity_norm(self):
        """``|g|`` [m/s^2], 0 without gravity."""
        g = self.gravity
        return math.hypot(*(float(q) for q in g)) if g is not None else 0.0

    def force_stages(self):
        """The force stages' names, in stage order."""
        return [st.name for st in self.forces]

    def history(self):
        """``{stage name: stage.history()}`` of the stages that have one."""
        return {st.name: h for st in self.forces if (h := st.history()) is not None}

    def restore_history(self, history):
        """Give each stage its part of :meth:`history` back (a checkpoint)."""
        for st in self.forces:
            if st.name in history:
                st.restore_history(history[st.name])

    def potential_energy(self, xs):
        """Potential energy [J] of every force that has one, at ``xs``."""
        pot = 0.0
        for st in self.forces:
            e = st.energy(xs, self.mass)
            if e is not None:
                pot += e
        return pot

    # -- what runs, for a method ----------------------------------------------
    def fused_for(self, method):
        """Whether ``method`` runs as one fused pass over this plan: a fused
        method, independent particles, every force in a lane of the kernel."""
        return method.fused_flag is not None and self.independent and self.one_pass

    def stages_for(self, method):
        """Stage names in run order for ``method``."""
        out = ["pins"] if self.pins is not None else []
        if self.fused_for(method):
            out.append(f"fused_{method.name}")
            return out
        out += ["clear_forces"] + self.force_stages() + ["gather_accel", method.name]
        if self.planes is not None:
            out.append("planes")
        if self.wrap is not None:
            out.append("wrap")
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
        detail = [st.describe() for st in self.forces]
        planes = f"planes ({self.planes.count})" if self.planes is not None else None
        if planes and self.radius is not None:
            planes += " against the spheres' surfaces"
        if self.wrap is not None:
            axes = "".join("xyz"[a] for a in range(3) if self.wrap[2][a])
            planes = (planes + ", " if planes else "") + f"periodic wrap ({axes})"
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

    # -- the launches --------------------------------------------------------
    def derivative(self, xs, vs, t, f, a):
        """The notes' derivative evaluation at state (xs, vs, t): clear ``f``,
        let every force present add into it, gather ``a = f / m``.

        When every force has a lane in it (gravity, drag, springs) this is
        one pass over the particles (``kernels.forces.derivative_springs``),
        with the same bits as the stages, except for scenes with springs of
        ``STAGED_SPRINGS`` particles, where the stages are faster.
        """
        if self._one_pass is not None:
            self._one_pass(xs, vs, self.mass, self.inv_mass, self.grav_drag_record, self._csr, f, a)
            return
        self.derivative_stages(xs, vs, t, f, a)

    def derivative_stages(self, xs, vs, t, f, a):
        """The derivative as separate stages, one kernel per force (the
        reference that the one-pass kernels are tested against)."""
        self._clear(f)
        for st in self.forces:
            st.add_forces(xs, vs, t, f)
        self._accel(f, self.inv_mass, a)

    def before_step(self, xs, vs):
        """Pinned particles hold still: their velocity is zeroed."""
        if self.pins is not None:
            vs[:, self.pins] = 0

    def v_rest(self, dt):
        """Normal speed below which a contact is resting: the speed gravity
        adds in two steps, so a particle at rest stays put."""
        last = self.cache.get("v_rest")
        if last is not None and last[0] == dt:  # per step: cached (~10 us of Python)
            return last[1]
        g = 0.0 if self.gravity is None else math.hypot(*(float(c) for c in self.gravity))
        with np.errstate(over="ignore"):
            v = self.dtype.type(min(2.0 * g * dt, np.finfo(self.dtype).max))
        self.cache["v_rest"] = (dt, v)
        return v

    def after_step(self, xs, vs, dt, drift=0.0):
        """Collisions with every plane, after each step of every method;
        ``drift`` [s] as in ``kernels.collisions.collide_one``; then the
        periodic wrap into ``[lo, hi)`` (which changes no force: pair
        distances use the minimum image)."""
        if self.planes is not None:
            if self.radius is None:
                self._collide(xs, vs, self.inv_mass, self.planes_record, self.v_rest(dt),
                              self.dtype.type(drift))
            else:
                self._collide_r(xs, vs, self.inv_mass, self.radius, self.planes_record,
                                self.v_rest(dt), self.dtype.type(drift))
        if self.wrap is not None:
            self._wrap(xs, *self.wrap)

    def free_run(self, xs, vs, dt, n, symplectic):
        """``n`` time-fused explicit steps of independent particles
        (``kernels.fused.explicit_free``).  Chunking a run in steps gives the
        same bits as one call (every value goes through memory in the dtype
        either way)."""
        kernel = kfused.explicit_free.pick(self.n)
        kernel(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], self.mass, self.inv_mass,
               self.grav_drag_record, self.planes_record, self.v_rest(dt), self.dtype.type(dt), n,
               symplectic)

    def free_run_guarded(self, xs, vs, dt, n, symplectic, sx, sv, out0, out1, slice_size):
        """:meth:`free_run` as one launch of ``kernels.guard.fused_guarded``:
        slices of ``slice_size`` particles, each copied to the snapshot
        ``sx, sv`` and scanned before and after its steps while in cache.
        Returns ``(xmax0, vmax0, bad0, xmax1, vmax1, bad1)``."""
        return kguard.fused_guarded.pick(self.n)(
            xs, vs, sx, sv, self.mass, self.inv_mass, self.grav_drag_record, self.planes_record,
            self.v_rest(dt), self.dtype.type(dt), n, symplectic, slice_size, out0, out1)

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
        planes = self.planes_record if self.radius is None else self._no_planes
        kernel(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], a[0], a[1], a[2], self.inv_mass,
               planes, self.v_rest(dt), self.dtype.type(dt), symplectic)
        if self.radius is not None:  # the sphere-plane path (and the wrap): after_step's
            self.after_step(xs, vs, dt, dt if symplectic else 0.0)
        elif self.wrap is not None:
            self._wrap(xs, *self.wrap)

    def compiled_chunk(self, spec, work, xs, vs, f, dt, nodes=None):
        """A runner of whole chunks of fixed steps in one compiled call
        (``kernels.stepping``), or None where this scene does not qualify
        (then the method steps from Python).

        Qualifies (``plan_compiled``): :data:`COMPILED`, forces among
        gravity, drag, springs and force fields, no sphere radii and no
        periodic wrap; pins and planes are taken inside.  ``spec`` is the
        method's ``(kind, A, b, used, symplectic, drift)``
        (``stepping.TABLEAU``, ``UPDATE`` or ``VERLET``; ``drift`` [s] the
        contact drift); ``work`` its work arrays; ``nodes`` its tableau's
        ``c`` (the stage times force fields see).  The runner ``run(steps,
        fresh, t0, first)`` takes ``steps`` steps from step ``first`` of a
        call that started at ``t0`` and returns Verlet's reuse flag
        (``fresh`` in).  An adaptive method's spec
        (``kernels.adaptive_loop.ADAPTIVE``) gets that module's runner
        (``dt``: the call's span; planes are its contact events, as
        :meth:`contacts` gives them).
        """
        if not COMPILED:
            return None
        one = self._one_pass is not None
        return _compiled.runner(self, not one, self._csr if one else None, spec, work, xs, vs,
                                f, dt, nodes)

    def contacts(self):
        """The planes for contact events (:class:`Contacts`), or None (also
        for spheres: their planes are applied after each accepted step)."""
        p = self.planes
        if p is None or self.radius is not None:
            return None
        return Contacts(self.inv_mass, p.pp, p.pn, p.kr, p.mu, self.planes_record)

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
