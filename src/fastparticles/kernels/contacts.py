"""Plane contacts under the adaptive method (rk45): event location inside a
step (``contact_cut``) and the collision at the impact (``contact_apply``).

The state of a step is interpolated by the cubic Hermite polynomial of its
end values and slopes, exact for motion under constant acceleration; the
arithmetic is float64 except where ``collide_one`` acts on the state, which
it does in the state's dtype.
"""

import math

import numpy as np

from .._jit import jit
from ._lanes import collide_one, dot3, norm3, plane, plane_distance
from .collisions import corner


@jit
def _hermite(d0, s0, d1, s1, th):
    """The cubic Hermite interpolant on [0, 1] of a signed distance with end
    values d0, d1 and end slopes s0, s1 (per unit fraction of the step):
    exact for motion under constant acceleration."""
    t2 = th * th
    t3 = t2 * th
    return (d0 * (2 * t3 - 3 * t2 + 1) + s0 * (t3 - 2 * t2 + th)
            + d1 * (3 * t2 - 2 * t3) + s1 * (t3 - t2))


# The velocity at the impact is interpolated linearly between the step's end
# velocities (the slope of the cubic under constant acceleration, exactly),
# not as the cubic's slope: that divides position differences by h and lost
# up to eps |x| / h of the speed, which added energy in wedges.


@jit
def _contact_scales(a, b, nx, ny, nz, px, py, pz, h, rtol, atol):
    """A particle against a plane over a step of ``h`` [s] from ``a`` to
    ``b``, each (x, y, z, vx, vy, vz) in float64:
    (tol, d0, vn0, d1, vn1, v_rest, resting).

    ``tol = atol + rtol max|x|`` [m] is the position tolerance of the error
    norm; ``v_rest = sqrt(2 an tol)`` [m/s], with ``an`` the particle's
    acceleration into the plane over the step, is the normal speed whose
    bounce would rise less than ``tol`` (independent of the step size);
    ``resting``: in contact at the step's start (``d0 <= tol``) with
    ``|vn0| <= v_rest``."""
    m = 0.0
    for c in range(3):
        m = max(m, abs(a[c]), abs(b[c]))
    tol = atol + rtol * m
    d0 = plane_distance(a[0], a[1], a[2], px, py, pz, nx, ny, nz)
    d1 = plane_distance(b[0], b[1], b[2], px, py, pz, nx, ny, nz)
    vn0 = dot3(nx, ny, nz, a[3], a[4], a[5])
    vn1 = dot3(nx, ny, nz, b[3], b[4], b[5])
    an = (vn1 - vn0) / h
    v_rest = math.sqrt(2.0 * max(0.0, -an) * tol)
    resting = d0 <= tol and abs(vn0) <= v_rest
    return tol, d0, vn0, d1, vn1, v_rest, resting


@jit
def _load(y, i, out):
    for r in range(6):
        out[r] = np.float64(y[r, i])


@jit
def _crossing(d0, s0, d1, s1):
    """The first fraction of the step at which the Hermite cubic of the
    signed distance goes from >= 0 to < 0 (0 when it is behind the plane
    all along), by a scan of 32 points and bisection."""
    lo = 0.0
    hi = -1.0
    k = 32
    prev = max(d0, 0.0)
    for j in range(1, k + 1):
        th = j / k
        val = _hermite(d0, s0, d1, s1, th)
        if prev >= 0 and val < 0:
            lo = (j - 1) / k
            hi = th
            break
        prev = val
    if hi < 0:
        return 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _hermite(d0, s0, d1, s1, mid) >= 0:
            lo = mid
        else:
            hi = mid
    return hi


@jit
def _accel_change(a0, a1, i):
    """|a1 - a0| [m/s^2] of particle i over the step: how far its
    acceleration is from constant (0 under gravity alone)."""
    q = 0.0
    for c in range(3):
        d = np.float64(a1[c, i]) - np.float64(a0[c, i])
        q += d * d
    return math.sqrt(q)


@jit
def _plane64(pp, pn, p):
    """Plane p's point and normal in float64."""
    return (np.float64(pp[p, 0]), np.float64(pp[p, 1]), np.float64(pp[p, 2]),
            np.float64(pn[p, 0]), np.float64(pn[p, 1]), np.float64(pn[p, 2]))


@jit
def _impact_state(a, b, h, th, xc):
    """The state (x, v) at fraction th of the step from a to b (each 6
    values): the cubic Hermite interpolant for x, linear for v, into ``xc``."""
    for c in range(3):
        xc[c] = _hermite(a[c], a[3 + c] * h, b[c], b[3 + c] * h, th)
        xc[3 + c] = a[3 + c] + th * (b[3 + c] - a[3 + c])


