"""The method registry: each integrator written once, against a derivative
interface (state in, derivative out).

An integrator never computes a force.  It steps a *system*, an object with

- ``n``, ``dtype``, ``rows`` (values per particle in the flat state ``y``:
  6 for particles ``[x; v]``, 3 for tracers ``[x]``), ``second_order``;
- ``pack(state, y)`` / ``unpack(y, state)``: state <-> ``y`` of shape
  (rows, n);
- ``rhs(t, y, dy)``: ``dy = F(y, t)``, the notes' derivative;
- ``before_step(state)`` (pins), ``after_step(state, dt, drift)`` (planes), and
  ``alters_state`` (whether ``after_step`` may change the state);
- for second-order systems only: ``accel(xs, vs, t, a)``, the acceleration.

:class:`ParticleSystem` gives a scene's ``Plan`` this interface (its
``derivative`` is the one force routine); ``tracers.FieldSystem`` gives it
to a flow field.  ``advance(plan, state, dt, n)`` accepts either a Plan or
a system.  Explicit Euler methods with a fused kernel use it when the plan
says particles are independent; the fused kernel does the same arithmetic
as the generic step.

Every run of steps is watched by a :class:`Guard` (blow-up detection): the
steps run in chunks of ``check_every``, each followed by a check, and a
failed check puts the state back to the last check that passed and raises
:class:`~fastparticles.InstabilityError`.
"""

import math
import threading

import numpy as np

from . import stability
from .errors import InstabilityError
from .kernels import fused as kfused
from .kernels import guard as kguard
from .kernels import implicit as kimp
from .kernels import linalg
from .kernels import rk as krk

__all__ = ["Integrator", "ExplicitRK", "ParticleSystem", "Guard", "register", "get", "names",
           "as_system", "CHECK_EVERY", "GROWTH", "MAX_STEPS", "MAX_REJECT"]

#: Default steps between blow-up checks (``check_every=`` of step and run).
CHECK_EVERY = 100
#: Growth factor over the call's reference scale that counts as a blow-up.
GROWTH = 1e6
#: Default cap on the steps of one call (``max_steps=`` of ``Scene.step``,
#: ``Scene.run`` and ``Tracers``): a fixed-step call that needs more is a
#: ValueError before any step (a dt far too small, e.g. ``dt=1e-300``, would
#: otherwise run for ever), and an adaptive call that takes more accepted
#: steps stops with InstabilityError at the last accepted step.
MAX_STEPS = 10 ** 9
#: Consecutive rejected steps after which the adaptive method gives up
#: (InstabilityError, the state at the last accepted step).  Each rejection
#: shrinks the step by a factor of at most 0.9 (0.2 for a large error), so
#: 50 in a row happen only when no step size helps.
MAX_REJECT = 50

_REGISTRY = {}


# -- the derivative interface for particles ------------------------------------
class ParticleSystem:
    """A scene's plan as a first-order system ``y = [x; v]``,
    ``F(y, t) = [v; f(x, v, t) / m]``, with ``plan.derivative`` as the only
    force code.  ``f`` is the (3, N) force accumulator it writes into."""

    rows = 6
    second_order = True

    def __init__(self, plan, f):
        self.plan = plan
        self.n = plan.n
        self.dtype = plan.dtype
        self.f = f
        self.alters_state = plan.planes is not None
        s = plan.springs
        # Forces that read v: the Verlet step evaluates them at a predicted v.
        self.velocity_dependent = bool(plan.drag is not None or plan.fields or (
            s is not None and np.any(s.kd != 0)))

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


def as_system(plan, state):
    """``plan`` itself when it already is a system, else its ParticleSystem."""
    if hasattr(plan, "rhs"):
        return plan
    return ParticleSystem(plan, state.f)


