"""The compiled adaptive loop: the accepted and rejected steps of an embedded
Runge-Kutta pair (``rk45``, ``dop853``) up to the next stop in one call.

For the scenes of ``kernels.stepping`` (the one-pass or staged spring
derivative: gravity, drag, springs, pins, point planes; force fields, ``ff``,
at the stage times ``t + c_i h`` of the Python loop), :func:`adaptive_chunk` runs what
``methods.adaptive_run.AdaptiveRun.one_step`` does per step, with no Python per stage
or per step: the stages (``stepping._combine`` and ``stepping._stage``, the
kernels and arguments of ``system.rhs``), the method's error norm
(``rk.error_norm`` or DOP853's ``rk.error_norm_53``), the controller (accept
when ``err <= 1``; a rejected step retried at ``h max(fac_min, min(1,
safety err^exponent))``; the next step ``h min(fac_max, max(fac_min, safety
err^exponent))``, no growth right after a rejection, and a step cut to land
on ``t_end`` not shrinking the next), landing exactly on ``t_end``, and the
same failure tests (the step underflowing ``16 eps max(|t|, |t_end|)``,
``max_reject`` rejections in a row).  With planes, their contact events as
``AdaptiveRun.attempt`` and ``commit`` take them: an accepted step retried cut to
an event (``contacts.contact_cut``), the contacts applied after it
(``contacts.contact_apply``), the pins and the derivative afresh, checked
finite.  Same operations in the same order as the Python driver, so the same
bits, step counts and errors.

The loop stops at ``t_end`` or after ``max_acc`` accepted steps (the caller's
guard check or ``max_steps``), or at a failure; ``xs, vs`` then hold the last
accepted step.  A force field that raises ends it at once: ``prog`` then
holds ``(t, h_next, accepted)`` of the last accepted step, and the runner
puts that step into ``xs, vs`` (the Python loop's state after the raise).
With force fields the loop is compiled without the disk cache
(``userfn.uncached``).
"""

import numpy as np

from .._jit import jit
from . import rk as _krk
from . import stepping as _kstep
from .stepping import _combine, _copy_rows, _pins, _stage
from .userfn import uncached

#: The kind code of this loop in a method's compiled spec (``kernels.stepping``
#: has 0..2).
ADAPTIVE = 3

#: Error norms: Hairer's RMS norm of one embedded estimate (rk45), and
#: DOP853's norm of its 5th- and 3rd-order estimates.
NORM_RMS = 0
NORM_53 = 1

#: Status codes of :func:`adaptive_chunk`.
DONE = 0        # reached t_end, or max_acc accepted steps
UNDERFLOW = 1   # the step fell below the smallest one t resolves (or is NaN)
REJECTED = 2    # max_reject steps in a row were rejected
NONFINITE = 3   # the derivative at an accepted state (after contacts) is not finite

_EPS16 = 16 * np.finfo(np.float64).eps


@jit
def _attempt(par, scene, f, y0, y, y1, k, A, s, hh, h, norm, e5, e3, est, rtol, atol, t, ff, c):
    """Stages 2..s of a step of ``h`` from ``y0`` at ``t`` (the last one at
    ``y1``, the step's end; stage i at ``t + c[i] h``) and its error norm,
    as ``AdaptiveRun.stages``."""
    y0f = y0.reshape(-1)
    yf = y.reshape(-1)
    y1f = y1.reshape(-1)
    kf = k.reshape(k.shape[0], -1)
    last = s - 1
    for i in range(1, s):
        if i == last:
            _combine(par, y0f, hh, kf, A[i], i, y1f)
            _stage(par, y1, k, i, t + c[i] * h, scene, ff, f)
        else:
            _combine(par, y0f, hh, kf, A[i], i, yf)
            _stage(par, y, k, i, t + c[i] * h, scene, ff, f)
    if norm == NORM_RMS:
        return _krk.error_norm(y0f, y1f, kf, e5, h, rtol, atol, est[0])
    return _krk.error_norm_53(y0f, y1f, kf, e5, e3, h, rtol, atol, est[0], est[1])


@jit
def _next_step(h_base, h, h_prop, last, err, failed, ctrl):
    """``AdaptiveRun.next_step``: ``h_base`` is the step taken, or for a step cut
    to a contact event the uncut accepted one."""
    safety, fac_min, fac_max, exponent = ctrl[0], ctrl[1], ctrl[2], ctrl[3]
    if err == 0:
        fac = fac_max
    else:
        fac = min(fac_max, max(fac_min, safety * err ** exponent))
    if failed:
        fac = min(1.0, fac)
    h_next = h_base * fac
    if last and h < h_prop:
        h_next = max(h_next, h_prop)  # a step cut to land says little
    return h_next


