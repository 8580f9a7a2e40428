"""Stage combinations for the Runge-Kutta family and velocity Verlet.

The state is one flat array ``y`` (length L); stage derivatives are the rows
of ``k`` (S, L).  Every loop writes only its own index, so the parallel copy
gives the same bits as the serial one; the error norm is a serial sum in a
fixed order.
"""

import numpy as np

from .._jit import jit, prange, twin
# The contacts under the adaptive method are named here too (rk.contact_cut,
# rk.contact_apply): see contacts.py.
from .contacts import contact_apply, contact_cut  # noqa: F401


#: Elements per block of ``combine``: a block of y0, out and the stage rows
#: stays in L1/L2 while the stages are summed.
BLOCK = 2048


@twin
def combine(y0, h, k, coef, nk, out):
    """``out = y0 + h * sum_{j < nk} coef[j] k[j]`` (zero coefficients skipped).

    y0, out (L,); k (S, L); coef (S,) in the state's dtype; h a scalar of it.
    Per element the sum runs over j in order from 0, then ``y0 + h * sum``:
    with one stage and ``coef = [1]`` this is ``y0 + h k0``, the same
    operations (and bits) as ``y0 += h * k0``.  The stage loop is outside
    the element loop so that the element loops vectorise.
    """
    n = y0.shape[0]
    zero = h - h
    blocks = (n + BLOCK - 1) // BLOCK
    for b in prange(blocks):
        lo = b * BLOCK
        hi = min(lo + BLOCK, n)
        o = out[lo:hi]
        # range over the view's length: LLVM then knows i >= 0 and vectorises.
        for i in range(o.shape[0]):
            o[i] = zero
        for j in range(nk):
            c = coef[j]
            if c != 0:
                kj = k[j, lo:hi]
                for i in range(o.shape[0]):
                    o[i] += c * kj[i]
        y = y0[lo:hi]
        for i in range(o.shape[0]):
            o[i] = y[i] + h * o[i]


@jit
def error_norm(y0, y1, k, e, h, rtol, atol, est):
    """Hairer's RMS error norm of the embedded estimate ``h sum_j e_j k_j``:
    ``sqrt(mean((est / (atol + rtol max(|y0|, |y1|)))^2))``, in float64.

    A non-finite estimate gives ``inf`` (the step is rejected).
    ``est``: float64 work array of at least ``min(L, BLOCK)`` values.
    """
    n = y0.shape[0]
    if n == 0:
        return 0.0
    s = 0.0
    # Per block: the estimate with the stage loop outside (vectorised), then
    # the sum of squares in element order, serially (a fixed order).
    for lo in range(0, n, BLOCK):
        m = min(BLOCK, n - lo)
        for i in range(m):
            est[i] = 0.0
        for j in range(k.shape[0]):
            c = np.float64(e[j])
            if c != 0:
                kj = k[j, lo:lo + m]
                for i in range(m):
                    est[i] += c * np.float64(kj[i])
        a = y0[lo:lo + m]
        b = y1[lo:lo + m]
        for i in range(m):
            sc = atol + rtol * max(abs(np.float64(a[i])), abs(np.float64(b[i])))
            q = h * est[i] / sc
            s += q * q
    r = (s / n) ** 0.5
    if not np.isfinite(r):
        return np.inf
    return r


@jit
def rms_scaled(y, y0, rtol, atol):
    """``sqrt(mean((y / (atol + rtol |y0|))^2))`` in float64, for Hairer's
    starting-step heuristic."""
    n = y.shape[0]
    if n == 0:
        return 0.0
    s = 0.0
    for i in range(n):
        q = np.float64(y[i]) / (atol + rtol * abs(np.float64(y0[i])))
        s += q * q
    r = (s / n) ** 0.5
    if np.isfinite(r):
        return r
    # The squares overflowed (|q| above 1e154, e.g. |v| ~ 1e150 against a
    # small x) or some value is not finite: the same norm scaled by its
    # largest term, so that finite input gives a finite norm.
    big = 0.0
    for i in range(n):
        q = abs(np.float64(y[i]) / (atol + rtol * abs(np.float64(y0[i]))))
        if q != q:
            return q  # NaN
        if q > big:
            big = q
    if not np.isfinite(big):
        return big
    s = 0.0
    for i in range(n):
        q = np.float64(y[i]) / (atol + rtol * abs(np.float64(y0[i]))) / big
        s += q * q
    return big * (s / n) ** 0.5


