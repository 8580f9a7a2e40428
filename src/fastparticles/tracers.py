"""Tracers: massless particles carried by a flow field, ``dx/dt = g(x, t)``.

The first section of Witkin & Baraff's notes: integral curves of a vector
field.  Tracers are stepped by the scene's methods (``euler``,
``midpoint``, ``rk4``, ``rk45``) through the same system protocol
(``methods.base``): :class:`FieldSystem` is to a flow field what
``ParticleSystem`` is to a scene's plan.
"""

from __future__ import annotations

import threading
from typing import Any, Self

import numpy as np
import numpy.typing as npt
from numba.core.registry import CPUDispatcher

from . import _checks, methods
from .kernels import flow
from .state import State
from .stepping import exclusive
from .trajectory import Trajectory

__all__ = ["Tracers"]


class FieldSystem:
    """A flow field as a first-order system ``y = x``, ``F(y, t) = g(x, t)``
    (the system protocol of ``methods.base``, with no fused launches)."""

    rows = 3
    second_order = False
    alters_state = False
    may_raise = True  # the user's field
    fusable = False  # no fused particle kernels apply (no masses)
    independent = False
    velocity_dependent = False

    def compiled_chunk(self, method, state, dt):
        """No compiled stepping for a flow field (the protocol's hook)."""
        return None

    def __init__(self, fn, n, dtype):
        self.fn = fn
        self.n = n
        self.dtype = dtype
        self._velocity = flow.velocity.pick(n)

    def pack(self, state, y):
        y[...] = state.xs

    def unpack(self, y, state):
        state.xs[...] = y

    def rhs(self, t, y, dy):
        self._velocity(y, t, self.fn, dy)

    def before_step(self, state):
        pass

    def after_step(self, state, dt, drift=0.0):
        pass

    def contacts(self):
        return None

    # -- for the guard ----------------------------------------------------------
    def reference_rates(self):
        """No gravity, no springs: only the span sets the guard's scale."""
        return 0.0, 0.0

    def stable_dt(self, method):
        return None  # a flow field's stiffness is unknown

    def explain(self, method, dt):
        return ("Likely cause: dt too large for the flow field, or a field that grows; "
                "fix: a smaller dt or the adaptive method rk45.")


