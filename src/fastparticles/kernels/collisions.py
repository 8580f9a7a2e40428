"""Point-plane collision detection and response."""

import math

from .._jit import jit, prange, twin


@jit
def collide_one(x, y, z, vx, vy, vz, px, py, pz, nx, ny, nz, kr, mu, v_rest, drift):
    """One particle against one plane; returns the new (x, y, z, vx, vy, vz).

    Contact when ``d = N.(x - P) <= 0``; a particle below the plane is put
    back on it.  When also ``vn = N.v < 0`` the normal velocity becomes
    ``-kr vn`` (or 0 when ``|vn| < v_rest``, resting contact, so a particle at
    rest does not buzz) and Coulomb friction shortens the tangential velocity
    by ``mu`` times the normal impulse, never reversing it.  No float
    literals enter the arithmetic, so float32 stays float32.

    ``drift`` [s] is how much of this step's velocity change the method has
    already put into the position (0 for forward Euler, ``dt`` for
    symplectic and implicit Euler, ``dt/2`` for Verlet and the Runge-Kutta
    methods): the tangential velocity that friction takes away is taken out
    of the position too, ``x += drift (vt' - vt)``, so a particle held by
    friction on a slope does not creep down it.
    """
    d = nx * (x - px) + ny * (y - py) + nz * (z - pz)
    if d > 0:
        return x, y, z, vx, vy, vz
    if d < 0:
        x = x - d * nx
        y = y - d * ny
        z = z - d * nz
    vn = nx * vx + ny * vy + nz * vz
    if vn < 0:
        tx = vx - vn * nx
        ty = vy - vn * ny
        tz = vz - vn * nz
        if -vn < v_rest:
            vn_new = vn - vn
            impulse = -vn
        else:
            vn_new = -kr * vn
            impulse = vn_new - vn
        if mu > 0:
            # math.sqrt is the llvm.sqrt intrinsic: vectorisable (``** 0.5`` is a
            # libm pow call that blocks vectorisation of the fused kernels).
            vt = math.sqrt(tx * tx + ty * ty + tz * tz)
            cut = mu * impulse
            if cut >= vt:
                s = vt - vt
            else:
                s = (vt - cut) / vt
            ux = tx * s
            uy = ty * s
            uz = tz * s
            x = x + drift * (ux - tx)
            y = y + drift * (uy - ty)
            z = z + drift * (uz - tz)
            tx = ux
            ty = uy
            tz = uz
        vx = tx + vn_new * nx
        vy = ty + vn_new * ny
        vz = tz + vn_new * nz
    return x, y, z, vx, vy, vz


@jit
def collide_all(x, y, z, vx, vy, vz, pp, pn, kr, mu, v_rest, drift):
    """One particle against every plane, in order."""
    for p in range(pp.shape[0]):
        x, y, z, vx, vy, vz = collide_one(x, y, z, vx, vy, vz,
                                          pp[p, 0], pp[p, 1], pp[p, 2],
                                          pn[p, 0], pn[p, 1], pn[p, 2],
                                          kr[p], mu[p], v_rest, drift)
    return x, y, z, vx, vy, vz


#: Slack of the corner test, in units of the dtype's epsilon times the
#: magnitudes involved: a single projection leaves ``d`` a few ulps below 0.
_SLACK = 16.0


@jit
def _eps(X):
    # The dtype's epsilon without a float literal in the dtype's arithmetic
    # (the corner code computes in float64 and stores back in the dtype).
    return 2.220446049250313e-16 if X.itemsize == 8 else 1.1920928955078125e-07


@jit
def _feasible(yx, yy, yz, pp, pn, homog, ax, ay, az, tol_a, eps):
    """Whether y satisfies every constraint of the set: all planes
    ``N.(y - P) >= 0`` (``homog`` False), or, for velocities (``homog``
    True), ``N.y >= 0`` for the planes the point ``a`` touches (within
    ``tol_a``); each within rounding."""
    ym = abs(yx) + abs(yy) + abs(yz)
    for j in range(pp.shape[0]):
        nx = float(pn[j, 0])
        ny = float(pn[j, 1])
        nz = float(pn[j, 2])
        if homog:
            da = (nx * (ax - float(pp[j, 0])) + ny * (ay - float(pp[j, 1]))
                  + nz * (az - float(pp[j, 2])))
            if da > tol_a:
                continue
            if nx * yx + ny * yy + nz * yz < -_SLACK * eps * ym:
                return False
        else:
            px = float(pp[j, 0])
            py = float(pp[j, 1])
            pz = float(pp[j, 2])
            tol = _SLACK * eps * (ym + abs(px) + abs(py) + abs(pz))
            if nx * (yx - px) + ny * (yy - py) + nz * (yz - pz) < -tol:
                return False
    return True


