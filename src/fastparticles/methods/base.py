"""The system protocol, the particle system, the method base class and the
one driver of every fixed-step method.

A method never computes a force.  It steps a *system*, an object with

- ``n``, ``dtype``, ``rows`` (values per particle in the flat state ``y``:
  6 for particles ``[x; v]``, 3 for tracers ``[x]``), ``second_order``;
- capability flags: ``fusable`` (the plan's fused kernels apply: particles
  with mass), ``independent`` (no force couples particles or depends on
  time: the whole run may be one fused pass), ``alters_state`` (whether
  ``after_step`` may change the state), ``velocity_dependent`` (forces read v),
  ``may_raise`` (a derivative evaluation may raise: user code);
- ``pack(state, y)`` / ``unpack(y, state)``: state <-> ``y`` of shape
  (rows, n); ``rhs(t, y, dy)``: ``dy = F(y, t)``, the notes' derivative;
- ``before_step(state)`` (pins), ``after_step(state, dt, drift)`` (planes);
- for second-order systems: ``accel(xs, vs, t, a)``, the acceleration;
- ``compiled_chunk(method, state, dt)``: a runner that takes a chunk of steps in
  one compiled call, or None (the steps are taken from Python);
- for the guard: ``reference_rates()``, ``stable_dt(method)``,
  ``explain(method, dt)``;
- where ``fusable``: ``free_run``, ``free_run_guarded``, ``free_bounds``,
  ``fused_update`` (the Plan's fused launches), ``contacts()`` and
  ``implicit_operator()``.

:class:`ParticleSystem` gives a scene's :class:`~fastparticles.plan.Plan`
this interface; ``tracers.FieldSystem`` gives it to a flow field.
"""

import numpy as np

from .. import stability
from ..guard import CHECK_EVERY, Guard
from ..kernels import stepping as kstep
from .registry import first_order_names, get, names

__all__ = ["Method", "ParticleSystem", "Stages", "flat", "record_times", "step_count",
           "step_time", "MAX_STEPS", "LAND_RTOL"]

#: Default cap on the steps of one call (``max_steps=`` of ``Scene.step``,
#: ``Scene.run`` and ``Tracers``): a fixed-step call that needs more is a
#: ValueError before any step (a dt far too small, e.g. ``dt=1e-300``, would
#: otherwise run for ever), and an adaptive call that takes more accepted
#: steps stops with InstabilityError at the last accepted step.
MAX_STEPS = 10 ** 9


class ParticleSystem:
    """A scene's plan as a first-order system ``y = [x; v]``,
    ``F(y, t) = [v; f(x, v, t) / m]``, with ``plan.derivative`` as the only
    force code.  ``f`` is the (3, N) force accumulator it writes into."""

    rows = 6
    second_order = True
    fusable = True

    def __init__(self, plan, f):
        self.plan = plan
        self.n = plan.n
        self.dtype = plan.dtype
        self.f = f
        self.alters_state = plan.has_planes
        self.independent = plan.independent
        # Forces that read v: the Verlet step evaluates them at a predicted v.
        self.velocity_dependent = plan.velocity_dependent
        self.may_raise = plan.may_raise

    def pack(self, state, y):
        y[:3] = state.xs
        y[3:] = state.vs

    def unpack(self, y, state):
        state.xs[...] = y[:3]
        state.vs[...] = y[3:]

    def rhs(self, t, y, dy):
        dy[:3] = y[3:]
        self.plan.derivative(y[:3], y[3:], t, self.f, dy[3:])

    def accel(self, xs, vs, t, a):
        self.plan.derivative(xs, vs, t, self.f, a)

    def before_step(self, state):
        self.plan.before_step(state.xs, state.vs)

    def after_step(self, state, dt, drift=0.0):
        self.plan.after_step(state.xs, state.vs, dt, drift)

    # -- the fused launches (the plan runs them) ------------------------------
    def free_run(self, state, dt, n, symplectic):
        self.plan.free_run(state.xs, state.vs, dt, n, symplectic)

    def free_run_guarded(self, state, dt, n, symplectic, work):
        return self.plan.free_run_guarded(state.xs, state.vs, dt, n, symplectic, *work)

    def free_bounds(self, xmax, vmax, span):
        return self.plan.free_bounds(xmax, vmax, span)

    def fused_update(self, state, a, dt, symplectic):
        self.plan.fused_update(state.xs, state.vs, a, dt, symplectic)

    def compiled_chunk(self, method, state, dt):
        """A runner of whole chunks of ``method``'s fixed steps (or of an
        adaptive method's steps, ``dt`` its span) in one compiled call
        (``Plan.compiled_chunk``), or None (steps from Python, also for a
        subclass that overrides a step hook: the loop would skip it)."""
        if any(getattr(type(self), k) is not getattr(ParticleSystem, k) for k in _HOOKS):
            return None
        got = method.compiled_spec(self, state)
        if got is None:
            return None
        spec, work = got
        # The tableau's nodes: the stage times a force field sees.
        nodes = method.c
        return self.plan.compiled_chunk(spec, work, state.xs, state.vs, self.f, dt, nodes)

    def contacts(self):
        return self.plan.contacts()

    def implicit_operator(self):
        return self.plan.implicit_operator()

    # -- for the guard ----------------------------------------------------------
    def reference_rates(self):
        """``(|g|, omega_max)``: the rates in the guard's reference scale."""
        return self.plan.gravity_norm, stability.analysis(self.plan).omega

    def stable_dt(self, method):
        return stability.stable_dt(self.plan, method)

    def explain(self, method, dt):
        return stability.explain(self.plan, method, dt, others(self, method))


