"""Time-fused explicit steps for particles that no force couples.

With only gravity, drag and planes, each particle's run of ``n`` steps is
independent of every other particle's.  The particles are cut into blocks
small enough to stay in the L1 cache; each block takes all ``n`` steps
before the next block is touched, so main memory is read and written once
per call instead of once per step.  Inside a block the loop over particles
is the inner loop, written without data-dependent control flow, so LLVM
vectorises it across particles (structure-of-arrays rows, parameters as
scalars, ``a = f * inv_mass``).  Planes are handled per block and step: a
cheap vectorised contact test, and the collision pass only when some
particle of the block touches the plane.  A block whose particles share
one mass (and none is pinned) runs a lane loop with ``m g`` and ``1/m`` as
scalars: nothing of mass is loaded per step.

The arithmetic is the generic path's, operation for operation (gravity
``0 + m g``, drag ``- k v``, ``* inv_mass``, the same ``collide_one``), so the
values equal those of the step-by-step path (``tests/test_fused.py``).
"""

from .._jit import jit, prange, twin
from ._lanes import (collide_one, corner_test, corner_tolerances, drag_lane, gravity_drag,
                     plane, plane_distance, put_lane, scale3, weight)
from .collisions import corner

#: Particles per cache block: 8 rows of 512 float64 values are 32 KiB.
BLOCK = 512


@jit
def _euler_lane(X, Y, Z, VX, VY, VZ, i, vx, vy, vz, ax, ay, az, dt, symplectic):
    """Particle i's explicit update from velocity (vx, vy, vz) and
    acceleration a, written back and returned: forward Euler (x with the old
    v) or symplectic Euler (x with the new v), the generic path's operations."""
    if symplectic:
        vx = vx + dt * ax
        vy = vy + dt * ay
        vz = vz + dt * az
        x = X[i] + dt * vx
        y = Y[i] + dt * vy
        z = Z[i] + dt * vz
    else:
        x = X[i] + dt * vx
        y = Y[i] + dt * vy
        z = Z[i] + dt * vz
        vx = vx + dt * ax
        vy = vy + dt * ay
        vz = vz + dt * az
    put_lane(X, Y, Z, VX, VY, VZ, i, x, y, z, vx, vy, vz)
    return x, y, z, vx, vy, vz


@jit
def _uniform(a):
    """Whether every value of the block equals the first (no early exit:
    the loop vectorises)."""
    a0 = a[0]
    same = True
    for i in range(a.shape[0]):
        same &= a[i] == a0
    return same


@jit
def _run_uniform(X, Y, Z, VX, VY, VZ, W, m, w, gx, gy, gz, k, pp, pn, kr, mu, v_rest, dt,
                 n_steps, symplectic, drag, drift, px, py, pz, nx, ny, nz):
    """``n_steps`` steps of one block whose particles share one mass ``m``
    and inverse mass ``w != 0`` (the common case: a scalar mass).

    ``m g`` is then one scalar for the block, the same value that the generic
    path computes per particle; nothing of mass is loaded in the lane loop.
    The loop over steps is here, not in the caller, so the lane loop is not
    behind a call (with its argument passing and reference counting) per step.
    """
    n = X.shape[0]
    test = pp.shape[0] > 0
    # The generic path clears f to 0 and adds m g: 0 + m g == m g.
    fgx, fgy, fgz = weight(m, gx, gy, gz)
    for _ in range(n_steps):
        miss = 0
        # range(0, n) over block views: with range(lo, hi) LLVM cannot prove
        # the index non-negative, keeps Numba's wrap-around test and does not
        # vectorise.
        for i in range(n):
            vx = VX[i]
            vy = VY[i]
            vz = VZ[i]
            fx, fy, fz = drag_lane(fgx, fgy, fgz, k, drag, vx, vy, vz)
            ax, ay, az = scale3(fx, fy, fz, w)
            x, y, z, vx, vy, vz = _euler_lane(X, Y, Z, VX, VY, VZ, i, vx, vy, vz, ax, ay, az,
                                              dt, symplectic)
            if test:
                # Contact unless d > 0, exactly as collide_one decides (a NaN
                # d counts as contact there, so it does here).
                d = plane_distance(x, y, z, px, py, pz, nx, ny, nz)
                miss += d > 0
        hits = n - miss if test else 0
        if hits or pp.shape[0] > 1:  # no call at all for a block in free flight
            _planes_block(X, Y, Z, VX, VY, VZ, W, pp, pn, kr, mu, v_rest, drift, hits)