@jit
def _accept(y0, y1, k, s):
    """``y0 = y1``, ``k[0] = k[s - 1]``: exact copies."""
    y0f = y0.reshape(-1)
    y1f = y1.reshape(-1)
    k0 = k[0].reshape(-1)
    kl = k[s - 1].reshape(-1)
    for i in range(y0f.shape[0]):
        y0f[i] = y1f[i]
        k0[i] = kl[i]


@jit
def _commit_contacts(par, scene, xs, vs, f, y0, y1, k, h, rtol, atol, cbuf, t, ff):
    """``AdaptiveRun.commit`` with planes: ``y1`` into the state, the contacts
    (``contacts.contact_apply``), then ``restart``: the pins, the state
    packed into ``y0`` and its derivative into ``k[0]``.  Returns whether
    that derivative is finite (``_check_derivative``'s test)."""
    _copy_rows(y1[:3], xs, 0)
    _copy_rows(y1[3:], vs, 0)
    _krk.contact_apply(y0, xs, vs, scene[1], scene[5], h, rtol, atol, cbuf)
    _pins(vs, scene)
    _copy_rows(xs, y0, 0)
    _copy_rows(vs, y0, 3)
    _stage(par, y0, k, 0, t, scene, ff, f)
    k0 = k[0].reshape(-1)
    for i in range(k0.shape[0]):
        if not np.isfinite(k0[i]):
            return False
    return True


@jit
def _try_step(par, scene, f, y0, y, y1, k, A, s, hbuf, norm, e5, e3, est, ctrl, lim, t, t_end,
              h, rtol, atol, contacts, ff, c):
    """``AdaptiveRun.attempt`` (with ``last`` and ``min_h`` of ``one_step``): steps
    from ``t`` tried until one is accepted.  Returns ``(status, h, last,
    err, failed, h_base, tries, rejected, nfev)``; ``lim``: (max_reject,
    max_cuts)."""
    fac_min, safety, exponent = ctrl[1], ctrl[0], ctrl[3]
    last = t + 1.01 * h >= t_end  # no sliver step before t_end
    if last:
        h = t_end - t
    min_h = _EPS16 * max(abs(t), abs(t_end))
    failed = cut = False
    tries = cuts = rej = nfev = 0
    h_ok, err_ok, failed_ok = h, 0.0, False
    err = 0.0
    while True:
        # not (h >= min_h): a NaN step is an underflow too.
        if not h >= min_h:
            return UNDERFLOW, h, last, err, failed, h, tries, rej, nfev
        if tries >= lim[0]:
            return REJECTED, h, last, err, failed, h, tries, rej, nfev
        tries += 1
        hbuf[0] = h
        err = _attempt(par, scene, f, y0, y, y1, k, A, s, hbuf[0], h, norm, e5, e3, est,
                       rtol, atol, t, ff, c)
        nfev += s - 1
        if err <= 1.0:
            if not contacts:
                break
            # A contact inside the step: retried cut to it (at most max_cuts
            # times, never below min_h), as AdaptiveRun.attempt.
            h_cut = _krk.contact_cut(y0, y1, k[0, 3:], k[s - 1, 3:], scene[1], scene[5], h,
                                     rtol, atol)
            if not h_cut < h or h <= min_h or cuts >= lim[1]:
                break
            if not cut:
                h_ok, err_ok, failed_ok = h, err, failed
            cut = True
            cuts += 1
            rej += 1
            h = max(h_cut, min_h)
            last = False
            continue
        rej += 1
        failed = True
        fac = safety * err ** exponent if np.isfinite(err) else fac_min
        h = h * max(fac_min, min(1.0, fac))
        last = False
    if cut:
        return DONE, h, last, err_ok, failed_ok, h_ok, tries, rej, nfev
    return DONE, h, last, err, failed, h, tries, rej, nfev