@jit
def _one_impact(a, b, pp, pn, kr, mu, p, th, h, v_rest, tol):
    """Whether the impact on plane p at fraction th of the step is the
    particle's only one in it: after the impact (as ``contact_apply`` does
    it, in float64) the rest of the step ends in front of every plane, or
    at rest on plane p."""
    xc = np.empty(6)
    _impact_state(a, b, h, th, xc)
    px, py, pz, nx, ny, nz = _plane64(pp, pn, p)
    x, y, z, vx, vy, vz = collide_one(
        xc[0], xc[1], xc[2], xc[3], xc[4], xc[5], px, py, pz, nx, ny, nz,
        np.float64(kr[p]), np.float64(mu[p]), v_rest, 0.0)
    rested = dot3(nx, ny, nz, vx, vy, vz) <= 0
    rest = (1.0 - th) * h
    x = x + vx * rest + 0.5 * (b[3] - a[3]) / h * rest * rest
    y = y + vy * rest + 0.5 * (b[4] - a[4]) / h * rest * rest
    z = z + vz * rest + 0.5 * (b[5] - a[5]) / h * rest * rest
    for q in range(pp.shape[0]):
        if q == p and rested:
            continue
        qx, qy, qz, mx, my, mz = _plane64(pp, pn, q)
        if plane_distance(x, y, z, qx, qy, qz, mx, my, mz) < -tol:
            return False
    return True


@jit
def contact_cut(y0, y1, a0, a1, inv_mass, planes, h, rtol, atol):
    """The step [s] to retry an rk45 step with so that its contact events
    stay within the tolerance, or ``inf`` when the step of ``h`` [s] from
    ``y0`` to ``y1`` (both (6, N): x rows then v rows) may stand.

    ``a0``, ``a1`` (3, N): accelerations at the step's start and end.  An
    impact (a particle that was not resting crosses a plane) is resolved
    inside the step by ``contact_apply``, exactly under constant
    acceleration; when the particle would hit a plane again in the same
    step (``_one_impact``), or the acceleration changes over the step so much that
    the rest of the step after the impact, ``dt``, would be off by more
    than the tolerance (``|a1 - a0| dt^2 / 2`` against ``tol`` or
    ``|a1 - a0| dt`` against the velocity tolerance), the step is cut to
    the impact (the first root of the cubic Hermite interpolant of the
    signed distance) plus the time to penetrate ``tol / 2``.  A resting
    particle with friction that stops within the step while the missed stop
    would move it by more than ``tol`` (``vt0 (h - t_stop) / 2``): the step
    is cut to the stop time plus ``tol / vt0``.  ``tol``, resting:
    ``_contact_scales``.  ``planes``: the record ``(pp, pn, kr, mu)`` built
    once by the Plan (as for ``collisions.planes``).
    """
    pp, pn, kr, mu = planes  # the record unpacked before the loop (free)
    best = np.inf
    a = np.empty(6)
    b = np.empty(6)
    for i in range(y0.shape[1]):
        if inv_mass[i] == 0:
            continue
        _load(y0, i, a)
        _load(y1, i, b)
        for p in range(pp.shape[0]):
            px, py, pz, nx, ny, nz = _plane64(pp, pn, p)
            tol, d0, vn0, d1, vn1, v_rest, resting = _contact_scales(
                a, b, nx, ny, nz, px, py, pz, h, rtol, atol)
            if not resting:
                if not d1 < 0:
                    continue
                th = _crossing(d0, vn0 * h, d1, vn1 * h)
                rest = (1.0 - th) * h
                da = _accel_change(a0, a1, i)
                vm = 0.0
                for c in range(3, 6):
                    vm = max(vm, abs(a[c]), abs(b[c]))
                if (da * rest * rest <= tol and da * rest <= atol + rtol * vm
                        and _one_impact(a, b, pp, pn, kr, mu, p, th, h, v_rest, tol)):
                    continue  # contact_apply resolves it within the tolerance
                if th == 0.0:
                    vc = abs(vn0)
                else:
                    vc = abs(vn0 + th * (vn1 - vn0))
                cut = th * h + (0.5 * tol / vc if vc > 0 else np.inf)
                if cut < best:
                    best = cut
            elif mu[p] > 0:
                tx = a[3] - vn0 * nx
                ty = a[4] - vn0 * ny
                tz = a[5] - vn0 * nz
                vt0 = norm3(tx, ty, tz)
                tx = b[3] - vn1 * nx
                ty = b[4] - vn1 * ny
                tz = b[5] - vn1 * nz
                vt1 = norm3(tx, ty, tz)
                decel = np.float64(mu[p]) * max(0.0, -vn1)  # friction's cut over the step
                if not (vt0 > 0 and decel > vt1):
                    continue
                th = min(1.0, vt0 / (vt0 - vt1 + decel))
                if 0.5 * vt0 * h * (1.0 - th) <= tol:
                    continue
                cut = th * h + tol / vt0
                if cut < best:
                    best = cut
    return best


