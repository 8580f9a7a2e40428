"""Stepping a scene: ``step``, ``run`` and the stable-step estimate.

The part of :class:`~fastparticles.scene.Scene` that checks a call's
stepping arguments, resolves the method name once (``methods.get``) and
hands the method object, the scene's system (``Scene._system``) and its
state to the method's driver.  A base class of Scene, kept in its own module
for size; it holds no physics.
"""

from __future__ import annotations

import functools
import threading
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Concatenate, ParamSpec, Protocol, Self, TypeVar, cast

import numpy as np

from . import _checks, methods, stability
from .errors import StabilityWarning
from .guard import CHECK_EVERY, Guard
from .methods import MAX_STEPS
from .trajectory import Trajectory

if TYPE_CHECKING:
    from .methods import DormandPrince
    from .plan import Plan
    from .state import State

__all__ = ["Stepping"]

class _OneCall(Protocol):
    """What :func:`exclusive` needs of its object: the one-call lock."""

    _busy: threading.Lock


_S = TypeVar("_S", bound=_OneCall)
_P = ParamSpec("_P")
_R = TypeVar("_R")


def _tolerances(rtol, atol):
    rtol = _checks.scalar(rtol, "rtol", low=0.0, low_open=True, high=1.0)
    atol = _checks.scalar(atol, "atol", low=0.0)
    return rtol, atol


def exclusive(fn: Callable[Concatenate[_S, _P], _R]) -> Callable[Concatenate[_S, _P], _R]:
    """One call at a time per scene: a scene stepped or changed from two
    Python threads at once would lose steps silently (the kernels release
    the GIL), so a second concurrent call is a ``RuntimeError`` instead."""
    @functools.wraps(fn)
    def call(self: _S, *args: _P.args, **kwargs: _P.kwargs) -> _R:
        busy = self._busy
        if not busy.acquire(blocking=False):
            kind = type(self).__name__
            raise RuntimeError(
                f"{kind}.{fn.__name__}: the {kind} is in use by another call "
                "(another Python thread, or a force field calling back into the scene); "
                "step or change it from one thread at a time, or give each thread "
                "its own")
        try:
            return fn(self, *args, **kwargs)
        finally:
            busy.release()
    return call


