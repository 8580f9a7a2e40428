"""Point-plane collision detection and response."""

from .._jit import jit, prange, twin
# collide_one, the response to one plane, is one of the shared lanes; it is
# named here too, as collisions.collide_one.
from ._lanes import collide_one, corner_test, corner_tolerances, dist2, dot3, plane
from ._lanes import plane_distance, put_lane


@jit
def collide_all(x, y, z, vx, vy, vz, pp, pn, kr, mu, v_rest, drift):
    """One particle against every plane, in order."""
    for p in range(pp.shape[0]):
        px, py, pz, nx, ny, nz = plane(pp, pn, p)
        x, y, z, vx, vy, vz = collide_one(x, y, z, vx, vy, vz, px, py, pz, nx, ny, nz,
                                          kr[p], mu[p], v_rest, drift)
    return x, y, z, vx, vy, vz


@jit
def _feasible(yx, yy, yz, pp, pn, homog, ax, ay, az, tol_a, slack, qm):
    """Whether y satisfies every constraint of the set: all planes
    ``N.(y - P) >= 0`` (``homog`` False), or, for velocities (``homog``
    True), ``N.y >= 0`` for the planes the point ``a`` touches (within
    ``tol_a``); each within ``slack`` (a few ulps) of the magnitudes."""
    ym = abs(yx) + abs(yy) + abs(yz)
    for j in range(pp.shape[0]):
        nx = pn[j, 0]
        ny = pn[j, 1]
        nz = pn[j, 2]
        if homog:
            if not _in_set(j, pp, pn, homog, ax, ay, az, tol_a):
                continue
            # Relative to |q| too: a velocity projected to (about) 0 keeps
            # rounding errors of the size of |q| eps, not of |y| eps.
            if dot3(nx, ny, nz, yx, yy, yz) < -slack * (ym + qm):
                return False
        else:
            px = pp[j, 0]
            py = pp[j, 1]
            pz = pp[j, 2]
            tol = slack * (ym + abs(px) + abs(py) + abs(pz))
            if plane_distance(yx, yy, yz, px, py, pz, nx, ny, nz) < -tol:
                return False
    return True


@jit
def _in_set(j, pp, pn, homog, ax, ay, az, tol_a):
    """Whether constraint j belongs to the set (see ``_feasible``)."""
    if not homog:
        return True
    px, py, pz, nx, ny, nz = plane(pp, pn, j)
    return plane_distance(ax, ay, az, px, py, pz, nx, ny, nz) <= tol_a


@jit
def _rhs(j, pp, pn, homog, zero):
    """Constraint j as ``N.y >= rhs``."""
    if homog:
        return zero
    return dot3(pn[j, 0], pn[j, 1], pn[j, 2], pp[j, 0], pp[j, 1], pp[j, 2])


@jit
def _proj1(qx, qy, qz, ax, ay, az, ba):
    """q projected onto the plane ``a.y = ba``."""
    ra = dot3(ax, ay, az, qx, qy, qz) - ba
    return qx - ra * ax, qy - ra * ay, qz - ra * az


