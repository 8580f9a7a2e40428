"""The physics the kernels share, written once: one particle's ("lane's") terms.

Each helper is a small ``@njit`` function of scalars (or of one row of an
array) that LLVM inlines into its caller's loop, so a loop that vectorised
with the arithmetic written out still vectorises with the call
(``kernels.fused``).  Each helper is the one spelling of its operations:
every kernel that needs them calls it, so the generic kernels
(``forces.gravity``, ``forces.drag``, ``forces.accel``, ``collisions.planes``),
the one-pass derivative, the time-fused and the guarded paths do the same
floating-point operations in the same order, which is what makes their
results agree bit for bit (``tests/test_fused.py``).

Only the order of additions matters for the bits (``a + b == b + a`` and
``a * b == b * a`` exactly in IEEE arithmetic, but ``(a + b) + c`` is not
``a + (b + c)``); every sum here is written left to right as in the
documented formula, and no float literal enters the arithmetic, so float32
stays float32.
"""

import math

import numpy as np

from .._jit import jit


# -- vectors ------------------------------------------------------------------------
@jit
def dot3(ax, ay, az, bx, by, bz):
    """``a . b`` as ``(ax bx + ay by) + az bz``."""
    return ax * bx + ay * by + az * bz


@jit
def norm3(x, y, z):
    """``|(x, y, z)|`` as ``sqrt`` of :func:`dot3` (``math.sqrt`` is the
    llvm.sqrt intrinsic, which vectorises; ``** 0.5`` is a libm ``pow``
    call that does not)."""
    return math.sqrt(dot3(x, y, z, x, y, z))


@jit
def dist2(ax, ay, az, bx, by, bz):
    """``|a - b|^2``."""
    dx = ax - bx
    dy = ay - by
    dz = az - bz
    return dx * dx + dy * dy + dz * dz


@jit
def dot_f64(a, b):
    """``sum float64(a[d, i]) float64(b[d, i])`` of two (3, N) arrays,
    particle-major (i outer, d inner), serially: a fixed order, so the same
    bits for any thread count."""
    s = 0.0
    for i in range(a.shape[1]):
        for d in range(3):
            s += np.float64(a[d, i]) * np.float64(b[d, i])
    return s


@jit
def put_lane(X, Y, Z, VX, VY, VZ, i, x, y, z, vx, vy, vz):
    """Store particle i's position and velocity into the six (N,) rows."""
    X[i] = x
    Y[i] = y
    Z[i] = z
    VX[i] = vx
    VY[i] = vy
    VZ[i] = vz


# -- gravity and drag -----------------------------------------------------------
@jit
def weight(m, gx, gy, gz):
    """Gravity's force ``m g`` [N] on a particle of mass ``m`` [kg]: the
    cleared accumulator's ``0 + m g`` is ``m g`` exactly."""
    return m * gx, m * gy, m * gz


@jit
def drag_lane(fx, fy, fz, k, drag, vx, vy, vz):
    """``f - k v`` when ``drag``, else ``f`` unchanged (no ``- 0 v`` is
    computed: a scene without drag does no drag arithmetic)."""
    if drag:
        return fx - k * vx, fy - k * vy, fz - k * vz
    return fx, fy, fz


@jit
def gravity_drag(m, gx, gy, gz, k, drag, vx, vy, vz):
    """The force of gravity and drag on one particle, ``m g (- k v)`` [N]."""
    fx, fy, fz = weight(m, gx, gy, gz)
    return drag_lane(fx, fy, fz, k, drag, vx, vy, vz)


@jit
def scale3(x, y, z, w):
    """``(x, y, z) * w``: the acceleration ``f * inv_mass`` (0 when pinned)."""
    return x * w, y * w, z * w


# -- springs --------------------------------------------------------------------
@jit
def spring_diff(p, s, a, b):
    """``p[:, a_s] - p[:, b_s]``: spring s's difference of a (3, N) field
    (``l = x_a - x_b`` of positions, ``v_a - v_b`` of velocities)."""
    i = a[s]
    j = b[s]
    return p[0, i] - p[0, j], p[1, i] - p[1, j], p[2, i] - p[2, j]


@jit
def spring_pull(lx, ly, lz, dvx, dvy, dvz, length, ks, kd, rest):
    """Force [N] of one spring on its end at ``x_i``, for ``length > 0``:
    ``-[ks (L - r) + kd (dv . l) / L] l / L`` with ``l = x_i - x_j``,
    ``dv = v_i - v_j``, ``L = |l|``; one division (the spring kernels are
    bound by divisions and square roots)."""
    inv = np.reciprocal(length)  # 1 / L in the dtype (a literal 1 would promote float32)
    mag = ks * (length - rest) + kd * dot3(dvx, dvy, dvz, lx, ly, lz) * inv
    c = -mag * inv
    return c * lx, c * ly, c * lz