#: Particle-steps of one compiled call when no guard splits the run into
#: chunks (``check_every=0``): about a second at most, so that an interrupt
#: is seen; the bits do not depend on it.
COMPILED_WORK = 10 ** 7

#: What a compiled chunk does in place of calling these methods.
_HOOKS = ("rhs", "accel", "before_step", "after_step", "fused_update")


def others(system, method):
    """``(name, stable_dt)`` of every registered fixed-step method other than
    ``method`` that can step ``system``, each asked through the system
    protocol (``system.stable_dt``): the candidates a blow-up's fix names."""
    out = []
    for name in names():
        m = get(name)
        if m is method or m.adaptive or not (m.first_order_ok or system.second_order):
            continue
        out.append((name, system.stable_dt(m)))
    return out


def flat(a):
    return a.reshape(-1)


class Method:
    """Base class: ``step`` advances the state by one step of ``dt``;
    :meth:`advance` is the driver of every fixed-step method.

    Attributes
    ----------
    name : str
        Registry key.
    order : int
        Global order of accuracy.
    adaptive : bool
        True for methods that choose their own step (``advance_to``).
    first_order_ok : bool
        Whether the method can step a first-order system such as tracers.
    fused_flag : bool or None
        For fused explicit methods: the ``symplectic`` flag of the Plan's
        fused launches; None when there is no fused kernel.
    contact_drift : float
        The part of a step's velocity change that its position update uses,
        as a fraction of dt, under constant acceleration (0: forward Euler,
        1: symplectic/implicit Euler, 1/2: Verlet and Runge-Kutta).  Friction
        at a plane takes that motion back out (``collisions.collide_one``).
    stability_limits : tuple or None
        ``(y_I, y_R)`` (``stability``), or None for a method whose limits
        come from its Butcher tableau (``butcher``).
    butcher : tuple or None
        ``(A, b)`` of an explicit Runge-Kutta method, else None.
    composition : tuple or None
        ``(drifts, kicks)`` of a drift-kick splitting method (``x += d_i h v``
        then ``v += k_i h a``, in turn, one more drift than kicks): its
        limits are computed from it (``stability``); else None.
    explicit_limits : tuple or None
        For a method that treats some forces implicitly (implicit Euler):
        ``(y_I, y_R)`` for the stiffness of the forces it takes explicitly
        (stages with ``implicit = False``); None otherwise.
    c : tuple or None
        A Runge-Kutta method's nodes (the stage times a force field sees in
        a compiled chunk, as fractions of the step); None for the others.
    """

    name = ""
    order = 0
    adaptive = False
    first_order_ok = True
    fused_flag = None
    contact_drift = 0.5
    stability_limits = None
    butcher = None
    composition: tuple | None = None
    explicit_limits: tuple | None = None
    c: tuple | None = None

    def step(self, system, state, t, dt):  # pragma: no cover - abstract
        raise NotImplementedError

    def fused_with(self, system):
        """Whether this method runs as one fused pass for ``system``."""
        return self.fused_flag is not None and system.fusable and system.independent

    def check_system(self, system):
        if not (self.first_order_ok or system.second_order):
            ok = ", ".join(first_order_names())
            raise ValueError(f"method: {self.name!r} needs particles with mass (x and v); "
                             f"for tracers use one of {ok}")

    def begin(self, system, state):
        """Called once before a run of generic steps (methods with caches
        reset them)."""

    def compiled_spec(self, system, state):
        """``(spec, work)`` for a compiled chunk of steps
        (``system.compiled_chunk``), or None where the method has no compiled
        loop: ``spec = (kind, A, b, used, symplectic, drift)`` with ``kind``
        a code of ``kernels.stepping``, ``work`` the loop's work arrays.
        Here: the Euler update of a fused method on coupled particles."""
        if self.fused_flag is None:
            return None
        return ((kstep.UPDATE, None, None, 0, self.fused_flag, self.contact_drift),
                (state.scratch("a"),))

    def compiled_flag(self, state):
        """The per-run flag a compiled chunk carries in (Verlet's reuse)."""
        return False

    def set_compiled_flag(self, state, flag):
        """Store the flag a compiled chunk returned."""

    def advance(self, system, state, dt, n, check_every=CHECK_EVERY, guard=None):
        """Take ``n`` steps of ``dt``; ``state.t`` ends at ``t0 + n dt``.

        The steps run in chunks of ``check_every`` (0: no checks), each
        followed by a blow-up check (:class:`~fastparticles.guard.Guard`);
        ``guard``: a guard that spans a longer call (``Scene.run``), else
        this call has its own.  Three ways to take the steps: one fused pass
        for independent particles (``free``), the derivative then the fused
        update and planes (``update``, coupled particles of a fused method),
        or the method's own ``step`` (``generic``)."""
        t0 = state.t
        if n == 0:
            return
        self.check_system(system)
        fused = self.fused_with(system)
        update = not fused and self.fused_flag is not None and system.fusable
        own = guard is None and check_every
        if own:
            # The fused path takes its start snapshot slice by slice.
            guard = Guard(system, state, self, dt, n * dt, check_every, start=not fused)
        if not (fused or update):
            self.begin(system, state)
        step = self._update_step if update else self._generic_step
        # One compiled call per chunk where the system offers one (None: e.g.
        # tracers' flow field, or a scene the compiled loop does not cover).
        run = None if fused else system.compiled_chunk(self, state, dt)
        done = 0
        while done < n:
            c = n - done if guard is None else guard.chunk(n - done)
            if run is not None and guard is None:
                # Without checks, calls of about COMPILED_WORK particle-steps:
                # Ctrl-C is seen between them (no Python runs inside one).
                c = min(c, max(1, COMPILED_WORK // max(system.n, 1)))
            if fused:
                system.before_step(state)
                self._free_chunk(system, state, dt, c, t0, done, guard)
            elif run is not None:
                try:
                    self.set_compiled_flag(state, run(c, self.compiled_flag(state), t0, done))
                except BaseException:
                    # A force field raised inside: x and v are those of the
                    # chunk's last whole step (as on the Python path); t too.
                    state.t = t0 + (done + run.done()) * dt
                    raise
            else:
                for i in range(done, done + c):
                    step(system, state, t0 + i * dt, dt)
                    # t kept with x and v after every step: an exception in a
                    # later step (a force field that raises, KeyboardInterrupt)
                    # leaves the state at one step.  Every step changes x, v
                    # only after its last force evaluation.
                    state.t = t0 + (i + 1) * dt
            done += c
            state.t = t0 + done * dt
            if guard is not None and not fused:
                guard.after(c)
        if own:
            guard.finish()

    def _free_chunk(self, system, state, dt, c, t0, done, guard):
        """``c`` time-fused steps: the guard says whether they need its
        snapshot, the plan runs them, the guard judges."""
        flag = self.fused_flag
        if guard is None:
            system.free_run(state, dt, c, flag)
            return
        state.t = t0 + done * dt
        work = guard.free_begin(c)
        if work is None:  # cannot blow up: the plain fused kernel
            system.free_run(state, dt, c, flag)
            guard.free_plain_done(c)
            state.t = t0 + (done + c) * dt
            return
        result = system.free_run_guarded(state, dt, c, flag, work)
        guard.free_guarded_done(c, result)
        state.t = t0 + (done + c) * dt
        guard.free_judge(result)

    def _generic_step(self, system, state, t, dt):
        system.before_step(state)
        self.step(system, state, t, dt)
        system.after_step(state, dt, self.contact_drift * dt)

    def _update_step(self, system, state, t, dt):
        # Coupled particles: the derivative, then update and planes in one
        # pass (Plan.fused_update): the same operations as step() +
        # after_step().
        system.before_step(state)
        a = state.scratch("a")
        system.accel(state.xs, state.vs, t, a)
        system.fused_update(state, a, dt, self.fused_flag)


# -- runs -------------------------------------------------------------------------
def record_times(t0, t_end, dt, record_every):
    """The times a run records after its start: every ``record_every * dt``
    from ``t0``, as a fixed-step run of ``dt`` would, and ``t_end`` itself."""
    if not t_end > t0:
        return []
    if record_every is None:
        return [t_end]
    n_steps = int(round((t_end - t0) / dt))
    out = [t0 + j * dt for j in range(record_every, n_steps, record_every)]
    return [t for t in out if t < t_end] + [t_end]


#: A run lands on ``t_end`` when its ``n`` steps of ``dt`` span ``t_end - t0``
#: within this relative tolerance (:func:`step_time`).
LAND_RTOL = 1e-9


def step_time(t0, t_end, dt, k, n_steps):
    """The time [s] after step ``k`` of a fixed-step run of ``n_steps``
    steps of ``dt`` from ``t0`` to ``t_end``.

    ``t0 + k dt``, one product rather than a running sum (``0.1 + 0.1 + 0.1
    != 3 * 0.1``), so recorded times do not drift; and ``t_end`` itself
    after the last step when ``n_steps dt`` is ``t_end - t0`` within
    rounding (``LAND_RTOL`` of the span, plus a few ulps of the times): a
    run that ends at 2.0 records 2.0, not 2.0000000000000013.  A span that
    is not a whole number of steps ends at ``t0 + n_steps dt``, as before.
    """
    if k == n_steps:
        span = t_end - t0
        tol = LAND_RTOL * abs(span) + 8 * np.finfo(np.float64).eps * max(abs(t0), abs(t_end))
        if abs(n_steps * dt - span) <= tol:
            return t_end
    return t0 + k * dt


def step_count(span, dt, max_steps, what="t_end"):
    """``round(span / dt)``, the steps a fixed-step run of ``dt`` [s] over
    ``span`` [s] takes; ValueError naming dt when that is not finite or above
    ``max_steps`` (a run that would not end), before any state changes."""
    with np.errstate(over="ignore"):
        ratio = np.float64(span) / np.float64(dt)
    if not ratio <= max_steps + 0.5:
        raise ValueError(
            f"dt: {dt!r} s is too small for {what}: the run would take {float(ratio):.3g} steps, "
            f"above max_steps={max_steps} (methods.MAX_STEPS by default); use a larger "
            "dt or pass a larger max_steps")
    return int(round(float(ratio)))


class Stages:
    """Work arrays of an explicit Runge-Kutta step, as flat and (rows, n)
    views, kept on the state between steps."""

    def __init__(self, system, state, name, count):
        shape = (system.rows, system.n)
        self.y0 = state.work(name + ".y0", shape)
        self.y = state.work(name + ".y", shape)
        self.k = state.work(name + ".k", (count,) + shape)
        self.y0f = flat(self.y0)
        self.yf = flat(self.y)
        self.kf = self.k.reshape(count, -1)
