"""The adaptive Runge-Kutta driver (error control, landing on target times,
contact events) and Dormand-Prince 5(4), ``rk45``.

:class:`AdaptiveRK` is the one driver: an embedded pair is its tableau (with
the first-same-as-last row: the last stage is the derivative at the step's
end), its error norm (:meth:`AdaptiveRK.error_norm`) and the order of its
error estimate (the controller's exponent).  ``rk45`` here and ``dop853``
(``methods.dop853``) are two such tableaux."""

import math

import numpy as np

from ..errors import InstabilityError
from ..guard import CHECK_EVERY, Guard
from ..kernels import adaptive_loop as kadapt
from ..kernels import rk as krk
from .adaptive_run import AdaptiveRun
from .base import MAX_STEPS, Stages
from .explicit import ExplicitRK
from .registry import register

__all__ = ["AdaptiveRK", "DormandPrince", "MAX_REJECT"]

#: Consecutive rejected steps after which the adaptive method gives up
#: (InstabilityError, the state at the last accepted step).  Each rejection
#: shrinks the step by a factor of at most 0.9 (0.2 for a large error), so
#: 50 in a row happen only when no step size helps.
MAX_REJECT = 50


class AdaptiveRK(ExplicitRK):
    """An embedded explicit Runge-Kutta pair with error control: the driver
    of every adaptive method.

    A subclass gives its tableau ``A``, ``b``, ``c`` (``s`` stages, the last
    row of ``A`` equal to ``b`` and ``c[-1] = 1``, so that the last stage is
    the derivative at the step's end, the next step's first: first same as
    last), the order of its error estimate ``error_order`` (the controller's
    exponent is ``-1 / (error_order + 1)``), and its error norm
    (:meth:`error_norm`, with :meth:`est_shape`).

    The controller (docs/numerics.md): accept when ``err <= 1``; the next
    step is ``h min(10, max(0.2, 0.9 err^exponent))``, with no growth right
    after a rejection; rejected steps are retried smaller.  The first step
    comes from Hairer's starting-step heuristic; the step in use is
    ``state.h``, so it survives between calls and in checkpoints.  The last
    stage of an accepted step is the next step's first, except after a
    collision changed the state.  Steps are cut to land exactly on each
    target time, and with collision planes to land on each contact event
    within the tolerance (``advance_to``), so that a bounce or a friction
    stop happens at its time whatever the step size; the resting test of a
    contact is ``kernels.rk.contact_apply``'s, independent of the step.
    Every call ends: non-finite derivatives, vanishing steps, ``MAX_REJECT``
    rejections in a row and ``max_steps`` accepted steps raise
    :class:`InstabilityError` with the state at the last accepted step.

    Where the system offers it (``system.compiled_chunk``: the scenes of
    ``kernels.stepping``, planes and force fields too), the steps between
    two guard checks run as one compiled call (``kernels.adaptive_loop``,
    from :meth:`compiled_spec` and :meth:`estimator`), with the same steps
    and bits as this Python loop.
    """

    adaptive = True
    SAFETY = 0.9
    FAC_MIN = 0.2
    FAC_MAX = 10.0
    #: Retries of one step cut to a contact event (``advance_to``).
    MAX_CUTS = 10
    #: The order of the error estimate: the local error it measures is
    #: O(h^(error_order + 1)).
    error_order = 4

    @property
    def exponent(self):
        """The controller's exponent, ``-1 / (error_order + 1)``."""
        return -1 / (self.error_order + 1)

    def estimator(self):
        """``(norm, e5, e3)`` of the compiled loop: the error norm's code in
        ``kernels.adaptive_loop`` and its float64 weights (S,)."""
        raise NotImplementedError  # pragma: no cover - abstract

    def compiled_spec(self, system, state):
        """``(spec, work)`` of the compiled adaptive loop
        (``kernels.adaptive_loop.runner``): the tableau, the estimator and
        the controller's constants; the work arrays ``_Run`` uses."""
        A, _, _ = self.tableau(system.dtype)
        s = len(self.c)
        w = Stages(system, state, self.name, s)
        y1 = state.work(self.name + ".y1", w.y.shape)
        est = state.work(self.name + ".est2", (2, min(w.y0f.shape[0], krk.BLOCK)), np.float64)
        ctrl = np.array([self.SAFETY, self.FAC_MIN, self.FAC_MAX, self.exponent])
        norm, e5, e3 = self.estimator()
        return ((kadapt.ADAPTIVE, A, (norm, e5, e3, ctrl, MAX_REJECT, self.MAX_CUTS), s, None,
                 self.contact_drift), (w.y0, w.y, y1, w.k, est))

    def est_shape(self, m):
        """Shape of the float64 work array of the error norm, for blocks of
        ``m`` values."""
        return (m,)

    def error_norm(self, y0, y1, k, h, rtol, atol, est):  # pragma: no cover - abstract
        """The error norm of a step of ``h`` [s] from ``y0`` to ``y1`` (flat)
        with stage derivatives ``k`` (s, L); accepted when ``<= 1``."""
        raise NotImplementedError

    def step(self, system, state, t, dt):
        """One fixed step of the higher-order solution (no error control)."""
        super().step(system, state, t, dt)

    def advance(self, system, state, dt, n, rtol=1e-6, atol=1e-9, check_every=CHECK_EVERY,
                guard=None, max_steps=MAX_STEPS):
        """Adaptive steps from ``state.t`` to exactly ``state.t + n dt``."""
        if n == 0:
            return (0, 0, 0)
        return self.advance_to(system, state, state.t + n * dt, rtol, atol, check_every,
                               guard, max_steps=max_steps)

    def advance_to(self, system, state, t_end, rtol=1e-6, atol=1e-9, check_every=CHECK_EVERY,
                   guard=None, max_steps=MAX_STEPS):
        """Adaptive steps to land exactly on ``t_end`` [s].

        Returns (accepted steps, rejected steps, derivative evaluations).
        Every call ends: it raises :class:`InstabilityError`, leaving the
        state at the last accepted step (``x, v, t`` and ``h`` of one step),
        when the derivative is non-finite at an accepted state, when the
        step size underflows (or becomes NaN), after ``MAX_REJECT``
        consecutive rejections, and after ``max_steps`` accepted steps; and
        at the last passed check (:class:`~fastparticles.guard.Guard`, every
        ``check_every`` accepted steps) when the state blows up.

        With collision planes the contacts are part of the error control
        (``kernels.rk.contact_cut``): a step in which a particle would hit a
        plane more than the tolerance ``atol + rtol |x|`` late, or in which
        friction would stop a resting particle that much late, is retried
        cut to the event, so the collision acts at its time; the resting
        test does not depend on the step (``kernels.rk.contact_apply``:
        a bounce that would rise less than the tolerance rests)."""
        t = state.t
        if not t_end > t:
            return (0, 0, 0)
        if not math.isfinite(t_end):
            raise ValueError(f"t_end: must be finite, got {t_end!r} (is n * dt too large?)")
        own = guard is None and check_every
        if own:
            guard = Guard(system, state, self, None, t_end - t, check_every)
        run = AdaptiveRun(self, system, state, t_end, rtol, atol, MAX_REJECT)
        run.restart()
        h = state.h
        if h is None or not h > 0:
            h = self._initial_step(system, run.w, t, t_end - t, rtol, atol)
            run.nfev += 1
        # A first step below the smallest one t can resolve would stop the
        # run at once: a starting step when |v| dwarfs |x| (1e150 m/s from the
        # origin), or a step kept from an earlier call on a much smaller time
        # scale (or a checkpoint's): start at that smallest step and let the
        # controller judge it.
        h = max(h, 16 * np.finfo(np.float64).eps * max(abs(t), abs(t_end)))
        # The whole loop compiled where the system offers it (None: pair
        # forces, spheres, tracers, plan.COMPILED off): same bits.
        compiled = system.compiled_chunk(self, state, t_end - t)
        while run.t < t_end:
            if run.accepted >= max_steps:
                raise run.fail(
                    f"{self.name}: {run.accepted} accepted steps (max_steps={max_steps}) did not "
                    f"reach t_end = {t_end!r} s; the state is left at the last accepted step, "
                    f"t = {float(run.t)!r} s, step {h:.3g} s. Raise max_steps, or loosen "
                    f"rtol={rtol} / atol={atol}. ")
            if compiled is not None:
                h = run.compiled(compiled, h, guard, max_steps)
                continue
            h = run.one_step(h)
            if guard is not None:
                guard.after(1)
        state.t = t_end
        if own:
            guard.finish()
        return (run.accepted, run.rejected, run.nfev)

    def _check_derivative(self, system, w, t, accepted):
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
            f"{self.name}: the derivative is non-finite (NaN or inf) at t = {t!r} s "
            f"(particle {i}): a force field or flow field returns NaN or inf there; the state is left at "
            "the last accepted step. " + system.explain(self, None),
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
            h1 = (0.01 / max(d1, d2)) ** (1 / (self.error_order + 1))
        return min(100 * h0, h1, span)


@register
class DormandPrince(AdaptiveRK):
    """Adaptive Dormand-Prince 5(4) (the tableau of scipy's ``RK45``).

    Error norm as in docs/numerics.md: ``err = RMS(h sum (b5 - b4)_i k_i
    / (atol + rtol max(|y0|, |y1|)))``; the controller's exponent is
    ``-1/5`` (:class:`AdaptiveRK` for the rest).
    """

    name = "rk45"
    order = 5
    error_order = 4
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

    def __init__(self):
        super().__init__()
        self._E = np.array(self.E, np.float64)

    def estimator(self):
        return (kadapt.NORM_RMS, self._E, self._E)

    def error_norm(self, y0, y1, k, h, rtol, atol, est):
        """Hairer's RMS norm of ``h sum (b5 - b4)_i k_i`` (``kernels.rk.error_norm``)."""
        return krk.error_norm(y0, y1, k, self._E, h, rtol, atol, est)
