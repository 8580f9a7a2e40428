"""One call of an adaptive Runge-Kutta method (``methods.adaptive``): its
work arrays, the attempt / controller / commit cycle of each step, contact
events, and the compiled loop's chunks (``kernels.adaptive_loop``)."""

import numpy as np

from ..errors import InstabilityError
from ..kernels import adaptive_loop as kadapt
from ..kernels import rk as krk
from . import base
from .base import Stages, flat


class AdaptiveRun:
    """One adaptive call: its work arrays, tolerances and counters.

    ``max_reject``: consecutive rejections after which the call gives up
    (``methods.adaptive.MAX_REJECT``, read at each call)."""

    def __init__(self, method, system, state, t_end, rtol, atol, max_reject):
        self.m, self.system, self.state = method, system, state
        self.max_reject = max_reject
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
        try:
            status, t, h, h_next, acc, rej, nfev, tries = run(self.t, self.t_end, h, self.rtol,
                                                              self.atol, c)
        except BaseException:
            # A force field raised inside: the runner left x and v at the
            # last accepted step; its t and h as commit leaves them.
            t, h_next, acc = run.done()
            if acc:
                self.accepted += acc
                self.t = self.state.t = t
                self.state.h = h_next
            raise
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
            if not h >= min_h or tries >= self.max_reject:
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
