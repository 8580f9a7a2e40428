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


@twin
def planes(xs, vs, inv_mass, pp, pn, kr, mu, v_rest, drift):
    """Collide every free particle with every plane, in place.

    pp, pn (P, 3): plane points [m] and unit normals; kr, mu (P,);
    v_rest [m/s]: normal speeds below it end in resting contact;
    drift [s]: see ``collide_one``.
    Pinned particles (inv_mass = 0) are left alone.
    """
    for i in prange(xs.shape[1]):
        if inv_mass[i] == 0:
            continue
        x, y, z, vx, vy, vz = collide_all(xs[0, i], xs[1, i], xs[2, i],
                                          vs[0, i], vs[1, i], vs[2, i],
                                          pp, pn, kr, mu, v_rest, drift)
        xs[0, i] = x
        xs[1, i] = y
        xs[2, i] = z
        vs[0, i] = vx
        vs[1, i] = vy
        vs[2, i] = vz
