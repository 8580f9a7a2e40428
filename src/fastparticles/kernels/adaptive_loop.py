"""The compiled adaptive loop: the accepted and rejected steps of an embedded
Runge-Kutta pair (``rk45``, ``dop853``) up to the next stop in one call.

For the scenes of ``kernels.stepping`` (the one-pass or staged spring
derivative: gravity, drag, springs, pins; no planes, no force field, nothing
that reads t), :func:`adaptive_chunk` runs what
``methods.adaptive._Run.one_step`` does per step, with no Python per stage
or per step: the stages (``stepping._combine`` and ``stepping._stage``, the
kernels and arguments of ``system.rhs``), the method's error norm
(``rk.error_norm`` or DOP853's ``rk.error_norm_53``), the controller (accept
when ``err <= 1``; a rejected step retried at ``h max(fac_min, min(1,
safety err^exponent))``; the next step ``h min(fac_max, max(fac_min, safety
err^exponent))``, no growth right after a rejection, and a step cut to land
on ``t_end`` not shrinking the next), landing exactly on ``t_end``, and the
same failure tests (the step underflowing ``16 eps max(|t|, |t_end|)``,
``max_reject`` rejections in a row).  Same operations in the same order as
the Python driver, so the same bits, step counts and errors.

The loop stops at ``t_end`` or after ``max_acc`` accepted steps (the caller's
guard check or ``max_steps``), or at a failure; ``xs, vs`` then hold the last
accepted step.  Scenes with planes (contact events) step from Python.
"""

import numpy as np

from .._jit import jit
from . import rk as _krk
from .stepping import _combine, _copy_rows, _stage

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

_EPS16 = 16 * np.finfo(np.float64).eps


@jit
def _attempt(par, scene, f, y0, y, y1, k, A, s, hh, h, norm, e5, e3, est, rtol, atol):
    """Stages 2..s of a step of ``h`` from ``y0`` (the last one at ``y1``,
    the step's end) and its error norm, as ``_Run.stages``."""
    y0f = y0.reshape(-1)
    yf = y.reshape(-1)
    y1f = y1.reshape(-1)
    kf = k.reshape(k.shape[0], -1)
    last = s - 1
    for i in range(1, s):
        if i == last:
            _combine(par, y0f, hh, kf, A[i], i, y1f)
            _stage(par, y1, k, i, scene, f)
        else:
            _combine(par, y0f, hh, kf, A[i], i, yf)
            _stage(par, y, k, i, scene, f)
    if norm == NORM_RMS:
        return _krk.error_norm(y0f, y1f, kf, e5, h, rtol, atol, est[0])
    return _krk.error_norm_53(y0f, y1f, kf, e5, e3, h, rtol, atol, est[0], est[1])


@jit
def _next_step(h, h_prop, last, err, failed, ctrl):
    """``_Run.next_step`` without contact events."""
    safety, fac_min, fac_max, exponent = ctrl[0], ctrl[1], ctrl[2], ctrl[3]
    if err == 0:
        fac = fac_max
    else:
        fac = min(fac_max, max(fac_min, safety * err ** exponent))
    if failed:
        fac = min(1.0, fac)
    h_next = h * fac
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
def adaptive_chunk(par, scene, xs, vs, f, y0, y, y1, k, A, s, hbuf, norm, e5, e3, est, ctrl,
                   max_reject, t, t_end, h, rtol, atol, max_acc):
    """Accepted steps from ``t`` [s] (``y0``, ``k[0]``: the state and its
    derivative there) towards ``t_end``, proposing ``h`` [s] first.

    xs, vs (3, N) out; f (3, N) the force accumulator; y0, y, y1 (6, N) and
    k (S, 6, N) the method's work arrays (C-contiguous); A (S, S) in the
    dtype; ``s`` the stages; ``hbuf`` (1,) in the dtype (the step in the
    dtype, as ``system.dtype.type(h)``); e5, e3 (S,) float64 the error
    weights (e3 unused by ``NORM_RMS``); est (2, B) float64; ``ctrl`` float64
    ``(safety, fac_min, fac_max, exponent)``.

    Returns ``(status, t, h, h_next, accepted, rejected, nfev, tries)``:
    the time of the last accepted step, the step in play (at a failure, the
    one that failed), the proposal after the last accepted step, the counts
    of this call and the tries of the last step.
    """
    fac_min, safety, exponent = ctrl[1], ctrl[0], ctrl[3]
    acc = 0
    rej = 0
    nfev = 0
    tries = 0
    h_next = h
    status = DONE
    while t < t_end and acc < max_acc:
        h_prop = h
        last = t + 1.01 * h >= t_end  # no sliver step before t_end
        if last:
            h = t_end - t
        min_h = _EPS16 * max(abs(t), abs(t_end))
        failed = False
        tries = 0
        while True:
            # not (h >= min_h): a NaN step is an underflow too.
            if not h >= min_h:
                status = UNDERFLOW
                break
            if tries >= max_reject:
                status = REJECTED
                break
            tries += 1
            hbuf[0] = h
            err = _attempt(par, scene, f, y0, y, y1, k, A, s, hbuf[0], h, norm, e5, e3, est,
                           rtol, atol)
            nfev += s - 1
            if err <= 1.0:
                break
            rej += 1
            failed = True
            fac = safety * err ** exponent if np.isfinite(err) else fac_min
            h = h * max(fac_min, min(1.0, fac))
            last = False
        if status != DONE:
            break
        acc += 1
        t = t_end if last else t + h
        h_next = _next_step(h, h_prop, last, err, failed, ctrl)
        # Accept y1 (commit without contacts): the next step starts there
        # with the last stage as its first (first same as last).
        _accept(y0, y1, k, s)
        h = h_next
    _copy_rows(y0[:3], xs, 0)
    _copy_rows(y0[3:], vs, 0)
    return status, t, h, h_next, acc, rej, nfev, tries


def runner(spec, work, par, scene, xs, vs, f):
    """``run(t, t_end, h, rtol, atol, max_acc) -> adaptive_chunk's tuple`` on
    these arrays (``Plan.compiled_chunk`` builds it once per call of the
    method's driver).  ``spec``: ``(ADAPTIVE, A, (norm, e5, e3, ctrl,
    max_reject), s, None, drift)``; ``work``: ``(y0, y, y1, k, est)``."""
    _, A, est_spec, s, _, _ = spec
    norm, e5, e3, ctrl, max_reject = est_spec
    y0, y, y1, k, est = work
    hbuf = np.zeros(1, y0.dtype)

    def run(t, t_end, h, rtol, atol, max_acc):
        return adaptive_chunk(par, scene, xs, vs, f, y0, y, y1, k, A, s, hbuf, norm, e5, e3,
                              est, ctrl, max_reject, float(t), float(t_end), float(h),
                              float(rtol), float(atol), int(max_acc))
    return run