@jit
def _run_general(X, Y, Z, VX, VY, VZ, M, W, gx, gy, gz, k, pp, pn, kr, mu, v_rest, dt,
                 n_steps, symplectic, drag, drift, px, py, pz, nx, ny, nz):
    """``n_steps`` steps of one block, per-particle masses (and pins)."""
    n = X.shape[0]
    test = pp.shape[0] > 0
    for _ in range(n_steps):
        miss = 0
        for i in range(n):
            w = W[i]
            vx = VX[i]
            vy = VY[i]
            vz = VZ[i]
            fx, fy, fz = gravity_drag(M[i], gx, gy, gz, k, drag, vx, vy, vz)
            ax, ay, az = scale3(fx, fy, fz, w)
            x, y, z, vx, vy, vz = _euler_lane(X, Y, Z, VX, VY, VZ, i, vx, vy, vz, ax, ay, az,
                                              dt, symplectic)
            if test:
                d = plane_distance(x, y, z, px, py, pz, nx, ny, nz)
                miss += (d > 0) | (w == 0)  # pinned particles never collide
        hits = n - miss if test else 0
        if hits or pp.shape[0] > 1:  # no call at all for a block in free flight
            _planes_block(X, Y, Z, VX, VY, VZ, W, pp, pn, kr, mu, v_rest, drift, hits)


@jit
def _touching(X, Y, Z, inv_mass, px, py, pz, nx, ny, nz):
    """How many free particles of the block are in contact with the plane:
    not ``d > 0``, as ``collide_one`` decides (NaN included)."""
    miss = 0
    for i in range(X.shape[0]):
        d = plane_distance(X[i], Y[i], Z[i], px, py, pz, nx, ny, nz)
        miss += (d > 0) | (inv_mass[i] == 0)
    return X.shape[0] - miss


@jit
def _collide_block(X, Y, Z, VX, VY, VZ, inv_mass, px, py, pz, nx, ny, nz, kr, mu, v_rest,
                   drift):
    """``collide_one`` for every free particle of the block (if-converted)."""
    for i in range(X.shape[0]):
        x, y, z, vx, vy, vz = collide_one(X[i], Y[i], Z[i], VX[i], VY[i], VZ[i],
                                          px, py, pz, nx, ny, nz, kr, mu, v_rest, drift)
        if inv_mass[i] != 0:
            put_lane(X, Y, Z, VX, VY, VZ, i, x, y, z, vx, vy, vz)


@jit
def _first_plane(pp, pn, dt, symplectic):
    """``(drift, P0, N0)``: the drift of ``collide_one`` for the method
    (``dt`` for symplectic Euler, else 0) and the first plane, whose
    contact test runs inside the integration loop (zeros when none)."""
    zero = dt - dt
    drift = dt if symplectic else zero
    p0x = p0y = p0z = n0x = n0y = n0z = zero
    if pp.shape[0] > 0:
        p0x, p0y, p0z, n0x, n0y, n0z = plane(pp, pn, 0)
    return drift, p0x, p0y, p0z, n0x, n0y, n0z


@jit
def _slices(X, Y, Z, VX, VY, VZ, lo, hi):
    """The block ``lo:hi`` of the six rows (views)."""
    return X[lo:hi], Y[lo:hi], Z[lo:hi], VX[lo:hi], VY[lo:hi], VZ[lo:hi]


@twin(parallel_min=50_000)  # bench.threshold: serial is as fast up to 2e4 (L1/L2-bound)
def explicit_free(X, Y, Z, VX, VY, VZ, mass, inv_mass, grav_drag, planes, v_rest, dt,
                  n_steps, symplectic):
    """Advance every particle ``n_steps`` steps of size ``dt``, in place.

    Parameters
    ----------
    X, Y, Z, VX, VY, VZ : ndarray, shape (N,)
        Position [m] and velocity [m/s] components (rows of the (3, N)
        state), of the scene's dtype.
    mass, inv_mass : ndarray, shape (N,)
        [kg] and [1/kg]; pinned particles have inv_mass 0 (and v = 0).
    grav_drag : tuple ``(gx, gy, gz, k, drag)``
        Gravity [m/s^2], the drag coefficient ``k`` [kg/s] (used only when
        ``drag``) and ``drag`` (bool): whether the scene has drag (without it
        no ``- k v`` is computed, exactly as the generic path computes none).
        Built once per scene contents by the Plan.
    planes : tuple ``(pp, pn, kr, mu)``
        ``pp, pn`` (P, 3), ``kr, mu`` (P,): the planes (point, unit normal,
        restitution, friction), P >= 0; built once by the Plan.
    v_rest : float
        Resting-contact speed [m/s] (see ``collisions.collide_one``).
    dt : float
        Step [s].
    n_steps : int
    symplectic : bool
        False: forward Euler ``x += dt v; v += dt a`` from the start-of-step
        state; True: symplectic Euler ``v += dt a; x += dt v``.
    """
    # Records unpacked before the particle loops (free; the loops below see
    # plain scalars and arrays and stay vectorised).
    gx, gy, gz, k, drag = grav_drag
    pp, pn, kr, mu = planes
    n = X.shape[0]
    blocks = (n + BLOCK - 1) // BLOCK
    drift, p0x, p0y, p0z, n0x, n0y, n0z = _first_plane(pp, pn, dt, symplectic)
    for b in prange(blocks):
        lo = b * BLOCK
        hi = min(lo + BLOCK, n)
        x, y, z, vx, vy, vz = _slices(X, Y, Z, VX, VY, VZ, lo, hi)
        m = mass[lo:hi]
        w = inv_mass[lo:hi]
        if _uniform(m) and _uniform(w) and w[0] != 0:
            _run_uniform(x, y, z, vx, vy, vz, w, m[0], w[0], gx, gy, gz, k, pp, pn, kr, mu,
                         v_rest, dt, n_steps, symplectic, drag, drift,
                         p0x, p0y, p0z, n0x, n0y, n0z)
        else:
            _run_general(x, y, z, vx, vy, vz, m, w, gx, gy, gz, k, pp, pn, kr, mu, v_rest, dt,
                         n_steps, symplectic, drag, drift, p0x, p0y, p0z, n0x, n0y, n0z)