@jit
def contact_apply(y0, xs, vs, inv_mass, planes, h, rtol, atol, buf):
    """Collide every free particle with every plane, in order, after an
    accepted rk45 step of ``h`` [s] from ``y0`` ((6, N)) to ``xs, vs``.

    A particle resting at the step's start (``_contact_scales``) stays in
    resting contact: its normal velocity goes to 0 and friction acts with
    the impulse the plane gave over the step, drift ``h / 2`` as for the
    fixed-step Runge-Kutta methods.  Any other particle that ends behind a
    plane hit it within the step: the state at the impact is the cubic
    Hermite interpolant of the step at its first root, the collision acts
    there (it bounces unless its normal speed is below the step-independent
    ``v_rest``; no drift), and the rest of the step follows with the step's
    mean acceleration (exact under constant acceleration; ``contact_cut``
    keeps the steps where that is off by more than the tolerance short);
    should that end behind the plane, it rests there.
    ``buf``: a work array of 8 values in the state's dtype (for the casts,
    so that float32 stays float32 in ``collide_one``).  ``planes``: the
    record ``(pp, pn, kr, mu)``, as for :func:`contact_cut`."""
    pp, pn, kr, mu = planes
    a = np.empty(6)
    b = np.empty(6)
    xc = np.empty(6)
    for i in range(xs.shape[1]):
        if inv_mass[i] == 0:
            continue
        _load(y0, i, a)
        hit = False
        for p in range(pp.shape[0]):
            for c in range(3):
                b[c] = np.float64(xs[c, i])
                b[3 + c] = np.float64(vs[c, i])
            px, py, pz, nx, ny, nz = _plane64(pp, pn, p)
            qx, qy, qz, mx, my, mz = plane(pp, pn, p)  # in the state's dtype
            tol, d0, vn0, d1, vn1, v_rest, resting = _contact_scales(
                a, b, nx, ny, nz, px, py, pz, h, rtol, atol)
            if resting or not d1 <= 0 or hit:
                # After an impact at another plane in this step the end state
                # is no longer the ODE's (its interpolant gained energy in
                # wedges): a plain collision, which never adds speed.
                buf[0] = np.inf if resting else v_rest
                buf[1] = 0.5 * h if resting else 0.0
                x, y, z, vx, vy, vz = collide_one(
                    xs[0, i], xs[1, i], xs[2, i], vs[0, i], vs[1, i], vs[2, i],
                    qx, qy, qz, mx, my, mz, kr[p], mu[p], buf[0], buf[1])
            else:
                th = _crossing(d0, vn0 * h, d1, vn1 * h)
                _impact_state(a, b, h, th, xc)
                buf[0] = v_rest
                buf[1] = 0.0
                for c in range(6):
                    buf[2 + c] = xc[c]  # the impact state, cast to the state's dtype
                x, y, z, vx, vy, vz = collide_one(
                    buf[2], buf[3], buf[4], buf[5], buf[6], buf[7],
                    qx, qy, qz, mx, my, mz, kr[p], mu[p], buf[0], buf[1])
                rest = (1.0 - th) * h
                ax = (b[3] - a[3]) / h
                ay = (b[4] - a[4]) / h
                az = (b[5] - a[5]) / h
                x = x + vx * rest + 0.5 * ax * rest * rest
                y = y + vy * rest + 0.5 * ay * rest * rest
                z = z + vz * rest + 0.5 * az * rest * rest
                vx = vx + ax * rest
                vy = vy + ay * rest
                vz = vz + az * rest
                buf[0] = np.inf
                buf[1] = 0.5 * rest
                hit = True
                x, y, z, vx, vy, vz = collide_one(
                    x, y, z, vx, vy, vz,
                    qx, qy, qz, mx, my, mz, kr[p], mu[p], buf[0], buf[1])
            xs[0, i] = x
            xs[1, i] = y
            xs[2, i] = z
            vs[0, i] = vx
            vs[1, i] = vy
            vs[2, i] = vz
        if pp.shape[0] > 1:
            # Where planes meet (wedges, box corners), the in-order pass can
            # leave a particle behind an earlier plane: the same projection
            # as every other path (collisions.corner).
            corner(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], i, pp, pn)
