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
from . import base
from .base import MAX_STEPS, Stages, flat
from .explicit import ExplicitRK
from .registry import register

__all__ = ["AdaptiveRK", "DormandPrince", "MAX_REJECT"]

#: Consecutive rejected steps after which the adaptive method gives up
#: (InstabilityError, the state at the last accepted step).  Each rejection
#: shrinks the step by a factor of at most 0.9 (0.2 for a large error), so
#: 50 in a row happen only when no step size helps.
MAX_REJECT = 50


class _Run:
    """One adaptive call: its work arrays, tolerances and counters."""

    def __init__(self, method, system, state, t_end, rtol, atol):
        self.m, self.system, self.state = method, system, state
        self.t_end, self.rtol, self.atol = t_end, rtol, atol
        self.A, _, _ = method.tableau(system.dtype)
        self.s = s = len(method.c)  # stages, the last one at the step's end
        self.w = Stages(system, state, method.name, s)
        self.y1 = state.work(method.name + ".y1", self.w.y.shape)
        self.y1f = flat(self.y1)
        self.combine = krk.combine.pick(system.n)
        self.est = state.work(method.name + ".est",
                              method.est_shape(min(self.w.y0f.shape[0], krk.BLOCK)), np.float64)
        # Contact events (kernels.rk.contact_cut / contact_apply): the planes
        # as the system gives them, when it has any.
        self.contacts = system.contacts() if system.alters_state else None
        if self.contacts is not None:
            self.cbuf = state.work(method.name + ".contact", (8,))
        self.accepted = self.rejected = self.nfev = 0
        self.t = state.t

    def fail(self, msg):
        return InstabilityError(msg + self.system.explain(self.m, None),
                                step=self.accepted, good_step=self.accepted, t=self.t)

    def give_up(self, underflow, h, tries):
        """The InstabilityError of a step that underflowed or of
        ``MAX_REJECT`` rejections in a row, at the last accepted step."""
        why = (f"step size {h:.3g} s underflowed" if underflow else
               f"{tries} steps in a row were rejected (MAX_REJECT), the last of {h:.3g} s")
        return self.fail(f"{self.m.name}: {why} at t = {float(self.t)!r} s (rtol={self.rtol}, "
                         f"atol={self.atol}); the state is left at the last accepted step (a "
                         "non-finite or exploding derivative is the usual cause). ")

    def compiled(self, run, h, guard, max_steps):
        """Accepted steps in one compiled call (``kernels.adaptive_loop``)
        up to ``t_end``, the guard's next check or ``max_steps``; returns the
        next step.  The state, ``t`` and ``h`` as ``commit`` leaves them."""
        c = max_steps - self.accepted
        # Without checks, calls of about COMPILED_WORK particle-steps: Ctrl-C
        # is seen between them.  The bits do not depend on the split.
        c = (guard.chunk(c) if guard is not None else
             min(c, max(1, base.COMPILED_WORK // max(self.system.n, 1))))
        status, t, h, h_next, acc, rej, nfev, tries = run(self.t, self.t_end, h, self.rtol,
                                                          self.atol, c)
        self.accepted += acc
        self.rejected += rej
        self.nfev += nfev
        self.t = self.state.t = t
        if acc:
            self.state.h = h_next
        if status == kadapt.NONFINITE:  # after a contact: restart's check raises
            self.m._check_derivative(self.system, self.w, self.t, self.accepted)
        if guard is not None:
            guard.after(acc)
        if status != kadapt.DONE:
            raise self.give_up(status == kadapt.UNDERFLOW, h, tries)
        return h_next

    def restart(self):
        """``k0 = F(y0)`` afresh at the state (after a change to it)."""
        sys, st, w = self.system, self.state, self.w
        sys.before_step(st)
        sys.pack(st, w.y0)
        sys.rhs(self.t, w.y0, w.k[0])
        self.nfev += 1
        self.m._check_derivative(sys, w, self.t, self.accepted)

    def stages(self, h):
        """Stages 2..s of a step of ``h`` from ``y0`` (the last one is the
        derivative at ``y1``); its error norm."""
        w, c, last = self.w, self.m.c, self.s - 1
        hh = self.system.dtype.type(h)
        for i in range(1, self.s):
            self.combine(w.y0f, hh, w.kf, self.A[i], i, self.y1f if i == last else w.yf)
            self.system.rhs(self.t + c[i] * h, self.y1 if i == last else w.y, w.k[i])
        self.nfev += last
        return self.m.error_norm(w.y0f, self.y1f, w.kf, h, self.rtol, self.atol, self.est)

    def contact_cut(self, h):
        p, w = self.contacts, self.w
        return krk.contact_cut(w.y0, self.y1, w.k[0, 3:], w.k[self.s - 1, 3:], p.inv_mass,
                               p.planes, h, self.rtol, self.atol)

    def attempt(self, h, last):
        """Steps from ``t`` tried until one is accepted.  Returns ``(h, last,
        err, failed, cut, h_ok)``: the step taken, whether it lands on
        ``t_end``, the error and rejection flag the controller uses, and for
        a step cut to a contact event the uncut accepted step ``h_ok``."""
        m, t_end = self.m, self.t_end
        min_h = 16 * np.finfo(np.float64).eps * max(abs(self.t), abs(t_end))
        failed = cut = False
        tries = cuts = 0
        h_ok = None
        while True:
            # not (h >= min_h): a NaN step is an underflow too (h < min_h
            # is False for NaN, and the loop would never end).
            if not h >= min_h or tries >= MAX_REJECT:
                raise self.give_up(not h >= min_h, h, tries)
            tries += 1
            err = self.stages(h)
            if err <= 1.0:
                if self.contacts is None:
                    break
                # A contact inside the step: retry the step cut to it.  Each
                # cut is shorter than the last; after MAX_CUTS, or at the
                # smallest step, the step stands as it is (the event then
                # acts less precisely, but the call goes on).
                h_cut = self.contact_cut(h)
                if not h_cut < h or h <= min_h or cuts >= m.MAX_CUTS:
                    break
                if not cut:
                    h_ok, err_ok, failed_ok = h, err, failed
                cut = True
                cuts += 1
                self.rejected += 1
                h = max(h_cut, min_h)
                last = False
                continue
            self.rejected += 1
            failed = True
            fac = m.SAFETY * err ** m.exponent if np.isfinite(err) else m.FAC_MIN
            h = h * max(m.FAC_MIN, min(1.0, fac))
            last = False
        if cut:
            # A step cut to an event says little about the step size: the
            # next one is the controller's choice for the uncut step.
            err, failed = err_ok, failed_ok
        return h, last, err, failed, cut, h_ok

    def next_step(self, h, last, err, failed, cut, h_ok, h_prop):
        """The controller's next step after an accepted one."""
        m = self.m
        if err == 0:
            fac = m.FAC_MAX
        else:
            fac = min(m.FAC_MAX, max(m.FAC_MIN, m.SAFETY * err ** m.exponent))
        if failed:
            fac = min(1.0, fac)
        h_next = (h_ok if cut else h) * fac
        if last and h < h_prop:
            h_next = max(h_next, h_prop)  # a step cut to land says little
        return h_next

    def commit(self, h, h_next):
        """Accept ``y1``: the state, its time and step, then the contacts."""
        sys, st, w = self.system, self.state, self.w
        sys.unpack(self.y1, st)
        st.t = self.t
        st.h = h_next
        if self.contacts is not None:
            p = self.contacts
            krk.contact_apply(w.y0, st.xs, st.vs, p.inv_mass, p.planes, h,
                              self.rtol, self.atol, self.cbuf)
        else:
            sys.after_step(st, h, self.m.contact_drift * h)
        if sys.alters_state:
            self.restart()
        else:
            w.y0[...] = self.y1
            w.k[0] = w.k[self.s - 1]

    def one_step(self, h):
        """One accepted step from ``t`` proposed at ``h``; returns the next."""
        h_prop = h
        last = self.t + 1.01 * h >= self.t_end  # no sliver step before t_end
        if last:
            h = self.t_end - self.t
        h, last, err, failed, cut, h_ok = self.attempt(h, last)
        self.accepted += 1
        self.t = self.t_end if last else self.t + h
        h_next = self.next_step(h, last, err, failed, cut, h_ok, h_prop)
        self.commit(h, h_next)
        return h_next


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

    Where the system offers it (``system.compiled_chunk``: the one-pass
    spring scenes of ``kernels.stepping``, planes too), the steps between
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
        run = _Run(self, system, state, t_end, rtol, atol)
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
        # The whole loop compiled where the system offers it (None: a force
        # field, pair forces, spheres, tracers, plan.COMPILED off): same bits.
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