@jit
def _cross(ax, ay, az, bx, by, bz):
    """a x b."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@jit
def _on1(qx, qy, qz, ax, ay, az, ba):
    """q projected onto the plane ``a.y = ba`` (unit a) as
    ``ba a + a x (q x a)``: the part along the plane is a cross product,
    whose dot with a is rounding of its own size, so the result is on the
    plane within a few ulps of itself (``q - (a.q - ba) a`` leaves eps |q|,
    which is not small against a result near 0)."""
    ux, uy, uz = _cross(qx, qy, qz, ax, ay, az)
    wx, wy, wz = _cross(ax, ay, az, ux, uy, uz)
    return ba * ax + wx, ba * ay + wy, ba * az + wz


@jit
def _on2(qx, qy, qz, ax, ay, az, ba, bx, by, bz, bb, det):
    """q projected onto the line ``a.y = ba, b.y = bb`` (unit a, b;
    ``det = 1 - (a.b)^2 > 0``) as the line's point nearest the origin (from
    the right-hand sides alone) plus q's part along the direction ``a x b``:
    on both planes within a few ulps of the result itself, even where the
    result is near 0 (an edge through the origin)."""
    c = ax * bx + ay * by + az * bz
    la = (ba - c * bb) / det
    lb = (bb - c * ba) / det
    dx, dy, dz = _cross(ax, ay, az, bx, by, bz)
    t = (dx * qx + dy * qy + dz * qz) / (dx * dx + dy * dy + dz * dz)
    return (la * ax + lb * bx + t * dx, la * ay + lb * by + t * dy,
            la * az + lb * bz + t * dz)


@jit
def _on3(ax, ay, az, ba, bx, by, bz, bb, ex, ey, ez, be, det3):
    """The point ``a.y = ba, b.y = bb, e.y = be`` from the right-hand sides
    alone (Cramer's rule, ``det3 = det N != 0``): independent of where the
    particle is, so an apex at the origin comes out as exactly 0."""
    cx, cy, cz = _cross(bx, by, bz, ex, ey, ez)
    dx, dy, dz = _cross(ex, ey, ez, ax, ay, az)
    fx, fy, fz = _cross(ax, ay, az, bx, by, bz)
    return ((ba * cx + bb * dx + be * fx) / det3,
            (ba * cy + bb * dy + be * fy) / det3,
            (ba * cz + bb * dz + be * fz) / det3)


@jit
def _proj2(qx, qy, qz, ax, ay, az, ba, bx, by, bz, bb, det):
    """q projected onto the line ``a.y = ba, b.y = bb`` (unit a, b;
    ``det = 1 - (a.b)^2 > 0``)."""
    c = dot3(ax, ay, az, bx, by, bz)
    ra = dot3(ax, ay, az, qx, qy, qz) - ba
    rb = dot3(bx, by, bz, qx, qy, qz) - bb
    la = (ra - c * rb) / det
    lb = (rb - c * ra) / det
    return qx - la * ax - lb * bx, qy - la * ay - lb * by, qz - la * az - lb * bz


@jit
def _proj3(qx, qy, qz, ax, ay, az, ba, bx, by, bz, bb, ex, ey, ez, be, det3):
    """The point ``a.y = ba, b.y = bb, e.y = be`` as ``q - N^-1 (N q - rhs)``
    (Cramer's rule, the normals as the rows of N, ``det3 = det N != 0``)."""
    ra = dot3(ax, ay, az, qx, qy, qz) - ba
    rb = dot3(bx, by, bz, qx, qy, qz) - bb
    re = dot3(ex, ey, ez, qx, qy, qz) - be
    cx = by * ez - bz * ey  # b x e
    cy = bz * ex - bx * ez
    cz = bx * ey - by * ex
    dx = ey * az - ez * ay  # e x a
    dy = ez * ax - ex * az
    dz = ex * ay - ey * ax
    fx = ay * bz - az * by  # a x b
    fy = az * bx - ax * bz
    fz = ax * by - ay * bx
    return (qx - (ra * cx + rb * dx + re * fx) / det3,
            qy - (ra * cy + rb * dy + re * fy) / det3,
            qz - (ra * cz + rb * dz + re * fz) / det3)


@jit
def _better(found, best, bx, by, bz, yx, yy, yz, qx, qy, qz, pp, pn, homog, ax, ay, az, tol_a,
            slack, qm):
    """The candidate y of ``_nearest`` when it is feasible and nearer to q
    than the best so far (``found, best, b``), else the best so far:
    ``(found, best, bx, by, bz)``."""
    dist = dist2(yx, yy, yz, qx, qy, qz)
    if ((not found or dist < best)
            and _feasible(yx, yy, yz, pp, pn, homog, ax, ay, az, tol_a, slack, qm)):
        return True, dist, yx, yy, yz
    return found, best, bx, by, bz


@jit
def _nearest(qx, qy, qz, pp, pn, homog, ax, ay, az, tol_a, slack):
    """The point of the set (see ``_feasible``) nearest to q: the exact
    Euclidean projection onto an intersection of half-spaces.

    The projection lies on the intersection of the boundaries of some subset
    of at most 3 constraints with independent normals (the KKT conditions),
    so it is the nearest feasible one of the projections onto every such
    subset's plane, line or point.  Each projection is first built from the
    subset's right-hand sides and cross products (``_on1``, ``_on2``,
    ``_on3``), which leaves rounding errors of the size of the result and
    the plane points, not of q (``q - correction`` leaves eps |q|, which
    is never within a few ulps of a result near 0, such as an apex or an
    edge through the origin); then refined once from that result by the
    ``q - correction`` form (``_proj1``, ``_proj2``, ``_proj3``), which takes
    the conditioning's share of the error in an acute corner down to a few
    ulps of the result.  O(P^3) candidates for P planes: bounded work, and only
    for particles in corners.  Arithmetic in the dtype (no float literals).
    Returns ``(found, yx, yy, yz)``; ``found`` is False when no candidate
    is feasible (an empty allowed region)."""
    P = pp.shape[0]
    zero = slack - slack
    one = slack / slack
    qm = abs(qx) + abs(qy) + abs(qz)
    if homog and _feasible(qx, qy, qz, pp, pn, homog, ax, ay, az, tol_a, slack, zero):
        return True, qx, qy, qz
    found = False
    best = zero
    bx = qx
    by = qy
    bz = qz
    for a in range(P):
        if not _in_set(a, pp, pn, homog, ax, ay, az, tol_a):
            continue
        ax_, ay_, az_ = pn[a, 0], pn[a, 1], pn[a, 2]
        ba = _rhs(a, pp, pn, homog, zero)
        yx, yy, yz = _on1(qx, qy, qz, ax_, ay_, az_, ba)
        yx, yy, yz = _proj1(yx, yy, yz, ax_, ay_, az_, ba)
        found, best, bx, by, bz = _better(found, best, bx, by, bz, yx, yy, yz, qx, qy, qz,
                                          pp, pn, homog, ax, ay, az, tol_a, slack, qm)
        for b in range(a + 1, P):
            if not _in_set(b, pp, pn, homog, ax, ay, az, tol_a):
                continue
            bx_, by_, bz_ = pn[b, 0], pn[b, 1], pn[b, 2]
            bb = _rhs(b, pp, pn, homog, zero)
            c = dot3(ax_, ay_, az_, bx_, by_, bz_)
            det = one - c * c
            if det > slack:  # else (anti)parallel: no line
                yx, yy, yz = _on2(qx, qy, qz, ax_, ay_, az_, ba, bx_, by_, bz_, bb, det)
                yx, yy, yz = _proj2(yx, yy, yz, ax_, ay_, az_, ba, bx_, by_, bz_, bb, det)
                found, best, bx, by, bz = _better(found, best, bx, by, bz, yx, yy, yz,
                                                  qx, qy, qz, pp, pn, homog, ax, ay, az,
                                                  tol_a, slack, qm)
            for e in range(b + 1, P):
                if not _in_set(e, pp, pn, homog, ax, ay, az, tol_a):
                    continue
                ex_, ey_, ez_ = pn[e, 0], pn[e, 1], pn[e, 2]
                be = _rhs(e, pp, pn, homog, zero)
                det3 = (ax_ * (by_ * ez_ - bz_ * ey_) + ay_ * (bz_ * ex_ - bx_ * ez_)
                        + az_ * (bx_ * ey_ - by_ * ex_))
                if abs(det3) <= slack:
                    continue
                yx, yy, yz = _on3(ax_, ay_, az_, ba, bx_, by_, bz_, bb,
                                  ex_, ey_, ez_, be, det3)
                yx, yy, yz = _proj3(yx, yy, yz, ax_, ay_, az_, ba, bx_, by_, bz_, bb,
                                    ex_, ey_, ez_, be, det3)
                found, best, bx, by, bz = _better(found, best, bx, by, bz, yx, yy, yz,
                                                  qx, qy, qz, pp, pn, homog, ax, ay, az,
                                                  tol_a, slack, qm)
    return found, bx, by, bz


@jit
def corner(X, Y, Z, VX, VY, VZ, i, pp, pn):
    """Particle i after the planes were applied in order (``collide_all``):
    when it is still behind some plane (two or more planes meet, as in a
    wedge or a box's corner, and one plane's correction, or friction's
    position correction, pushed it through another), put it on the allowed
    side of all of them, in place.

    The position becomes the nearest point of the allowed region (the exact
    projection onto the intersection of the half-spaces, ``_nearest``); then
    the velocity loses its inward normal component for every plane the new
    position touches (the projection onto the cone ``N.v >= 0`` of those
    planes, which never adds speed: no energy is gained).  Restitution and
    friction were applied by ``collide_one`` as each plane was met; a plane
    the in-order pass could not satisfy gets a perfectly inelastic response.

    "Behind" means ``N.(x - P) < -16 eps (|x|_1 + |P|_1)`` (eps of the
    dtype); a particle on two or more planes (within 64 eps of the same
    scale) whose velocity goes into one of them (``N.v < -16 eps |v|_1``)
    gets the velocity part alone.  Any other particle is not touched, so a
    particle that meets one plane at a time keeps the in-order result bit
    for bit.  When the allowed region is empty (say two
    planes facing apart that do not overlap) the particle is left where the
    in-order pass put it: finite, on the last plane's side.  NaN is left
    alone (the guard reports it).  Arithmetic in the dtype.
    """
    eps, four, slack = corner_tolerances(X)
    qx = X[i]
    qy = Y[i]
    qz = Z[i]
    qm = abs(qx) + abs(qy) + abs(qz)
    ux = VX[i]
    uy = VY[i]
    uz = VZ[i]
    um = abs(ux) + abs(uy) + abs(uz)
    behind = False
    inward = False
    touching = 0
    pm = eps - eps
    for j in range(pp.shape[0]):
        px, py, pz, nx, ny, nz = plane(pp, pn, j)
        pj = abs(px) + abs(py) + abs(pz)
        pm = max(pm, pj)
        # The same tests as kernels.fused._behind (one spelling: _lanes).
        b, touch, inw = corner_test(qx, qy, qz, qm, ux, uy, uz, um, px, py, pz, nx, ny, nz, pj,
                                    four, slack)
        behind |= b
        touching += touch
        inward |= inw
    # Behind a plane; or on two or more planes and moving into one of them
    # (one plane's response sent the velocity into another).
    if not (behind or (touching > 1 and inward)):
        return
    yx = qx
    yy = qy
    yz = qz
    if behind:
        found, yx, yy, yz = _nearest(qx, qy, qz, pp, pn, False, qx, qy, qz, eps - eps, slack)
        if not found:
            return
        X[i] = yx
        Y[i] = yy
        Z[i] = yz
    # The planes touched: those the new position is on, within rounding.
    tol_a = four * slack * (abs(yx) + abs(yy) + abs(yz) + qm + pm)
    found, ux, uy, uz = _nearest(ux, uy, uz, pp, pn, True, yx, yy, yz, tol_a, slack)
    if found:
        VX[i] = ux
        VY[i] = uy
        VZ[i] = uz


@twin
def planes(xs, vs, inv_mass, planes, v_rest, drift):
    """Collide every free particle with every plane, in place.

    planes: the record ``(pp, pn, kr, mu)`` built once by the Plan: pp, pn
    (P, 3) plane points [m] and unit normals; kr, mu (P,); v_rest [m/s]: normal speeds below it end in resting contact;
    drift [s]: see ``collide_one``.
    Pinned particles (inv_mass = 0) are left alone.  With two or more
    planes, a particle the in-order pass leaves behind one of them is put
    on the allowed side of all (``corner``).
    """
    pp, pn, kr, mu = planes  # the record unpacked before the loop (free)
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
        put_lane(X, Y, Z, VX, VY, VZ, i, x, y, z, vx, vy, vz)
        if pp.shape[0] > 1:
            corner(X, Y, Z, VX, VY, VZ, i, pp, pn)


#: Particles per block of :func:`planes_radius` (one scratch copy of the
#: planes per block).
RADIUS_BLOCK = 256


@twin
def planes_radius(xs, vs, inv_mass, radius, planes, v_rest, drift):
    """:func:`planes` for spheres: particle i of radius ``r_i`` meets each
    plane with its surface, i.e. its centre meets the plane moved out by
    ``r_i`` along its normal (``P + r_i N``); the same response otherwise.
    A particle of radius 0 gets exactly the bits of :func:`planes`
    (``P + 0 N = P``).  Each block of particles fills its own copy of the
    moved plane points, so the bits do not depend on the thread count.

    radius: (N,) sphere radii [m]; other arguments as :func:`planes`.
    """
    pp, pn, kr, mu = planes
    X = xs[0]
    Y = xs[1]
    Z = xs[2]
    VX = vs[0]
    VY = vs[1]
    VZ = vs[2]
    n = xs.shape[1]
    P = pp.shape[0]
    for b in prange((n + RADIUS_BLOCK - 1) // RADIUS_BLOCK):
        q = pp.copy()
        for i in range(b * RADIUS_BLOCK, min(n, (b + 1) * RADIUS_BLOCK)):
            if inv_mass[i] == 0:
                continue
            r = radius[i]
            for p in range(P):
                q[p, 0] = pp[p, 0] + r * pn[p, 0]
                q[p, 1] = pp[p, 1] + r * pn[p, 1]
                q[p, 2] = pp[p, 2] + r * pn[p, 2]
            x, y, z, vx, vy, vz = collide_all(X[i], Y[i], Z[i], VX[i], VY[i], VZ[i],
                                              q, pn, kr, mu, v_rest, drift)
            put_lane(X, Y, Z, VX, VY, VZ, i, x, y, z, vx, vy, vz)
            if P > 1:
                corner(X, Y, Z, VX, VY, VZ, i, q, pn)