# -- the registry -----------------------------------------------------------------
class Integrator:
    """Base class: ``step`` advances the state by one step of ``dt``.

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
    """

    name = ""
    order = 0
    adaptive = False
    first_order_ok = True
    #: For fused explicit methods: the ``symplectic`` flag of
    #: ``kernels.fused.explicit_free``; None when there is no fused kernel.
    fused_flag = None
    #: The part of a step's velocity change that its position update uses,
    #: as a fraction of dt, under constant acceleration (0: forward Euler,
    #: 1: symplectic/implicit Euler, 1/2: Verlet and Runge-Kutta).  Friction
    #: at a plane takes that motion back out (``collisions.collide_one``).
    contact_drift = 0.5

    def step(self, system, state, t, dt):  # pragma: no cover - abstract
        raise NotImplementedError

    def fused_with(self, plan):
        """Whether this method runs as one fused pass for this plan."""
        return (self.fused_flag is not None and not hasattr(plan, "rhs")
                and bool(getattr(plan, "independent", False)))

    def check_system(self, system):
        if not (self.first_order_ok or system.second_order):
            ok = ", ".join(n for n in names() if _REGISTRY[n].first_order_ok)
            raise ValueError(f"method: {self.name!r} needs particles with mass (x and v); "
                             f"for tracers use one of {ok}")

    def advance(self, plan, state, dt, n, check_every=CHECK_EVERY, guard=None):
        """Take ``n`` steps of ``dt``; ``state.t`` ends at ``t0 + n dt``.

        The steps run in chunks of ``check_every`` (0: no checks), each
        followed by a blow-up check (:class:`Guard`); ``guard``: a guard that
        spans a longer call (``Scene.run``), else this call has its own."""
        t0 = state.t
        if n == 0:
            return
        fused = self.fused_with(plan)
        coupled = not fused and self.fused_flag is not None and not hasattr(plan, "rhs")
        system = None
        if not (fused or coupled):
            system = as_system(plan, state)
            self.check_system(system)
        own = guard is None and check_every
        if own:
            # The fused path takes its start snapshot slice by slice (run_fused).
            guard = Guard(plan, state, self.name, dt, n * dt, check_every, start=not fused)
        if system is not None:
            self._begin(system, state)
        done = 0
        while done < n:
            c = n - done if guard is None else guard.chunk(n - done)
            if fused and guard is not None:
                plan.before_step(state.xs, state.vs)
                state.t = t0 + done * dt
                done += c
                guard.run_fused(plan, self.fused_flag, c, t0 + done * dt)
                continue
            if fused:
                plan.before_step(state.xs, state.vs)
                self._fused(plan, state, dt, c)
            elif coupled:
                # A scene's coupled particles (a system such as tracers steps generically).
                for i in range(done, done + c):
                    plan.before_step(state.xs, state.vs)
                    self._step_fused(plan, state, t0 + i * dt, dt)
                    state.t = t0 + (i + 1) * dt  # x, v and t of one step, always
            else:
                for i in range(done, done + c):
                    system.before_step(state)
                    self.step(system, state, t0 + i * dt, dt)
                    system.after_step(state, dt, self.contact_drift * dt)
                    # t kept with x and v after every step: an exception in a
                    # later step (a force field that raises, KeyboardInterrupt)
                    # leaves the state at one step.  Every step() changes x, v
                    # only after its last force evaluation.
                    state.t = t0 + (i + 1) * dt
            done += c
            state.t = t0 + done * dt
            if guard is not None:
                guard.after(c)
        if own:
            guard.finish()

    def _begin(self, system, state):
        """Called once before a run of steps (methods with caches reset them)."""

    def _fused(self, plan, state, dt, n):
        fused_steps(plan, state, dt, n, self.fused_flag)

    def _step_fused(self, plan, state, t, dt):
        # Coupled particles: the derivative, then update and planes in one
        # pass (kernels.fused.explicit_update): the same operations as
        # step() + plan.after_step().
        a = state.scratch("a")
        plan.derivative(state.xs, state.vs, t, state.f, a)
        kernel = kfused.explicit_update.pick(plan.n)
        xs, vs = state.xs, state.vs
        kernel(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], a[0], a[1], a[2], plan.inv_mass,
               *plan.free_params()[4:], plan.v_rest(dt), plan.dtype.type(dt), self.fused_flag)


def register(cls):
    """Class decorator: add an integrator to the registry under its name."""
    inst = cls()
    _REGISTRY[inst.name] = inst
    return cls


def names():
    """Registered method names, in registration order."""
    return list(_REGISTRY)


def get(method):
    """The integrator called ``method``; ValueError listing the valid ones."""
    if not isinstance(method, str):
        raise TypeError(f"method: must be a string, one of {', '.join(names())}; "
                        f"got {type(method).__name__}")
    try:
        return _REGISTRY[method]
    except KeyError:
        raise ValueError(f"method: unknown method {method!r}; valid methods are "
                         f"{', '.join(names())}") from None


def fused_steps(plan, state, dt, n, symplectic):
    """``n`` time-fused explicit steps of independent particles
    (``kernels.fused.explicit_free``).  Chunking a run in steps gives the
    same bits as one call (every value goes through memory in the dtype
    either way)."""
    kernel = kfused.explicit_free.pick(plan.n)
    xs, vs = state.xs, state.vs
    kernel(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], plan.mass, plan.inv_mass,
           *plan.free_params(), plan.v_rest(dt), plan.dtype.type(dt), n,
           symplectic, plan.drag is not None)