@jit
def _drift(v, x, a, h, half):
    """One component's first half of velocity Verlet: ``(v + h a, v + h/2 a,
    x + h (v + h/2 a))``."""
    vh = v + half * a
    return v + h * a, vh, x + h * vh


@twin
def verlet_drift(xs, vs, a, h, vp):
    """First half of velocity Verlet, in place, for (3, N) arrays:
    ``vp = v + h a`` (forward-Euler predicted velocity, where the new
    acceleration is evaluated), ``v += h/2 a``, ``x += h v``."""
    half = h / 2
    for i in prange(xs.shape[1]):
        for d in range(3):
            vp[d, i], vs[d, i], xs[d, i] = _drift(vs[d, i], xs[d, i], a[d, i], h, half)


@twin
def verlet_kick(vs, a, h):
    """Second half of velocity Verlet: ``v += h/2 a`` for (3, N) arrays."""
    half = h / 2
    for i in prange(vs.shape[1]):
        for d in range(3):
            vs[d, i] = vs[d, i] + half * a[d, i]


@twin
def verlet_drift_to(xs, vs, a, h, x1, vh, vp):
    """First half of velocity Verlet into separate arrays, for (3, N) arrays:
    ``vp = v + h a``, ``vh = v + h/2 a``, ``x1 = x + h vh`` (the operations of
    ``verlet_drift``, so the same bits); ``xs`` and ``vs`` are not written,
    so a force that raises in the second evaluation leaves the state whole."""
    half = h / 2
    for i in prange(xs.shape[1]):
        for d in range(3):
            vp[d, i], vh[d, i], x1[d, i] = _drift(vs[d, i], xs[d, i], a[d, i], h, half)


@twin
def verlet_commit(xs, vs, x1, vh, a, h):
    """Second half of velocity Verlet: ``x = x1``, ``v = vh + h/2 a``."""
    half = h / 2
    for i in prange(vs.shape[1]):
        for d in range(3):
            xs[d, i] = x1[d, i]
            vs[d, i] = vh[d, i] + half * a[d, i]


@jit
def error_norm_53(y0, y1, k, e5, e3, h, rtol, atol, est5, est3):
    """The error norm of Hairer's DOP853 (as scipy's ``DOP853``), in float64:
    with ``sc = atol + rtol max(|y0|, |y1|)``, ``s5 = sum((sum_j e5_j k_j /
    sc)^2)`` and ``s3`` the same of ``e3``, the norm is
    ``|h| s5 / sqrt((s5 + 0.01 s3) L)`` (0 when both sums are 0): the
    fifth-order estimate, scaled down where the third-order one is much
    larger (it is then a poor guide).

    y0, y1 (L,); k (S, L); e5, e3 (S,) float64; ``est5``, ``est3``: float64
    work arrays of at least ``min(L, BLOCK)`` values.  A non-finite norm
    gives ``inf`` (the step is rejected)."""
    n = y0.shape[0]
    if n == 0:
        return 0.0
    s5 = 0.0
    s3 = 0.0
    # As error_norm: per block, the stage loop outside (vectorised), then the
    # sums of squares in element order, serially (a fixed order).
    for lo in range(0, n, BLOCK):
        m = min(BLOCK, n - lo)
        for i in range(m):
            est5[i] = 0.0
            est3[i] = 0.0
        for j in range(k.shape[0]):
            c5 = np.float64(e5[j])
            c3 = np.float64(e3[j])
            if c5 != 0 or c3 != 0:
                kj = k[j, lo:lo + m]
                for i in range(m):
                    q = np.float64(kj[i])
                    est5[i] += c5 * q
                    est3[i] += c3 * q
        a = y0[lo:lo + m]
        b = y1[lo:lo + m]
        for i in range(m):
            sc = atol + rtol * max(abs(np.float64(a[i])), abs(np.float64(b[i])))
            q5 = est5[i] / sc
            q3 = est3[i] / sc
            s5 += q5 * q5
            s3 += q3 * q3
    if s5 == 0 and s3 == 0:
        return 0.0
    r = abs(h) * s5 / ((s5 + 0.01 * s3) * n) ** 0.5
    if not np.isfinite(r):
        return np.inf
    return r