class Tracers:
    """Massless particles moving with a user's flow field.

    Parameters
    ----------
    x0 : array_like, shape (N, 3)
        Initial positions [m], finite.
    field : numba dispatcher
        An ``@numba.njit`` function ``g(x, t)`` taking a position [m] ((3,)
        array view) and the time [s] and returning the velocity [m/s] there
        as a 3-tuple.  It may be called from several threads at once.
    dtype : {numpy.float64, numpy.float32}
        Floating type of the positions.
    t0 : float
        Initial time [s].
    """

    def __init__(self, x0: npt.ArrayLike, field: CPUDispatcher,
                 dtype: npt.DTypeLike = np.float64, t0: float = 0.0) -> None:
        dt = _checks.dtype_choice(dtype)
        x = _checks.points(x0, "x0", dt)
        if not isinstance(field, CPUDispatcher):
            raise TypeError("field: must be a function decorated with @numba.njit taking "
                            f"(x, t) (got {type(field).__name__}); decorate it and pass it again")
        self._probe(field, dt)
        self._state = State(dt, x.shape[0])
        self._state.xs[...] = x.T
        self._state.t = _checks.scalar(t0, "t0")
        self._system = FieldSystem(field, x.shape[0], dt)
        self._busy = threading.Lock()  # one call at a time (stepping.exclusive)

    @staticmethod
    def _probe(field, dt):
        # Compile and call it once now, so a wrong signature fails here.
        one = np.zeros((3, 1), dt)
        try:
            flow.velocity.serial(one, 0.0, field, one.copy())
        except Exception as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise TypeError("field: must take (x, t) with x a (3,) array and return a "
                            f"3-tuple of numbers; calling it failed: {msg}") from None

    @property
    def x(self) -> npt.NDArray[np.floating[Any]]:
        """Positions [m], (N, 3) live view."""
        return self._state.xs.T

    @property
    def t(self) -> float:
        """Time [s]."""
        return self._state.t

    @property
    def n(self) -> int:
        """Number of tracers."""
        return self._state.xs.shape[1]

    def __len__(self) -> int:
        return self.n

    def _method(self, method):
        integ = methods.get(method)
        integ.check_system(self._system)
        return integ

    @exclusive
    def step(self, dt: float, n: int = 1, method: str = "rk4", rtol: float = 1e-6,
             atol: float = 1e-9, max_steps: int = methods.MAX_STEPS) -> Self:
        """Advance ``n`` steps of ``dt`` [s]; ``rk45`` instead steps adaptively
        to exactly ``t + n dt`` under ``rtol``/``atol``.  ``max_steps`` as in
        ``Scene.step``: ``n`` above it is a ValueError, an adaptive call
        stops with InstabilityError after that many accepted steps."""
        dt = _checks.scalar(dt, "dt", low=0.0, low_open=True)
        n = _checks.count(n, "n")
        max_steps = _checks.count(max_steps, "max_steps", low=1)
        integ = self._method(method)
        if integ.adaptive:
            rtol = _checks.scalar(rtol, "rtol", low=0.0, low_open=True, high=1.0)
            atol = _checks.scalar(atol, "atol", low=0.0)
            if n and not np.isfinite(self._state.t + n * dt):
                raise ValueError(f"n: t + n * dt overflows (n={n}, dt={dt!r} s); use a "
                                 "smaller n or dt")
            integ.advance(self._system, self._state, dt, n, rtol=rtol, atol=atol,
                          max_steps=max_steps)
        elif n > max_steps:
            raise ValueError(f"n: {n} steps is above max_steps={max_steps} "
                             "(methods.MAX_STEPS by default); pass a larger max_steps "
                             "or take fewer, larger steps")
        else:
            integ.advance(self._system, self._state, dt, n)
        return self

    @exclusive
    def run(self, t_end: float, dt: float = 1e-2, method: str = "rk4",
            record_every: int | None = None, rtol: float = 1e-6, atol: float = 1e-9,
            max_steps: int = methods.MAX_STEPS) -> Trajectory:
        """Run to the absolute time ``t_end`` [s], recording positions at the
        start, every ``record_every`` steps of ``dt`` (for ``rk45``: at those
        times, landed on exactly) and at the end.  Returns a Trajectory.
        ``max_steps`` as in ``Scene.run``."""
        t_end = _checks.scalar(t_end, "t_end")
        dt = _checks.scalar(dt, "dt", low=0.0, low_open=True)
        max_steps = _checks.count(max_steps, "max_steps", low=1)
        integ = self._method(method)
        if record_every is not None:
            record_every = _checks.count(record_every, "record_every", low=1)
        if integ.adaptive:
            rtol = _checks.scalar(rtol, "rtol", low=0.0, low_open=True, high=1.0)
            atol = _checks.scalar(atol, "atol", low=0.0)
        st = self._state
        if t_end < st.t:
            raise ValueError(f"t_end: must be >= the tracers' time t = {st.t!r}, got {t_end!r}")
        if not (integ.adaptive and record_every is None):
            methods.step_count(t_end - st.t, dt, max_steps)  # ValueError when absurd
        targets = methods.record_times(st.t, t_end, dt, record_every)
        t0 = st.t
        total = None if integ.adaptive else int(round((t_end - st.t) / dt))  # checked above
        ts = [st.t]
        frames = [st.xs.T.copy()]
        steps = 0
        for target in targets:
            if integ.adaptive:
                steps += integ.advance_to(self._system, st, target, rtol, atol,
                                          max_steps=max_steps - steps)[0]
            else:
                k = int(round((target - st.t) / dt))
                integ.advance(self._system, st, dt, k)
                steps += k
                st.t = methods.step_time(t0, t_end, dt, steps, total)  # as Scene.run
            ts.append(st.t)
            frames.append(st.xs.T.copy())
        return Trajectory(t=np.array(ts), x=np.array(frames), steps=steps)

    def __repr__(self) -> str:
        return f"Tracers({self.n}, {self._state.xs.dtype.name}, t={self.t:g})"