@jit
def csr_gather(sx, sy, sz, i, ptr, col, sign, w):
    """``s + sum_k sign[k] w[:, col[k]]`` over row i of a CSR incidence
    (``ptr`` (N+1,)), in row order: a fixed order, so the same bits for any
    thread count.  Returns the three sums."""
    for k in range(ptr[i], ptr[i + 1]):
        s = col[k]
        c = sign[k]
        sx += c * w[0, s]
        sy += c * w[1, s]
        sz += c * w[2, s]
    return sx, sy, sz


# -- planes ---------------------------------------------------------------------
@jit
def plane(pp, pn, p):
    """Plane p's point and unit normal as six scalars."""
    return pp[p, 0], pp[p, 1], pp[p, 2], pn[p, 0], pn[p, 1], pn[p, 2]


@jit
def plane_distance(x, y, z, px, py, pz, nx, ny, nz):
    """Signed distance [m] of x from the plane through P with unit normal N:
    ``N . (x - P)``, positive in front."""
    return dot3(nx, ny, nz, x - px, y - py, z - pz)


@jit
def corner_tolerances(X):
    """``(eps, 4, 16 eps)`` in the dtype of the array X (no float literal):
    the scales of the corner tests (:func:`corner_test`)."""
    eps = np.finfo(X.dtype).eps
    two = eps / eps + eps / eps
    four = two * two
    return eps, four, four * four * eps


@jit
def corner_test(qx, qy, qz, qm, ux, uy, uz, um, px, py, pz, nx, ny, nz, pm, four, slack):
    """A particle at q with velocity u against one plane, relative to the
    magnitudes ``qm = |q|_1``, ``um = |u|_1``, ``pm = |P|_1``:
    ``(behind, touch, inward)``: behind it by more than rounding
    (``d < -slack (qm + pm)``), on it (``d <= 4 slack (qm + pm)``), on it
    and moving into it (``N . u < -slack um``).  The one spelling of the
    tests of ``collisions.corner`` and of its gate ``fused._behind``."""
    d = plane_distance(qx, qy, qz, px, py, pz, nx, ny, nz)
    behind = d < -slack * (qm + pm)
    touch = d <= four * slack * (qm + pm)
    inward = touch & (dot3(nx, ny, nz, ux, uy, uz) < -slack * um)
    return behind, touch, inward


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
    d = plane_distance(x, y, z, px, py, pz, nx, ny, nz)
    if d > 0:
        return x, y, z, vx, vy, vz
    if d < 0:
        x = x - d * nx
        y = y - d * ny
        z = z - d * nz
    vn = dot3(nx, ny, nz, vx, vy, vz)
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
            vt = norm3(tx, ty, tz)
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


# -- periodic images --------------------------------------------------------------
@jit
def min_image(l, L, inv_L):
    """Minimum-image component: ``l - L * rint(l / L)``; identity when
    ``L = inv_L = 0`` (a free axis).  Every kernel uses this one expression
    so the list's test and the pair kernels' test agree bit for bit."""
    return l - L * np.rint(l * inv_L)


@jit
def box_scalars(L, inv_L):
    """``(Lx, Ly, Lz, 1/Lx, 1/Ly, 1/Lz)`` from the (3,) arrays (0 on free
    axes), for :func:`separation`."""
    return L[0], L[1], L[2], inv_L[0], inv_L[1], inv_L[2]


@jit
def serial_sum(e):
    """``sum(e)`` of an (N,) array in index order, in float64 (a fixed
    order: the same bits whatever produced ``e`` in parallel)."""
    total = 0.0
    for i in range(e.shape[0]):
        total += e[i]
    return total


@jit
def separation(xi, yi, zi, xj, yj, zj, Lx, Ly, Lz, ix, iy, iz):
    """``l = x_i - x_j`` [m], minimum image per axis (:func:`min_image`)."""
    return (min_image(xi - xj, Lx, ix), min_image(yi - yj, Ly, iy),
            min_image(zi - zj, Lz, iz))


@jit
def lj_factor(r2, s2, c24, rc2):
    """The Lennard-Jones force factor ``ff`` [1/m^2 x energy]: the force on
    i from j is ``ff * l`` with ``l = x_i - x_j``, ``r2 = |l|^2``, ``s2 =
    sigma^2``, ``c24 = 24 eps``; 0 at and beyond ``rc2``.  One division, no
    square root; branch-free (every listed pair is computed and the ones
    beyond the cutoff give an exact 0: a select, not a mispredicted branch;
    r2 > 0 there, so the discarded value is finite).  Written once for the
    full-list, half-list and mirrored kernels, whose bits must agree."""
    ir2 = 1.0 / r2
    s6 = s2 * ir2
    s6 = s6 * s6 * s6
    ff = c24 * s6 * (2.0 * s6 - 1.0) * ir2
    return ff if r2 < rc2 else 0.0 * ff