# -- blow-up detection ---------------------------------------------------------------
class Guard:
    """Blow-up detection over one call (``step``, ``run``, ``advance_to``).

    At the start it takes the call's reference scale and a snapshot of
    ``x, v`` (one pass, ``kernels.guard.scan_copy``); every ``every`` steps
    and at the end it scans the state (``kernels.guard.scan``).  A check
    fails when some value is NaN or inf, or when

        max|v| > GROWTH * V,   V = max|v0| + |g| T + (omega_max + 1/T) max|x0|,
        max|x| > GROWTH * X,   X = max|x0| + V T

    (``T``: the call's span [s]; ``omega_max``: the stiffest spring's
    frequency, ``stability``; a zero scale disables its test): growth
    relative to the call's start, not a fixed magnitude.  On failure the
    state goes back to the snapshot, the last check that passed, and
    :class:`InstabilityError` says where and why.  A passed check that is not
    the last takes a new snapshot.

    Cost: the snapshot is two (3, N) scratch arrays (``State.work``,
    ``guard.x``/``guard.v``: 6 values per particle, as much as x and v);
    per call one pass that reads x, v and writes the snapshot, one that
    reads x, v at the end, and per intermediate check one read and one copy.
    Time-fused calls that provably cannot blow up (independent particles
    below the drag limit, ``run_fused``) cost nothing: no snapshot, no scan,
    only analytic bounds carried from the last scan.  Values written into
    ``scene.x``/``scene.v`` views are seen by the next scanned call.
    """

    #: Particles per slice of the fused path (``run_fused``): a slice's x, v,
    #: m, 1/m and snapshot (112 bytes per particle in float64, 1.75 MiB) stay
    #: in a core's 2 MiB L2 between the guard's passes and the kernel's.
    SLICE = 1 << 14

    def __init__(self, plan, state, method, dt, span, every, start=True):
        self.plan, self.state, self.method, self.dt = plan, state, method, dt
        self.every = int(every)
        self.span = float(span)
        xs = state.xs
        n = xs.shape[1]
        # The snapshot is allocated on first use: a time-fused call that
        # cannot blow up (run_fused) needs none.
        self.sx = self.sv = None
        if start:
            self._snapshot_arrays()
        self.out = state.work("guard.out", (kguard.blocks(n), 3), np.float64)
        self._scan = kguard.scan.pick(n)
        self._scan_copy = kguard.scan_copy.pick(n)
        self.steps = self.good = self.since = 0
        self.t_good, self.h_good = state.t, state.h
        self.vlim = self.xlim = None
        if start:
            self._start(*self._scan_copy(state.xs, state.vs, self.sx, self.sv, self.out))

    def _snapshot_arrays(self):
        if self.sx is None:
            st = self.state
            self.sx = st.work("guard.x", st.xs.shape)
            self.sv = st.work("guard.v", st.xs.shape)
        return self.sx, self.sv

    def _bounds_if_safe(self, plan, c):
        """Bounds ``(max|x|, max|v|)`` after ``c`` time-fused steps when they
        provably stay finite and bounded, else None.  Independent particles
        under gravity, drag and planes are linear and damped: ``|v|`` grows
        by at most ``|g| dt`` a step below the drag limit ``k dt / m <= 2``
        (``stable_dt``; restitution <= 1 and friction never add speed), and
        ``|x|`` by at most ``|v| dt`` (twice that for the contact and friction
        corrections).  From the last scan's maxima (``State.scan_max``, None
        after x or v are set; ``run_fused`` scans at the start of each call)
        such steps need no snapshot."""
        known = self.state.scan_max
        if known is None or not self.dt <= stability.stable_dt(plan, self.method):
            return None
        xmax, vmax = known
        g = plan.gravity
        gmag = math.hypot(*(float(q) for q in g)) if g is not None else 0.0
        if plan.planes is not None:
            xmax = max(xmax, float(np.abs(plan.planes.pp).max()))
        T = c * self.dt
        vbound = vmax + gmag * T
        xbound = xmax + 2.0 * vbound * T
        if not max(vbound, xbound) < math.sqrt(float(np.finfo(plan.dtype).max)):
            return None
        return xbound, vbound

    def _start(self, xmax, vmax, bad):
        """The reference scale from the state at the call's start."""
        state, plan = self.state, self.plan
        if bad:
            i = self._first_bad()
            raise InstabilityError(
                f"the state is non-finite at the start of the call (particle {i}, t = "
                f"{state.t!r} s): set finite x and v before stepping", step=0, good_step=None,
                t=state.t, particle=i)
        g = getattr(plan, "gravity", None)
        gmag = math.hypot(*(float(c) for c in g)) if g is not None else 0.0
        omega = stability.analysis(plan).omega if hasattr(plan, "inv_mass") else 0.0
        T = self.span
        V = vmax + gmag * T + (omega + 1.0 / T) * xmax
        X = xmax + V * T
        self.vscale, self.xscale = V, X
        self.vlim = GROWTH * V if V > 0 else math.inf
        self.xlim = GROWTH * X if X > 0 else math.inf

    def chunk(self, remaining):
        """Steps to take before the next check."""
        return min(remaining, self.every - self.since)

    def after(self, c):
        """``c`` more steps were taken; check when ``every`` are due."""
        self.steps += c
        self.since += c
        if self.since >= self.every:
            self._check(snapshot=True)

    def finish(self):
        """The call ends: check what the last check has not seen."""
        if self.since:
            self._check(snapshot=False)

    def _first_bad(self):
        st = self.state
        ok = np.isfinite(st.xs).all(axis=0) & np.isfinite(st.vs).all(axis=0)
        return int(np.argmin(ok))

    def run_fused(self, plan, symplectic, c, t_end):
        """Take ``c`` time-fused steps (independent particles only) as one
        launch of ``kernels.guard.fused_guarded``: slices of ``SLICE``
        particles, each copied to the snapshot and scanned before and
        scanned after its steps while in cache; then judge the chunk.  The
        snapshot is the chunk's start, the last good state; ``t_end``: the
        time after the chunk."""
        st = self.state
        n = st.xs.shape[1]
        self.good, self.t_good, self.h_good = self.steps, st.t, st.h
        ns = max(1, -(-n // self.SLICE))
        out0 = st.work("guard.out0", (ns, 3), np.float64)
        out1 = st.work("guard.out1", (ns, 3), np.float64)
        dt = self.dt
        if self.vlim is None and (st.scan_max is None or self.steps == 0):
            # A read-only scan (no snapshot memory) to learn the maxima, at
            # the start of every call: values written into the scene.x /
            # scene.v views since the last call (NaN, or finite but absurd)
            # reach no setter, so the bounds carried in State.scan_max cannot
            # be trusted across calls.  Within a call no one writes between
            # chunks.  A bad start takes the guarded path below, which puts
            # the state back and raises.  (Folding this scan into the plain
            # kernel cannot work: its blocks are stepped before the last
            # block is read, and there is no snapshot to go back to.)
            xmax, vmax, bad = self._scan(st.xs, st.vs, self.out)
            st.scan_max = None if bad else (xmax, vmax)
        bounds = self._bounds_if_safe(plan, c) if self.vlim is None else None
        if bounds is not None:
            # Cannot blow up: the plain fused kernel, no snapshot, no scan.
            fused_steps(plan, st, dt, c, symplectic)
            st.scan_max = bounds
            self.steps += c
            self.since = 0
            st.t = t_end
            return
        sx, sv = self._snapshot_arrays()
        mx0, mv0, bad0, mx1, mv1, bad1 = kguard.fused_guarded.pick(n)(
            st.xs, st.vs, sx, sv, plan.mass, plan.inv_mass, *plan.free_params(),
            plan.v_rest(dt), plan.dtype.type(dt), c, symplectic, plan.drag is not None,
            self.SLICE, out0, out1)
        st.scan_max = None if bad1 else (mx1, mv1)
        if self.vlim is None:
            if bad0:  # the start was bad: put it back before saying so
                st.xs[...] = self.sx
                st.vs[...] = self.sv
            self._start(mx0, mv0, bad0)
        self.steps += c
        self.since = 0
        st.t = t_end
        self._judge(mx1, mv1, bad1, snapshot=False)

    def _check(self, snapshot):
        st = self.state
        self.since = 0
        self._judge(*self._scan(st.xs, st.vs, self.out), snapshot=snapshot)

    def _judge(self, xmax, vmax, bad, snapshot):
        st = self.state
        if not bad and xmax <= self.xlim and vmax <= self.vlim:
            if snapshot:
                np.copyto(self.sx, st.xs)
                np.copyto(self.sv, st.vs)
                self.good, self.t_good, self.h_good = self.steps, st.t, st.h
            return
        t_bad = st.t
        if bad:
            i = self._first_bad()
            what = f"became non-finite (NaN or inf; {bad} particle(s), first particle {i})"
        elif vmax > self.vlim:
            i = int(np.argmax(np.abs(st.vs).max(axis=0)))
            what = (f"grew without bound: max |v| = {vmax:.3g} m/s (particle {i}) is over "
                    f"{GROWTH:g} times the call's scale {self.vscale:.3g} m/s")
        else:
            i = int(np.argmax(np.abs(st.xs).max(axis=0)))
            what = (f"grew without bound: max |x| = {xmax:.3g} m (particle {i}) is over "
                    f"{GROWTH:g} times the call's scale {self.xscale:.3g} m")
        st.xs[...] = self.sx
        st.vs[...] = self.sv
        st.scan_max = None
        st.t, st.h = self.t_good, self.h_good
        adaptive = get(self.method).adaptive
        step_dt = None if adaptive else self.dt
        sdt = stability.stable_dt(self.plan, self.method) if hasattr(
            self.plan, "inv_mass") else None
        msg = (f"{self.method}: the state {what} between step {self.good} and step "
               f"{self.steps} of this call (t = {self.t_good:.6g} .. {t_bad:.6g} s). "
               f"The scene is left at the last good state: step {self.good}, "
               f"t = {self.t_good!r} s. "
               + stability.explain(self.plan, self.method, step_dt))
        raise InstabilityError(msg, step=self.steps, good_step=self.good, t=self.t_good,
                               particle=i, stable_dt=sdt)


def _flat(a):
    return a.reshape(-1)


class _Stages:
    """Work arrays of an explicit Runge-Kutta step, as flat and (rows, n)
    views, kept on the state between steps."""

    def __init__(self, system, state, name, count):
        shape = (system.rows, system.n)
        self.y0 = state.work(name + ".y0", shape)
        self.y = state.work(name + ".y", shape)
        self.k = state.work(name + ".k", (count,) + shape)
        self.y0f = _flat(self.y0)
        self.yf = _flat(self.y)
        self.kf = self.k.reshape(count, -1)


class ExplicitRK(Integrator):
    """An explicit Runge-Kutta method given by its Butcher tableau
    (``A`` strictly lower triangular, weights ``b``, nodes ``c``).

    One derivative evaluation per stage; ``y1 = y0 + h sum_i b_i k_i``."""

    A = ()
    b = ()
    c = ()

    def __init__(self):
        # Built once for both dtypes: registry instances are shared by every
        # scene and thread, so nothing here changes after construction.
        self._tab = {np.dtype(d): self._build(np.dtype(d)) for d in (np.float64, np.float32)}

    def _build(self, dtype):
        s = len(self.b)
        A = np.zeros((s, s), dtype)
        for i, row in enumerate(self.A):
            A[i, :len(row)] = row
        return (A, np.array(self.b, dtype), [float(x) for x in self.c])

    def tableau(self, dtype):
        t = self._tab.get(dtype)
        if t is None:
            t = self._build(dtype)
        return t

    def step(self, system, state, t, dt):
        A, b, c = self.tableau(system.dtype)
        s = b.shape[0]
        w = _Stages(system, state, self.name, s)
        h = system.dtype.type(dt)
        combine = krk.combine.pick(system.n)
        system.pack(state, w.y0)
        for i in range(s):
            if i == 0:
                system.rhs(t, w.y0, w.k[0])
            else:
                combine(w.y0f, h, w.kf, A[i], i, w.yf)
                system.rhs(t + c[i] * dt, w.y, w.k[i])
        combine(w.y0f, h, w.kf, b, s, w.yf)
        system.unpack(w.y, state)


@register
class ForwardEuler(ExplicitRK):
    """Forward Euler, as in the notes: ``x += dt v; v += dt f(x, v, t)/m``,
    both from the state at the start of the step (``y += dt F(y, t)``).
    Order 1."""

    name = "euler"
    contact_drift = 0.0
    order = 1
    fused_flag = False
    b = (1.0,)
    c = (0.0,)


@register
class SymplecticEuler(Integrator):
    """Semi-implicit (symplectic) Euler: ``v += dt a(x, v, t); x += dt v``
    with the new velocity.  Order 1; stable for an undamped oscillator
    while ``omega dt < 2``.  Particles only."""

    name = "symplectic_euler"
    contact_drift = 1.0
    order = 1
    fused_flag = True
    first_order_ok = False

    def step(self, system, state, t, dt):
        a = state.scratch("a")
        system.accel(state.xs, state.vs, t, a)
        ty = system.dtype.type
        axpy = linalg.axpy.pick(system.n)
        axpy(ty(dt), _flat(a), _flat(state.vs))
        axpy(ty(dt), _flat(state.vs), _flat(state.xs))


@register
class Midpoint(ExplicitRK):
    """Explicit midpoint (RK2): ``y1 = y0 + h F(y0 + h/2 F(y0, t), t + h/2)``.
    Order 2; slowly unstable on an undamped oscillator (``|R|^2 = 1 + y^4/4``)."""

    name = "midpoint"
    order = 2
    A = ((), (0.5,))
    b = (0.0, 1.0)
    c = (0.0, 0.5)


@register
class RK4(ExplicitRK):
    """The classic fourth-order Runge-Kutta method (weights 1/6, 1/3, 1/3,
    1/6).  Order 4; stable on an undamped oscillator for ``omega h <= 2 sqrt 2``."""

    name = "rk4"
    order = 4
    A = ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0))
    b = (1 / 6, 1 / 3, 1 / 3, 1 / 6)
    c = (0.0, 0.5, 0.5, 1.0)