class Stepping:
    """Scene's stepping methods (see :class:`~fastparticles.scene.Scene`)."""

    if TYPE_CHECKING:
        # What Scene provides, for the type checker.
        _busy: threading.Lock
        _state: State
        _stable: dict[str, float]
        _dtype: np.dtype[Any]

        @property
        def n(self) -> int: ...

        def plan(self, method: str | None = None) -> Plan: ...

        def _system(self) -> methods.ParticleSystem: ...

    def _init_busy(self) -> None:
        self._busy = threading.Lock()

    def stable_dt(self, method: str = methods.DEFAULT) -> float:
        """The largest stable fixed step [s] of ``method`` (default
        ``methods.DEFAULT``) for this scene (an estimate; ``inf`` where there
        is no limit).

        From the stiffest spring mode, ``omega_max^2 <= max_i sum_s ks_s (1/m_i
        + 1/sqrt(m_i m_j))`` (``2 sqrt(ks/m)`` for a uniform chain), and the
        damping rate of drag and spring damping, against the method's limits
        on the imaginary and real axes: ``min(y_I / omega_max, y_R / c)``
        with ``y_I = 2`` for symplectic Euler and Verlet, ``2 sqrt 2`` for
        RK4, and ``y_R = 2`` for Euler (``k dt / m < 2``).  Forward Euler and
        midpoint are unstable on any undamped spring (0 then);
        ``implicit_euler`` has no limit (``inf``); for ``rk45`` it is the
        limit of its own steps (it chooses them, so step/run do not warn for
        it).  Force fields are not included.  See ``fastparticles.stability``.
        """
        return self._stable_dt(methods.get(method))

    def _stable_dt(self, integ):
        # Cached per method on the scene until its contents change.
        got = self._stable.get(integ.name)
        if got is None:
            got = self._stable[integ.name] = stability.stable_dt(self.plan(), integ)
        return got

    def _warn_dt(self, integ, dt):
        if integ.adaptive:
            return
        limit = self._stable_dt(integ)
        if dt > limit:
            warnings.warn(f"dt = {dt:g} s is above scene.stable_dt({integ.name!r}) = "
                          f"{limit:.4g} s, the run is likely to blow up. "
                          + self._system().explain(integ, dt),
                          StabilityWarning, stacklevel=4)  # via exclusive

    @staticmethod
    def _check_every(value):
        return _checks.count(value, "check_every", low=0)

    @exclusive
    def step(self, dt: float, n: int = 1, method: str = methods.DEFAULT, rtol: float = 1e-6,
             atol: float = 1e-9, check_every: int = CHECK_EVERY,
             max_steps: int = MAX_STEPS) -> Self:
        """Advance ``n`` fixed steps of ``dt`` [s] with ``method`` (default
        ``methods.DEFAULT``, ``"symplectic_euler"``; ``fp.methods()`` lists
        them).

        An adaptive method (``rk45``) instead steps from ``t`` to exactly
        ``t + n dt`` with its own step sizes, controlled by ``rtol`` and
        ``atol`` (ignored by fixed-step methods).

        ``max_steps`` (default ``methods.MAX_STEPS``) caps the steps of
        the call so that every call ends: ``n`` above it is a ValueError;
        an adaptive call that needs more accepted steps raises
        :class:`~fastparticles.InstabilityError` at the last accepted one.
        After any exception (a force field that raises included) x, v and t
        are those of one step.

        Every ``check_every`` steps and at the end the state is checked for
        blow-up (non-finite values, or growth by ``guard.GROWTH`` over
        the call's starting scale); on failure the scene goes back to the last
        check that passed and :class:`~fastparticles.InstabilityError` is
        raised.  ``check_every=0`` turns the checks off.  A
        :class:`~fastparticles.StabilityWarning` is given when ``dt`` is above
        :meth:`stable_dt`.
        """
        dt = _checks.scalar(dt, "dt", low=0.0, low_open=True)
        n = _checks.count(n, "n")
        integ = methods.get(method)
        check_every = self._check_every(check_every)
        max_steps = _checks.count(max_steps, "max_steps", low=1)
        if integ.adaptive:
            rtol, atol = _tolerances(rtol, atol)
            if n and not np.isfinite(self._state.t + n * dt):
                raise ValueError(f"n: t + n * dt overflows (n={n}, dt={dt!r} s); use a "
                                 "smaller n or dt")
        elif n > max_steps:
            raise ValueError(f"n: {n} steps is above max_steps={max_steps} "
                             "(methods.MAX_STEPS by default); pass a larger max_steps "
                             "or take fewer, larger steps")
        if n:
            self._warn_dt(integ, dt)
        if integ.adaptive:  # the adaptive methods' driver takes the tolerances
            cast("DormandPrince", integ).advance(
                self._system(), self._state, dt, n, rtol=rtol, atol=atol,
                check_every=check_every, max_steps=max_steps)
        else:
            integ.advance(self._system(), self._state, dt, n, check_every=check_every)
        return self

    def _run_args(self, t_end, dt, method, record_every, record_v, rtol, atol, check_every,
                  max_steps):
        """:meth:`run`'s arguments, checked (nothing changes before)."""
        t_end = _checks.scalar(t_end, "t_end")
        dt = _checks.scalar(dt, "dt", low=0.0, low_open=True)
        integ = methods.get(method)
        if integ.adaptive:
            rtol, atol = _tolerances(rtol, atol)
        if record_every is not None:
            record_every = _checks.count(record_every, "record_every", low=1)
        if not isinstance(record_v, (bool, np.bool_)):
            raise TypeError(f"record_v: must be True or False, got {type(record_v).__name__}")
        check_every = self._check_every(check_every)
        max_steps = _checks.count(max_steps, "max_steps", low=1)
        return t_end, dt, integ, rtol, atol, record_every, check_every, max_steps

    @exclusive
    def run(self, t_end: float, dt: float = 1e-3, method: str = methods.DEFAULT,
            record_every: int | None = None, record_v: bool = False, rtol: float = 1e-6,
            atol: float = 1e-9, check_every: int = CHECK_EVERY,
            max_steps: int = MAX_STEPS) -> Trajectory:
        """Run to the absolute time ``t_end`` [s]; returns a :class:`Trajectory`.

        ``method`` as in :meth:`step` (default ``"symplectic_euler"``).
        Takes ``round((t_end - t) / dt)`` steps.  Frames are recorded at the
        start, every ``record_every`` steps, and at the end.  Recorded times
        are ``t + k dt`` (a product, not a running sum), and the last is
        ``t_end`` itself when the steps span it within rounding
        (``methods.step_time``).

        An adaptive method (``rk45``) chooses its own steps under ``rtol`` and
        ``atol`` (relative and absolute error per step, Hairer's norm) and
        lands exactly on ``t_end`` and on each recorded time, which are those
        a fixed-step run of ``dt`` would record (``t + j record_every dt``);
        without ``record_every`` it records the start and ``t_end``.  The
        controller's step size is kept in the scene's state between runs.
        ``Trajectory.steps`` counts accepted steps.

        Blow-up checks and the dt warning as in :meth:`step`; the checks span
        the whole run (growth is judged against the state at its start).
        ``max_steps`` as in :meth:`step`: a fixed-step run (or an adaptive
        run's recording grid) of more than ``max_steps`` steps of ``dt`` is
        a ValueError naming dt, and an adaptive run stops with
        InstabilityError after that many accepted steps.
        """
        t_end, dt, integ, rtol, atol, record_every, check_every, max_steps = self._run_args(
            t_end, dt, method, record_every, record_v, rtol, atol, check_every, max_steps)
        st = self._state
        if t_end < st.t:
            raise ValueError(f"t_end: must be >= the scene's time t = {st.t!r}, got {t_end!r}")
        if integ.adaptive and record_every is None:
            n_steps = 0  # dt plays no part
        else:
            n_steps = methods.step_count(t_end - st.t, dt, max_steps)
        every = record_every or max(n_steps, 1)
        chunks = [every] * (n_steps // every) + ([n_steps % every] if n_steps % every else [])
        if integ.adaptive:
            chunks = methods.record_times(st.t, t_end, dt, record_every)
        k = len(chunks) + 1
        ts = np.empty(k)
        xs = np.empty((k, self.n, 3), self._dtype)
        vs = np.empty((k, self.n, 3), self._dtype) if record_v else None
        system = self._system()
        guard = None
        if t_end > st.t and (integ.adaptive or n_steps):
            self._warn_dt(integ, dt)
            if check_every:
                span = (t_end - st.t) if integ.adaptive else n_steps * dt
                guard = Guard(system, st, integ, None if integ.adaptive else dt, span,
                              check_every)

        def record(j):
            ts[j] = st.t
            xs[j] = st.xs.T
            if vs is not None:
                vs[j] = st.vs.T

        record(0)
        if integ.adaptive:  # chunks are the target times; land on each
            n_steps = 0
            for j, target in enumerate(chunks, start=1):
                n_steps += cast("DormandPrince", integ).advance_to(
                    system, st, target, rtol, atol, check_every=0, guard=guard,
                    max_steps=max_steps - n_steps)[0]
                record(j)
        else:
            t0, done = st.t, 0
            for j, c in enumerate(chunks, start=1):
                integ.advance(system, st, dt, c, check_every=0, guard=guard)
                done += c
                st.t = methods.step_time(t0, t_end, dt, done, n_steps)  # no drift; lands on t_end
                record(j)
        if guard is not None:
            guard.finish()
        return Trajectory(t=ts, x=xs, v=vs, steps=n_steps)
