"""Explicit fixed-step methods: Runge-Kutta tableaux (euler, midpoint,
rk4), symplectic Euler and velocity Verlet."""

import numpy as np

from ..kernels import linalg
from ..kernels import rk as krk
from ..kernels import stepping as kstep
from .base import Method, Stages, flat
from .registry import register

__all__ = ["ExplicitRK"]


class ExplicitRK(Method):
    """An explicit Runge-Kutta method given by its Butcher tableau
    (``A`` strictly lower triangular, weights ``b``, nodes ``c``).

    One derivative evaluation per stage; ``y1 = y0 + h sum_i b_i k_i``.
    Its stability limits come from the tableau (``stability``)."""

    A: tuple = ()
    b: tuple = ()
    c: tuple = ()

    def __init__(self):
        # Built once for both dtypes: registry instances are shared by every
        # scene and thread, so nothing here changes after construction.
        self._tab = {np.dtype(d): self._build(np.dtype(d)) for d in (np.float64, np.float32)}
        # Stages after the last non-zero weight (an embedded pair's derivative
        # at the step's end) play no part in a fixed step: not evaluated.
        self._used = max((i + 1 for i, x in enumerate(self.b) if x != 0), default=0)

    @property
    def butcher(self):
        return (self.A, self.b)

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

    def compiled_spec(self, system, state):
        # Euler's coupled path is the fused update (Method.compiled_spec).
        if self.fused_flag is not None:
            return super().compiled_spec(system, state)
        A, b, _ = self.tableau(system.dtype)
        w = Stages(system, state, self.name, b.shape[0])
        return ((kstep.TABLEAU, A, b, self._used, False, self.contact_drift), (w.y0, w.y, w.k))

    def step(self, system, state, t, dt):
        A, b, c = self.tableau(system.dtype)
        w = Stages(system, state, self.name, b.shape[0])
        s = self._used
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
class SymplecticEuler(Method):
    """Semi-implicit (symplectic) Euler: ``v += dt a(x, v, t); x += dt v``
    with the new velocity.  Order 1; stable for an undamped oscillator
    while ``omega dt < 2``.  Particles only."""

    name = "symplectic_euler"
    contact_drift = 1.0
    order = 1
    fused_flag = True
    first_order_ok = False
    stability_limits = (2.0, 2.0)  # omega h < 2; drag: c h < 2

    def step(self, system, state, t, dt):
        a = state.scratch("a")
        system.accel(state.xs, state.vs, t, a)
        ty = system.dtype.type
        axpy = linalg.axpy.pick(system.n)
        axpy(ty(dt), flat(a), flat(state.vs))
        axpy(ty(dt), flat(state.vs), flat(state.xs))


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
class Verlet(Method):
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
    stability_limits = (2.0, 2.0)

    # Whether the scratch ``a`` holds a(x0) of the coming step is per run, so
    # it lives on the state (``State.method_data``), not on this instance,
    # which every scene and thread shares.
    _FRESH = "verlet.fresh"

    def begin(self, system, state):
        state.method_data[self._FRESH] = False

    def compiled_spec(self, system, state):
        work = tuple(state.scratch(k) for k in ("a", "verlet.x1", "verlet.vh", "verlet.vp"))
        return (kstep.VERLET, None, None, 0, False, self.contact_drift), work

    def compiled_flag(self, state):
        return state.method_data.get(self._FRESH, False)

    def set_compiled_flag(self, state, flag):
        state.method_data[self._FRESH] = bool(flag)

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
        if system.may_raise:
            krk.verlet_drift_to.pick(system.n)(state.xs, state.vs, a, h, x1, vh, vp)
            system.accel(x1, vp, t + dt, a)
            krk.verlet_commit.pick(system.n)(state.xs, state.vs, x1, vh, a, h)
        else:
            # Nothing can raise between the two halves: in place, the same
            # operations (so the same bits) with two fewer (3, N) arrays to
            # write and read.
            krk.verlet_drift.pick(system.n)(state.xs, state.vs, a, h, vp)
            system.accel(state.xs, vp, t + dt, a)
            krk.verlet_kick.pick(system.n)(state.vs, a, h)
        # a(x1) is the next a0 exactly when forces ignore v and nothing moves x.
        data[self._FRESH] = not (system.velocity_dependent or system.alters_state)