@register
class Verlet(Integrator):
    """Velocity Verlet: ``vh = v0 + h/2 a0; x1 = x0 + h vh;
    a1 = a(x1, vp, t + h); v1 = vh + h/2 a1``.  Order 2.  Particles only.

    Velocity-dependent forces (drag, spring damping, force fields): ``a1``
    needs ``v1``, which is not known yet.  The textbook choice ``vp = vh``
    drops the method to first order in that case, so ``a1`` is evaluated at
    the forward-Euler prediction ``vp = v0 + h a0`` (error O(h^2) in v, so
    the step stays second order), and ``a0`` is evaluated afresh each step
    (two force evaluations per step).  Forces that do not read v do not see
    ``vp``: the method is then the symplectic, time-reversible velocity
    Verlet, stable for ``omega h < 2``, and ``a1`` is reused as the next
    step's ``a0`` (one evaluation per step) unless planes may have moved the
    particles.
    """

    name = "verlet"
    order = 2
    first_order_ok = False

    # Whether the scratch ``a`` holds a(x0) of the coming step is per run, so
    # it lives on the state (``State.method_data``), not on this instance,
    # which every scene and thread shares.
    _FRESH = "verlet.fresh"

    def _begin(self, system, state):
        state.method_data[self._FRESH] = False

    def step(self, system, state, t, dt):
        a = state.scratch("a")
        vp = state.scratch("verlet.vp")
        # x1 and the half-step velocity go to scratch arrays and are committed
        # after the second force evaluation, so a force that raises there
        # leaves x and v at the start of the step.
        x1 = state.scratch("verlet.x1")
        vh = state.scratch("verlet.vh")
        h = system.dtype.type(dt)
        data = state.method_data
        if not data.get(self._FRESH, False):
            system.accel(state.xs, state.vs, t, a)
        data[self._FRESH] = False
        krk.verlet_drift_to.pick(system.n)(state.xs, state.vs, a, h, x1, vh, vp)
        system.accel(x1, vp, t + dt, a)
        krk.verlet_commit.pick(system.n)(state.xs, state.vs, x1, vh, a, h)
        # a(x1) is the next a0 exactly when forces ignore v and nothing moves x.
        data[self._FRESH] = not (system.velocity_dependent or system.alters_state)