@jit
def adaptive_chunk(par, scene, xs, vs, f, y0, y, y1, k, A, s, hbuf, norm, e5, e3, est, ctrl,
                   lim, contacts, cbuf, ff, c, prog, t, t_end, h, rtol, atol, max_acc):
    """Accepted steps from ``t`` [s] (``y0``, ``k[0]``: the state and its
    derivative there) towards ``t_end``, proposing ``h`` [s] first.

    xs, vs (3, N) out; f (3, N) the force accumulator; y0, y, y1 (6, N) and
    k (S, 6, N) the method's work arrays (C-contiguous); A (S, S) in the
    dtype; ``s`` the stages; ``hbuf`` (1,) in the dtype (the step in the
    dtype, as ``system.dtype.type(h)``); e5, e3 (S,) float64 the error
    weights (e3 unused by ``NORM_RMS``); est (2, B) float64; ``ctrl`` float64
    ``(safety, fac_min, fac_max, exponent)``; ``lim`` ``(max_reject,
    max_cuts)``; ``contacts``: the scene's planes are contact events (then
    ``cbuf`` (8,) in the dtype is ``contact_apply``'s work array); ``ff``
    the force fields (``userfn.field_adder``, None: none), ``c`` (S,)
    float64 the nodes; ``prog`` (3,) float64: ``(t, h_next, accepted)``
    after each accepted step.

    Returns ``(status, t, h, h_next, accepted, rejected, nfev, tries)``:
    the time of the last accepted step, the step in play (at a failure, the
    one that failed), the proposal after the last accepted step, the counts
    of this call and the tries of the last step.
    """
    acc = rej = nfev = tries = 0
    h_next = h
    status = DONE
    while t < t_end and acc < max_acc:
        h_prop = h
        status, h, last, err, failed, h_base, tries, r, n = _try_step(
            par, scene, f, y0, y, y1, k, A, s, hbuf, norm, e5, e3, est, ctrl, lim, t, t_end,
            h, rtol, atol, contacts, ff, c)
        rej += r
        nfev += n
        if status != DONE:
            break
        acc += 1
        t = t_end if last else t + h
        h_next = _next_step(h_base, h, h_prop, last, err, failed, ctrl)
        prog[0] = t
        prog[1] = h_next
        prog[2] = acc
        if contacts:
            nfev += 1
            if not _commit_contacts(par, scene, xs, vs, f, y0, y1, k, h, rtol, atol, cbuf, t, ff):
                status = NONFINITE
                break
        else:
            # The next step starts at y1 with the last stage as its first
            # (first same as last).
            _accept(y0, y1, k, s)
        h = h_next
    if not contacts:
        _copy_rows(y0[:3], xs, 0)
        _copy_rows(y0[3:], vs, 0)
    return status, t, h, h_next, acc, rej, nfev, tries


#: The loop with force fields (``userfn.uncached`` copies).
FIELDS = uncached(("_attempt", "_commit_contacts", "_try_step", "adaptive_chunk"),
                         globals(), {"_stage": _kstep.FIELDS["_stage"]},
                         inline=("_attempt", "_commit_contacts", "_try_step"))


def runner(spec, work, par, scene, xs, vs, f, contacts, ff=None, c=None):
    """``run(t, t_end, h, rtol, atol, max_acc) -> adaptive_chunk's tuple`` on
    these arrays (``Plan.compiled_chunk`` builds it once per call of the
    method's driver).  ``spec``: ``(ADAPTIVE, A, (norm, e5, e3, ctrl,
    max_reject, max_cuts), s, None, drift)``; ``work``: ``(y0, y, y1, k,
    est)``; ``contacts``: the scene's planes are contact events; ``ff`` the
    force fields (None: none) and ``c`` (S,) the nodes.  ``run.done()``:
    ``(t, h_next, accepted)`` of the last accepted step of the last call
    (``accepted`` 0: none); after an exception the runner has put that step
    into ``xs, vs``."""
    _, A, est_spec, s, _, _ = spec
    norm, e5, e3, ctrl, max_reject, max_cuts = est_spec
    y0, y, y1, k, est = work
    hbuf = np.zeros(1, y0.dtype)
    cbuf = np.zeros(8, y0.dtype)
    prog = np.zeros(3)
    lim = (int(max_reject), int(max_cuts))
    c = np.zeros(s) if c is None else np.ascontiguousarray(c, np.float64)
    fields = FIELDS["adaptive_chunk"] if ff is not None else None

    def run(t, t_end, h, rtol, atol, max_acc):
        prog[:] = (t, h, 0)
        loop = fields if fields is not None else adaptive_chunk  # monkeypatchable
        try:
            return loop(par, scene, xs, vs, f, y0, y, y1, k, A, s, hbuf, norm, e5, e3, est, ctrl,
                        lim, bool(contacts), cbuf, ff, c, prog, float(t), float(t_end), float(h),
                        float(rtol), float(atol), int(max_acc))
        except BaseException:
            if not contacts:  # y0: the last accepted step (the call's start at first)
                _copy_rows(y0[:3], xs, 0)
                _copy_rows(y0[3:], vs, 0)
            raise
    run.done = lambda: (float(prog[0]), float(prog[1]), int(prog[2]))
    return run