@jit
def _in_set(j, pp, pn, homog, ax, ay, az, tol_a):
    if not homog:
        return True
    da = (float(pn[j, 0]) * (ax - float(pp[j, 0])) + float(pn[j, 1]) * (ay - float(pp[j, 1]))
          + float(pn[j, 2]) * (az - float(pp[j, 2])))
    return da <= tol_a


@jit
def _rhs(j, pp, pn, homog):
    if homog:
        return 0.0
    return (float(pn[j, 0]) * float(pp[j, 0]) + float(pn[j, 1]) * float(pp[j, 1])
            + float(pn[j, 2]) * float(pp[j, 2]))


@jit
def _nearest(qx, qy, qz, pp, pn, homog, ax, ay, az, tol_a, eps):
    """The point of the set (see ``_feasible``) nearest to q, in float64:
    the exact Euclidean projection onto an intersection of half-spaces.

    The projection lies on the intersection of the boundaries of some subset
    of at most 3 constraints with independent normals (the KKT conditions),
    so the nearest feasible one of the projections onto every such subset's
    plane, line or point is it.  O(P^3) candidates for P planes, a bounded
    amount of work; this runs only for particles in corners.  Returns
    ``(found, yx, yy, yz)``; ``found`` is False when no candidate is
    feasible (an empty allowed region)."""
    P = pp.shape[0]
    best = math.inf
    bx = qx
    by = qy
    bz = qz
    if homog and _feasible(qx, qy, qz, pp, pn, homog, ax, ay, az, tol_a, eps):
        return True, qx, qy, qz
    for a in range(P):
        if not _in_set(a, pp, pn, homog, ax, ay, az, tol_a):
            continue
        ax_ = float(pn[a, 0])
        ay_ = float(pn[a, 1])
        az_ = float(pn[a, 2])
        ba = _rhs(a, pp, pn, homog)
        ra = ax_ * qx + ay_ * qy + az_ * qz - ba
        yx = qx - ra * ax_
        yy = qy - ra * ay_
        yz = qz - ra * az_
        dist = (yx - qx) ** 2 + (yy - qy) ** 2 + (yz - qz) ** 2
        if dist < best and _feasible(yx, yy, yz, pp, pn, homog, ax, ay, az, tol_a, eps):
            best, bx, by, bz = dist, yx, yy, yz
        for b in range(a + 1, P):
            if not _in_set(b, pp, pn, homog, ax, ay, az, tol_a):
                continue
            bx_ = float(pn[b, 0])
            by_ = float(pn[b, 1])
            bz_ = float(pn[b, 2])
            bb = _rhs(b, pp, pn, homog)
            rb = bx_ * qx + by_ * qy + bz_ * qz - bb
            c = ax_ * bx_ + ay_ * by_ + az_ * bz_
            det = 1.0 - c * c
            if det > 1e-10:  # else (anti)parallel: no line
                la = (ra - c * rb) / det
                lb = (rb - c * ra) / det
                yx = qx - la * ax_ - lb * bx_
                yy = qy - la * ay_ - lb * by_
                yz = qz - la * az_ - lb * bz_
                dist = (yx - qx) ** 2 + (yy - qy) ** 2 + (yz - qz) ** 2
                if dist < best and _feasible(yx, yy, yz, pp, pn, homog, ax, ay, az, tol_a,
                                             eps):
                    best, bx, by, bz = dist, yx, yy, yz
            for e in range(b + 1, P):
                if not _in_set(e, pp, pn, homog, ax, ay, az, tol_a):
                    continue
                ex_ = float(pn[e, 0])
                ey_ = float(pn[e, 1])
                ez_ = float(pn[e, 2])
                be = _rhs(e, pp, pn, homog)
                # The corner point: Cramer's rule with the normals as rows.
                cx = by_ * ez_ - bz_ * ey_  # nb x ne
                cy = bz_ * ex_ - bx_ * ez_
                cz = bx_ * ey_ - by_ * ex_
                det3 = ax_ * cx + ay_ * cy + az_ * cz
                if abs(det3) <= 1e-9:
                    continue
                dx = ey_ * az_ - ez_ * ay_  # ne x na
                dy = ez_ * ax_ - ex_ * az_
                dz = ex_ * ay_ - ey_ * ax_
                fx = ay_ * bz_ - az_ * by_  # na x nb
                fy = az_ * bx_ - ax_ * bz_
                fz = ax_ * by_ - ay_ * bx_
                yx = (ba * cx + bb * dx + be * fx) / det3
                yy = (ba * cy + bb * dy + be * fy) / det3
                yz = (ba * cz + bb * dz + be * fz) / det3
                dist = (yx - qx) ** 2 + (yy - qy) ** 2 + (yz - qz) ** 2
                if dist < best and _feasible(yx, yy, yz, pp, pn, homog, ax, ay, az, tol_a,
                                             eps):
                    best, bx, by, bz = dist, yx, yy, yz
    return best < math.inf, bx, by, bz