@register
class DormandPrince(ExplicitRK):
    """Adaptive Dormand-Prince 5(4) (the tableau of scipy's ``RK45``).

    Error control as in NUMERICS.md: ``err = RMS(h sum (b5 - b4)_i k_i /
    (atol + rtol max(|y0|, |y1|)))``; accept when ``err <= 1``; the next step
    is ``h min(10, max(0.2, 0.9 err^(-1/5)))``, with no growth right after a
    rejection; rejected steps are retried smaller.  The first step comes from
    Hairer's starting-step heuristic; the step in use is ``state.h``, so it
    survives between calls and in checkpoints.  First same as last: the last
    stage of an accepted step is the next step's first, except after a
    collision changed the state.  Steps are cut to land exactly on each
    target time, and with collision planes to land on each contact event
    within the tolerance (``advance_to``), so that a bounce or a friction
    stop happens at its time whatever the step size; the resting test of a
    contact is ``kernels.rk.contact_apply``'s, independent of the step.
    Every call ends: non-finite derivatives, vanishing steps, ``MAX_REJECT``
    rejections in a row and ``max_steps`` accepted steps raise
    :class:`InstabilityError` with the state at the last accepted step.
    """

    name = "rk45"
    order = 5
    adaptive = True
    SAFETY = 0.9
    FAC_MIN = 0.2
    FAC_MAX = 10.0
    #: Retries of one step cut to a contact event (``advance_to``).
    MAX_CUTS = 10
    c = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
    A = ((),
         (1 / 5,),
         (3 / 40, 9 / 40),
         (44 / 45, -56 / 15, 32 / 9),
         (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
         (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
         (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84))
    b = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0)
    b4 = (5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40)
    E = tuple(x - y for x, y in zip(b, b4))

    def step(self, system, state, t, dt):
        """One fixed step of the fifth-order solution (no error control)."""
        super().step(system, state, t, dt)

    def __init__(self):
        super().__init__()
        self._tab.update({(d, "E"): np.array(self.E, np.float64) for d in list(self._tab)})

    def advance(self, plan, state, dt, n, rtol=1e-6, atol=1e-9, check_every=CHECK_EVERY,
                guard=None, max_steps=MAX_STEPS):
        """Adaptive steps from ``state.t`` to exactly ``state.t + n dt``."""
        if n == 0:
            return (0, 0, 0)
        return self.advance_to(plan, state, state.t + n * dt, rtol, atol, check_every, guard,
                               max_steps=max_steps)

    def advance_to(self, plan, state, t_end, rtol=1e-6, atol=1e-9, check_every=CHECK_EVERY,
                   guard=None, max_steps=MAX_STEPS):
        """Adaptive steps to land exactly on ``t_end`` [s].

        Returns (accepted steps, rejected steps, derivative evaluations).
        Every call ends: it raises :class:`InstabilityError`, leaving the
        state at the last accepted step (``x, v, t`` and ``h`` of one step),
        when the derivative is non-finite at an accepted state, when the
        step size underflows (or becomes NaN), after ``MAX_REJECT``
        consecutive rejections, and after ``max_steps`` accepted steps; and
        at the last passed check (:class:`Guard`, every ``check_every``
        accepted steps) when the state blows up.

        With collision planes the contacts are part of the error control
        (``kernels.rk.contact_cut``): a step in which a particle would hit a
        plane more than the tolerance ``atol + rtol |x|`` late, or in which
        friction would stop a resting particle that much late, is retried
        cut to the event, so the collision acts at its time; the resting
        test does not depend on the step (``kernels.rk.contact_apply``:
        a bounce that would rise less than the tolerance rests)."""
        system = as_system(plan, state)
        t = state.t
        if not t_end > t:
            return (0, 0, 0)
        if not math.isfinite(t_end):
            raise ValueError(f"t_end: must be finite, got {t_end!r} (is n * dt too large?)")
        own = guard is None and check_every
        if own:
            guard = Guard(plan, state, self.name, None, t_end - t, check_every)
        A, b, _ = self.tableau(system.dtype)
        E = self._tab.get((system.dtype, "E"))
        if E is None:
            E = np.array(self.E, np.float64)
        c = self.c
        w = _Stages(system, state, self.name, 7)
        y1 = state.work(self.name + ".y1", w.y.shape)
        y1f = _flat(y1)
        combine = krk.combine.pick(system.n)
        err_norm = krk.error_norm
        est = state.work("rk45.est", (min(w.y0f.shape[0], krk.BLOCK),), np.float64)
        ty = system.dtype.type
        planes = getattr(plan, "planes", None) if system.alters_state else None
        if planes is not None:
            cbuf = state.work("rk45.contact", (8,))
        accepted = rejected = nfev = 0
        system.before_step(state)
        system.pack(state, w.y0)
        system.rhs(t, w.y0, w.k[0])
        nfev += 1
        self._check_derivative(plan, w, t, accepted, rtol, atol)
        h = state.h
        if h is None or not h > 0:
            h = self._initial_step(system, w, t, t_end - t, rtol, atol)
            nfev += 1
            # A first step below the smallest one t can resolve would stop the
            # run at once (it happens when |v| dwarfs |x|, e.g. 1e150 m/s from
            # the origin): start at that smallest step and let the controller
            # judge it.
            h = max(h, 16 * np.finfo(np.float64).eps * max(abs(t), abs(t_end)))
        while t < t_end:
            if accepted >= max_steps:
                raise InstabilityError(
                    f"rk45: {accepted} accepted steps (max_steps={max_steps}) did not reach "
                    f"t_end = {t_end!r} s; the state is left at the last accepted step, "
                    f"t = {t!r} s, step {h:.3g} s. Raise max_steps, or loosen rtol={rtol} / "
                    f"atol={atol}. " + stability.explain(plan, self.name, None),
                    step=accepted, good_step=accepted, t=t)
            h_prop = h
            last = t + 1.01 * h >= t_end  # no sliver step before t_end
            if last:
                h = t_end - t
            min_h = 16 * np.finfo(np.float64).eps * max(abs(t), abs(t_end))
            failed = False
            cut = False
            tries = cuts = 0
            while True:
                # not (h >= min_h): a NaN step is an underflow too (h < min_h
                # is False for NaN, and the loop would never end).
                if not h >= min_h or tries >= MAX_REJECT:
                    why = (f"step size {h:.3g} s underflowed" if not h >= min_h else
                           f"{tries} steps in a row were rejected (MAX_REJECT), the last "
                           f"of {h:.3g} s")
                    raise InstabilityError(
                        f"rk45: {why} at t = {t!r} s (rtol={rtol}, "
                        f"atol={atol}); the state is left at the last accepted step "
                        "(a non-finite or exploding derivative is the usual cause). "
                        + stability.explain(plan, self.name, None),
                        step=accepted, good_step=accepted, t=t)
                tries += 1
                hh = ty(h)
                for i in range(1, 7):
                    combine(w.y0f, hh, w.kf, A[i], i, y1f if i == 6 else w.yf)
                    system.rhs(t + c[i] * h, y1 if i == 6 else w.y, w.k[i])
                nfev += 6
                err = err_norm(w.y0f, y1f, w.kf, E, h, rtol, atol, est)
                if err <= 1.0:
                    if planes is None:
                        break
                    # A contact inside the step: retry the step cut to it.
                    h_cut = krk.contact_cut(w.y0, y1, w.k[0, 3:], w.k[6, 3:], plan.inv_mass,
                                            planes.pp, planes.pn, planes.kr, planes.mu, h,
                                            rtol, atol)
                    # Each cut is shorter than the last; after MAX_CUTS, or at
                    # the smallest step, the step stands as it is (the event
                    # then acts less precisely, but the call goes on).
                    if not h_cut < h or h <= min_h or cuts >= self.MAX_CUTS:
                        break
                    if not cut:
                        h_ok, err_ok, failed_ok = h, err, failed
                    cut = True
                    cuts += 1
                    rejected += 1
                    h = max(h_cut, min_h)
                    last = False
                    continue
                rejected += 1
                failed = True
                fac = self.SAFETY * err ** -0.2 if np.isfinite(err) else self.FAC_MIN
                h = h * max(self.FAC_MIN, min(1.0, fac))
                last = False
            accepted += 1
            t = t_end if last else t + h
            if cut:
                # A step cut to an event says little about the step size: the
                # next one is the controller's choice for the uncut step.
                e, f = err_ok, failed_ok
            else:
                e, f = err, failed
            if e == 0:
                fac = self.FAC_MAX
            else:
                fac = min(self.FAC_MAX, max(self.FAC_MIN, self.SAFETY * e ** -0.2))
            if f:
                fac = min(1.0, fac)
            h_next = (h_ok if cut else h) * fac
            if last and h < h_prop:
                h_next = max(h_next, h_prop)  # a step cut to land says little
            system.unpack(y1, state)
            state.t = t
            state.h = h_next
            if planes is not None:
                krk.contact_apply(w.y0, state.xs, state.vs, plan.inv_mass, planes.pp,
                                  planes.pn, planes.kr, planes.mu, h, rtol, atol, cbuf)
            else:
                system.after_step(state, h, self.contact_drift * h)
            if system.alters_state:
                system.before_step(state)
                system.pack(state, w.y0)
                system.rhs(t, w.y0, w.k[0])
                nfev += 1
                self._check_derivative(plan, w, t, accepted, rtol, atol)
            else:
                w.y0[...] = y1
                w.k[0] = w.k[6]
            h = h_next
            if guard is not None:
                guard.after(1)
        state.t = t_end
        if own:
            guard.finish()
        return (accepted, rejected, nfev)

    def _check_derivative(self, plan, w, t, accepted, rtol, atol):
        """InstabilityError when the derivative at the accepted state is not
        finite: no step size can help then (and the step size would become
        NaN).  One sum, and a full scan only when the sum is not finite."""
        k0 = w.kf[0]
        with np.errstate(over="ignore", invalid="ignore"):
            total = np.add.reduce(k0)
        if np.isfinite(total) or np.isfinite(k0).all():
            return
        i = int(np.argmin(np.isfinite(w.k[0]).all(axis=0)))
        raise InstabilityError(
            f"rk45: the derivative is non-finite (NaN or inf) at t = {t!r} s (particle {i}): "
            "a force field or flow field returns NaN or inf there; the state is left at "
            "the last accepted step. " + stability.explain(plan, self.name, None),
            step=accepted, good_step=accepted, t=t, particle=i)

    def _initial_step(self, system, w, t0, span, rtol, atol):
        """Hairer, Norsett & Wanner, *Solving ODEs I*, II.4: the starting step."""
        y0f, f0f = w.y0f, w.kf[0]
        d0 = krk.rms_scaled(y0f, y0f, rtol, atol)
        d1 = krk.rms_scaled(f0f, y0f, rtol, atol)
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, span)
        if not h0 > 0:
            # d0 / d1 underflowed (a huge derivative): the smallest positive
            # step; the caller raises it to the smallest one t resolves.
            return 5e-324
        one = np.ones(1, system.dtype)
        krk.combine.pick(system.n)(y0f, system.dtype.type(h0), w.kf, one, 1, w.yf)
        system.rhs(t0 + h0, w.y, w.k[1])
        diff = w.kf[1] - w.kf[0]
        d2 = krk.rms_scaled(diff, y0f, rtol, atol) / h0
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** (1 / 5)
        return min(100 * h0, h1, span)