@jit
def _planes_block(x, y, z, vx, vy, vz, w, pp, pn, kr, mu, v_rest, drift, hits0):
    """Every plane, in order, against one block; ``hits0`` is the first
    plane's contact count, already taken by the integration loop."""
    for p in range(pp.shape[0]):
        px, py, pz, nx, ny, nz = plane(pp, pn, p)
        hits = hits0
        if p > 0:
            hits = _touching(x, y, z, w, px, py, pz, nx, ny, nz)
        if hits:
            _collide_block(x, y, z, vx, vy, vz, w, px, py, pz, nx, ny, nz, kr[p], mu[p], v_rest,
                           drift)
    # Where planes meet, one plane's correction can push a particle through
    # another: see collisions.corner (as in collisions.planes).
    if pp.shape[0] > 1 and _behind(x, y, z, vx, vy, vz, w, pp, pn):
        for i in range(x.shape[0]):
            if w[i] != 0:
                corner(x, y, z, vx, vy, vz, i, pp, pn)


@jit
def _behind(X, Y, Z, VX, VY, VZ, inv_mass, pp, pn):
    """Whether ``collisions.corner`` may have work in the block: some free
    particle behind a plane by more than rounding, or on a plane and moving
    into it (a superset of corner's tests, operation for operation), as
    vectorised loops (one per plane), so a block with no particle in a
    corner costs a few contact tests."""
    _, four, slack = corner_tolerances(X)
    count = 0
    for p in range(pp.shape[0]):
        px, py, pz, nx, ny, nz = plane(pp, pn, p)
        pm = abs(px) + abs(py) + abs(pz)
        for i in range(X.shape[0]):
            qx = X[i]
            qy = Y[i]
            qz = Z[i]
            ux = VX[i]
            uy = VY[i]
            uz = VZ[i]
            qm = abs(qx) + abs(qy) + abs(qz)
            um = abs(ux) + abs(uy) + abs(uz)
            behind, _, inward = corner_test(qx, qy, qz, qm, ux, uy, uz, um, px, py, pz,
                                            nx, ny, nz, pm, four, slack)
            count += (behind | inward) & (inv_mass[i] != 0)
    return count > 0


@jit
def _update(X, Y, Z, VX, VY, VZ, AX, AY, AZ, inv_mass, dt, symplectic,
            test, px, py, pz, nx, ny, nz):
    """One explicit step of one block from a given acceleration, as the
    generic path's two ``axpy`` calls; returns the first plane's contact
    count when ``test`` (see ``_run_uniform``)."""
    miss = 0
    for i in range(X.shape[0]):
        x, y, z, _, _, _ = _euler_lane(X, Y, Z, VX, VY, VZ, i, VX[i], VY[i], VZ[i],
                                       AX[i], AY[i], AZ[i], dt, symplectic)
        if test:
            d = plane_distance(x, y, z, px, py, pz, nx, ny, nz)
            miss += (d > 0) | (inv_mass[i] == 0)
    return X.shape[0] - miss if test else 0


@twin(parallel_min=5_000)  # bench.threshold: parallel wins from 2e3
def explicit_update(X, Y, Z, VX, VY, VZ, AX, AY, AZ, inv_mass, planes, v_rest, dt, symplectic):
    """One explicit step from the acceleration ``AX, AY, AZ`` (N,) [m/s^2]
    and the plane collisions, in one pass: the update of forward or
    symplectic Euler followed by ``collisions.planes``, same operations.
    Used when particles are coupled (springs), so time cannot be fused.
    Other arguments as for :func:`explicit_free`.
    """
    pp, pn, kr, mu = planes
    n = X.shape[0]
    n_planes = pp.shape[0]
    blocks = (n + BLOCK - 1) // BLOCK
    drift, p0x, p0y, p0z, n0x, n0y, n0z = _first_plane(pp, pn, dt, symplectic)
    for b in prange(blocks):
        lo = b * BLOCK
        hi = min(lo + BLOCK, n)
        x, y, z, vx, vy, vz = _slices(X, Y, Z, VX, VY, VZ, lo, hi)
        w = inv_mass[lo:hi]
        hits = _update(x, y, z, vx, vy, vz, AX[lo:hi], AY[lo:hi], AZ[lo:hi], w, dt, symplectic,
                       n_planes > 0, p0x, p0y, p0z, n0x, n0y, n0z)
        _planes_block(x, y, z, vx, vy, vz, w, pp, pn, kr, mu, v_rest, drift, hits)
