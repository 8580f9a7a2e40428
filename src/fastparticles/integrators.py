"""The method registry: each integrator written once, against the plan's
derivative interface (state in, acceleration out).

An integrator never computes a force: it calls ``plan.derivative`` and
updates the state.  ``plan.before_step`` (pins) and ``plan.after_step``
(planes) wrap every step of every method.  Explicit methods that have a
fused kernel use it when the plan says particles are independent; the fused
kernel does the same arithmetic as the generic step.
"""

from .kernels import fused as kfused
from .kernels import linalg

__all__ = ["Integrator", "register", "get", "names"]

_REGISTRY = {}


class Integrator:
    """Base class: ``step`` advances the state by one step of ``dt``."""

    name = ""
    order = 0
    #: For fused explicit methods: the ``symplectic`` flag of
    #: ``kernels.fused.explicit_free``; None when there is no fused kernel.
    fused_flag = None

    def step(self, plan, state, t, dt):  # pragma: no cover - abstract
        raise NotImplementedError

    def fused_with(self, plan):
        """Whether this method runs as one fused pass for this plan."""
        return self.fused_flag is not None and plan.independent

    def advance(self, plan, state, dt, n):
        """Take ``n`` steps of ``dt``; ``state.t`` ends at ``t0 + n dt``."""
        t0 = state.t
        if n == 0:
            return
        if self.fused_with(plan):
            plan.before_step(state.xs, state.vs)
            self._fused(plan, state, dt, n)
        elif self.fused_flag is not None:
            for i in range(n):
                plan.before_step(state.xs, state.vs)
                self._step_fused(plan, state, t0 + i * dt, dt)
        else:
            for i in range(n):
                plan.before_step(state.xs, state.vs)
                self.step(plan, state, t0 + i * dt, dt)
                plan.after_step(state.xs, state.vs, dt)
        state.t = t0 + n * dt

    def _fused(self, plan, state, dt, n):
        kernel = kfused.explicit_free.pick(plan.n)
        xs, vs = state.xs, state.vs
        kernel(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], plan.mass, plan.inv_mass,
               *plan.free_params(), plan.v_rest(dt), plan.dtype.type(dt), n,
               self.fused_flag, plan.drag is not None)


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


def _flat(a):
    return a.reshape(-1)


@register
class ForwardEuler(Integrator):
    """Forward Euler, as in the notes: ``x += dt v; v += dt f(x, v, t)/m``,
    both from the state at the start of the step.  Order 1."""

    name = "euler"
    order = 1
    fused_flag = False

    def step(self, plan, state, t, dt):
        a = state.scratch("a")
        plan.derivative(state.xs, state.vs, t, state.f, a)
        ty = plan.dtype.type
        axpy = linalg.axpy.pick(plan.n)
        axpy(ty(dt), _flat(state.vs), _flat(state.xs))
        axpy(ty(dt), _flat(a), _flat(state.vs))


@register
class SymplecticEuler(Integrator):
    """Semi-implicit (symplectic) Euler: ``v += dt a(x, v, t); x += dt v``
    with the new velocity.  Order 1; stable for an undamped oscillator
    while ``omega dt < 2``."""

    name = "symplectic_euler"
    order = 1
    fused_flag = True

    def step(self, plan, state, t, dt):
        a = state.scratch("a")
        plan.derivative(state.xs, state.vs, t, state.f, a)
        ty = plan.dtype.type
        axpy = linalg.axpy.pick(plan.n)
        axpy(ty(dt), _flat(a), _flat(state.vs))
        axpy(ty(dt), _flat(state.vs), _flat(state.xs))