@register
class ImplicitEuler(Integrator):
    """Linearised backward Euler of Baraff & Witkin, *Large Steps in Cloth
    Simulation* (1998): one Newton step of backward Euler per time step,

        (M - h df/dv - h^2 df/dx) dv = h (f0 + h df/dx v0),
        v1 = v0 + dv,  x1 = x0 + h v1,

    with the spring and drag Jacobians (kernels.implicit), solved matrix-free
    by Jacobi-preconditioned conjugate gradients; pinned particles are
    filtered out of the solve.  Order 1, unconditionally stable for springs
    and drag.  Gravity has no Jacobian; user force fields enter through
    ``f0`` only (explicitly).  Particles only.

    Attributes
    ----------
    cg_tol : float or None
        Relative preconditioned residual at which CG stops; None means 1e-6
        in float64 and 1e-5 in float32 (the step's own error is first order,
        far above either).
    cg_max_iter : int or None
        Iteration cap; None means ``max(100, 3 N)``.  ``cg_tol`` and
        ``cg_max_iter`` are settings of the shared registry instance: they
        apply to every scene.
    last_iterations, last_residual
        CG iterations and relative residual of the last step taken in the
        calling thread.  A scene's own last statistics are in its state,
        ``state.method_data["implicit_euler.cg"]`` = (iterations, residual).
    """

    name = "implicit_euler"
    contact_drift = 1.0
    order = 1
    first_order_ok = False
    cg_tol = None
    cg_max_iter = None

    _STATS = "implicit_euler.cg"

    def __init__(self):
        # Per-thread: two threads stepping two scenes must not see each
        # other's statistics (the per-scene ones are in the state).
        self._local = threading.local()

    @property
    def last_iterations(self):
        return getattr(self._local, "stats", (0, 0.0))[0]

    @property
    def last_residual(self):
        return getattr(self._local, "stats", (0, 0.0))[1]

    def step(self, system, state, t, dt):
        plan = system.plan
        n = plan.n
        ty = plan.dtype.type
        h = ty(dt)
        a = state.scratch("a")
        system.accel(state.xs, state.vs, t, a)  # fills system.f = f0
        s = plan.springs
        if s is not None:
            m = s.count
            sa, sb, ks, kd, rest = s.a, s.b, s.ks, s.kd, s.rest
            ptr, spring, sign = s.ptr, s.spring, s.sign
        else:
            m = 0
            sa = sb = np.zeros(0, np.int64)
            ks = kd = rest = np.zeros(0, plan.dtype)
            ptr = state.work("implicit.ptr0", (n + 1,), np.int64)
            spring = np.zeros(0, np.int64)
            sign = ks
        u = state.work("implicit.u", (3, m))
        cl = state.work("implicit.c", (m,))
        if m:
            kimp.spring_frames.pick(m)(state.xs, sa, sb, rest, u, cl)
        kdrag = plan.drag if plan.drag is not None else ty(0)
        names_ = ("dv", "r", "p", "q", "z", "dinv")
        dv, r, p, q, z, dinv = (state.work("implicit." + k, (3, n)) for k in names_)
        wsp = state.work("implicit.w", (3, m))
        tol = self.cg_tol if self.cg_tol is not None else (
            1e-6 if plan.dtype == np.float64 else 1e-5)
        max_iter = self.cg_max_iter if self.cg_max_iter is not None else max(100, 3 * n)
        it, res = kimp.cg_solve.pick(n)(plan.mass, plan.inv_mass, kdrag, h, system.f, state.vs,
                                        sa, sb, ks, kd, u, cl, ptr, spring, sign,
                                        float(tol), int(max_iter), dv, r, p, q, z, dinv, wsp)
        state.method_data[self._STATS] = self._local.stats = (it, res)
        if not (np.isfinite(res) and np.isfinite(np.add.reduce(system.f, axis=None))):
            # A non-finite force makes CG stop at once with dv = 0, which
            # would hide it: pass the NaN on to the state, where the guard
            # (Guard) finds it and restores the last good state.
            dv.fill(np.nan)
        kimp.implicit_update.pick(n)(state.xs, state.vs, dv, h)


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


def step_count(span, dt, max_steps, what="t_end"):
    """``round(span / dt)``, the steps a fixed-step run of ``dt`` [s] over
    ``span`` [s] takes; ValueError naming dt when that is not finite or above
    ``max_steps`` (a run that would not end), before any state changes."""
    with np.errstate(over="ignore"):
        ratio = np.float64(span) / np.float64(dt)
    if not ratio <= max_steps + 0.5:
        raise ValueError(
            f"dt: {dt!r} s is too small for {what}: the run would take {float(ratio):.3g} steps, "
            f"above max_steps={max_steps} (integrators.MAX_STEPS by default); use a larger "
            "dt or pass a larger max_steps")
    return int(round(float(ratio)))