@jit
def corner(X, Y, Z, VX, VY, VZ, i, pp, pn):
    """Particle i after the planes were applied in order (``collide_all``):
    when it is still behind some plane (two or more planes meet, as in a
    wedge or a box's corner, and one plane's correction pushed it through
    another), put it on the allowed side of all of them, in place.

    The position becomes the nearest point of the allowed region (the exact
    projection onto the intersection of the half-spaces, ``_nearest``); then
    the velocity loses its inward normal component for every plane the new
    position touches (the projection onto the cone ``N.v >= 0`` of those
    planes, which never adds speed: no energy is gained).  Restitution and
    friction were applied by ``collide_one`` as each plane was met; a plane
    the in-order pass could not satisfy gets a perfectly inelastic response.

    A particle that is on the allowed side of every plane within rounding is
    not touched, so a particle that meets one plane at a time keeps the
    in-order result bit for bit.  When the allowed region is empty (say two
    planes facing apart that do not overlap) the particle is left where the
    in-order pass put it: finite, on the last plane's side.  NaN is left
    alone (the guard reports it).
    """
    eps = _eps(X)
    qx = float(X[i])
    qy = float(Y[i])
    qz = float(Z[i])
    qm = abs(qx) + abs(qy) + abs(qz)
    behind = False
    pm = 0.0
    for j in range(pp.shape[0]):
        px = float(pp[j, 0])
        py = float(pp[j, 1])
        pz = float(pp[j, 2])
        pm = max(pm, abs(px) + abs(py) + abs(pz))
        d = float(pn[j, 0]) * (qx - px) + float(pn[j, 1]) * (qy - py) + float(pn[j, 2]) * (qz - pz)
        behind |= d < -_SLACK * eps * (qm + abs(px) + abs(py) + abs(pz))
    if not behind:
        return
    found, yx, yy, yz = _nearest(qx, qy, qz, pp, pn, False, qx, qy, qz, 0.0, eps)
    if not found:
        return
    X[i] = yx
    Y[i] = yy
    Z[i] = yz
    # The planes touched: those the (stored) new position is on, within rounding.
    ax = float(X[i])
    ay = float(Y[i])
    az = float(Z[i])
    tol_a = 4.0 * _SLACK * eps * (abs(ax) + abs(ay) + abs(az) + qm + pm)
    found, ux, uy, uz = _nearest(float(VX[i]), float(VY[i]), float(VZ[i]), pp, pn, True,
                                 ax, ay, az, tol_a, eps)
    if found:
        VX[i] = ux
        VY[i] = uy
        VZ[i] = uz


@twin
def planes(xs, vs, inv_mass, pp, pn, kr, mu, v_rest, drift):
    """Collide every free particle with every plane, in place.

    pp, pn (P, 3): plane points [m] and unit normals; kr, mu (P,);
    v_rest [m/s]: normal speeds below it end in resting contact;
    drift [s]: see ``collide_one``.
    Pinned particles (inv_mass = 0) are left alone.  With two or more
    planes, a particle the in-order pass leaves behind one of them is put
    on the allowed side of all (``corner``).
    """
    X = xs[0]
    Y = xs[1]
    Z = xs[2]
    VX = vs[0]
    VY = vs[1]
    VZ = vs[2]
    for i in prange(xs.shape[1]):
        if inv_mass[i] == 0:
            continue
        x, y, z, vx, vy, vz = collide_all(X[i], Y[i], Z[i], VX[i], VY[i], VZ[i],
                                          pp, pn, kr, mu, v_rest, drift)
        X[i] = x
        Y[i] = y
        Z[i] = z
        VX[i] = vx
        VY[i] = vy
        VZ[i] = vz
        if pp.shape[0] > 1:
            corner(X, Y, Z, VX, VY, VZ, i, pp, pn)
