"""Pair forces and energies over a full neighbor list (``lj_forces_half``,
in ``pairs_half.py``: the LJ forces with each pair computed once, the same
bits).

Every kernel loops over particles ``i`` (``prange``) and, for each, over its
neighbours ``j`` in the list's order (ascending), with ``l = x_i - x_j``
(minimum image on periodic axes, :func:`.neighbors.min_image`) and
``r2 = |l|^2``; pairs with ``r2 >= cutoff^2`` are skipped.  Particle i writes
only ``f[:, i]``, adding its pairs, in list order, to the value already in
the accumulator: no atomics, and the same bits for any thread count.  Since
the sum skips pairs beyond the cutoff, the result depends only on which
pairs are within the cutoff, not on the skin or the cell size the list was
built with.

The force of j on i is computed from i's side, and i's term for j is the
exact negation of j's term for i (negating ``l`` and ``v_i - v_j`` is exact),
so Newton's third law holds pair by pair; the total force is zero up to the
round-off of summing in different orders.

Arguments shared by the kernels: ``xs``, ``vs`` (3, N) positions [m] and
velocities [m/s]; ``ptr`` (N+1,) int64 and ``nbr`` (M,) int32, the list
(:func:`.neighbors.build`); ``L``, ``inv_L`` (3,) box lengths [m] and their
inverses [1/m], 0 on free axes, in the positions' dtype
(:func:`.neighbors.image_arrays`); ``f`` (3, N) the force accumulator [N].
"""

import math

from .._jit import prange, twin
from ._lanes import box_scalars, lj_factor, separation, serial_sum
# The half-list LJ kernel, named here too (pairs.lj_forces_half).
from .pairs_half import lj_forces_half, lj_forces_halflist  # noqa: F401


@twin
def lj_forces(xs, ptr, nbr, L, inv_L, rc2, eps, sigma, f):
    """Lennard-Jones forces (LAMMPS ``lj/cut``), added to ``f``.

    ``f_i += 24 eps s6 (2 s6 - 1) / r^2 * l`` with ``s6 = (sigma^2 / r^2)^3``
    for each neighbour with ``r^2 < rc2``: one division per pair.  The force
    does not depend on the energy shift.  Coincident particles (``r = 0``)
    give inf/NaN, for the caller's instability check.

    Parameters
    ----------
    xs : ndarray, shape (3, N)
        Positions [m].
    ptr, nbr : ndarray
        The neighbor list, built with ``cutoff >= sqrt(rc2)``.
    L, inv_L : ndarray, shape (3,)
        Periodic box lengths [m] and inverses [1/m], 0 on free axes.
    rc2 : float
        Squared cutoff [m^2].
    eps : float
        Well depth [J].
    sigma : float
        Zero-crossing distance [m].
    f : ndarray, shape (3, N)
        Force accumulator [N], added to.
    """
    s2 = sigma * sigma
    c24 = 24.0 * eps
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    x_ = xs[0]
    y_ = xs[1]
    z_ = xs[2]
    for i in prange(xs.shape[1]):
        xi = x_[i]
        yi = y_[i]
        zi = z_[i]
        fx = f[0, i]
        fy = f[1, i]
        fz = f[2, i]
        for k in range(ptr[i], ptr[i + 1]):
            j = nbr[k]
            lx, ly, lz = separation(xi, yi, zi, x_[j], y_[j], z_[j], Lx, Ly, Lz, ix, iy, iz)
            ff = lj_factor(lx * lx + ly * ly + lz * lz, s2, c24, rc2)
            fx += ff * lx
            fy += ff * ly
            fz += ff * lz
        f[0, i] = fx
        f[1, i] = fy
        f[2, i] = fz


@twin
def lj_energy(xs, ptr, nbr, L, inv_L, rc2, eps, sigma, shift, e):
    """Lennard-Jones potential energy [J], each pair counted once.

    ``U = 4 eps (s6^2 - s6) - shift`` per pair with ``j > i`` and
    ``r^2 < rc2``; ``shift = U(rc)`` (:func:`lj_shift`) makes ``U``
    continuous at the cutoff, 0 leaves it unshifted.

    Parameters
    ----------
    shift : float
        Subtracted from each pair's energy [J].
    e : ndarray, shape (N,)
        Out: energy of the pairs ``(i, j > i)`` of each i [J].
    (others as :func:`lj_forces`)

    Returns
    -------
    float
        ``sum(e)``, summed serially in index order [J].
    """
    s2 = sigma * sigma
    c4 = 4.0 * eps
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    x_ = xs[0]
    y_ = xs[1]
    z_ = xs[2]
    n = xs.shape[1]
    for i in prange(n):
        xi = x_[i]
        yi = y_[i]
        zi = z_[i]
        acc = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            j = nbr[k]
            if j <= i:
                continue
            lx, ly, lz = separation(xi, yi, zi, x_[j], y_[j], z_[j], Lx, Ly, Lz, ix, iy, iz)
            r2 = lx * lx + ly * ly + lz * lz
            if r2 < rc2:
                s6 = s2 / r2
                s6 = s6 * s6 * s6
                acc += c4 * (s6 * s6 - s6) - shift
        e[i] = acc
    return serial_sum(e)


def lj_shift(eps, sigma, rc):
    """``U(rc) = 4 eps [(sigma/rc)^12 - (sigma/rc)^6]`` [J], the energy shift."""
    s6 = (sigma / rc) ** 6
    return 4.0 * eps * (s6 * s6 - s6)


@twin
def contact_forces(xs, vs, radius, ptr, nbr, L, inv_L, kn, gn, gt, mu, f):
    """Linear spring-dashpot contact of spheres, added to ``f``.

    For each neighbour with overlap ``d = R_i + R_j - r > 0``: ``n = l / r``,
    ``dv = v_i - v_j``, ``vn = dv . n``; normal force ``f_n = kn d - gn vn``
    along ``n`` (not clamped: a fast separating pair may pull, ``f_n < 0``);
    tangential force ``-gt (dv - vn n)``, scaled down to length
    ``mu |f_n|`` when longer (Coulomb).  One sqrt and one division per
    contact, one more of each for a sliding contact.  Coincident centres
    (``r = 0``: no normal) are skipped.

    Parameters
    ----------
    xs, vs : ndarray, shape (3, N)
        Positions [m], velocities [m/s].
    radius : ndarray, shape (N,)
        Sphere radii [m]; the list's cutoff must be at least
        ``2 * radius.max()``.
    ptr, nbr, L, inv_L :
        As :func:`lj_forces`.
    kn : float
        Normal stiffness [N/m].
    gn, gt : float
        Normal and tangential damping [N s/m] (``gt = gn`` is a common choice).
    mu : float
        Coulomb friction coefficient.
    f : ndarray, shape (3, N)
        Force accumulator [N], added to.
    """
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    x_ = xs[0]
    y_ = xs[1]
    z_ = xs[2]
    u_ = vs[0]
    v_ = vs[1]
    w_ = vs[2]
    for i in prange(xs.shape[1]):
        xi = x_[i]
        yi = y_[i]
        zi = z_[i]
        ui = u_[i]
        vi = v_[i]
        wi = w_[i]
        ri = radius[i]
        fx = f[0, i]
        fy = f[1, i]
        fz = f[2, i]
        for k in range(ptr[i], ptr[i + 1]):
            j = nbr[k]
            lx, ly, lz = separation(xi, yi, zi, x_[j], y_[j], z_[j], Lx, Ly, Lz, ix, iy, iz)
            r2 = lx * lx + ly * ly + lz * lz
            R = ri + radius[j]
            if r2 < R * R and r2 > 0:
                r = math.sqrt(r2)
                ir = 1.0 / r
                nx = lx * ir
                ny = ly * ir
                nz = lz * ir
                dvx = ui - u_[j]
                dvy = vi - v_[j]
                dvz = wi - w_[j]
                vn = dvx * nx + dvy * ny + dvz * nz
                fn = kn * (R - r) - gn * vn
                tx = -gt * (dvx - vn * nx)
                ty = -gt * (dvy - vn * ny)
                tz = -gt * (dvz - vn * nz)
                t2 = tx * tx + ty * ty + tz * tz
                cap = mu * abs(fn)
                if t2 > cap * cap:
                    s = cap / math.sqrt(t2)
                    tx *= s
                    ty *= s
                    tz *= s
                fx += fn * nx + tx
                fy += fn * ny + ty
                fz += fn * nz + tz
        f[0, i] = fx
        f[1, i] = fy
        f[2, i] = fz


@twin
def contact_energy(xs, radius, ptr, nbr, L, inv_L, kn, e):
    """Elastic energy of the contacts [J], ``0.5 kn d^2`` once per pair.

    Parameters
    ----------
    e : ndarray, shape (N,)
        Out: energy of the contacts ``(i, j > i)`` of each i [J].
    (others as :func:`contact_forces`)

    Returns
    -------
    float
        ``sum(e)``, summed serially in index order [J].
    """
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    x_ = xs[0]
    y_ = xs[1]
    z_ = xs[2]
    n = xs.shape[1]
    h = 0.5 * kn
    for i in prange(n):
        xi = x_[i]
        yi = y_[i]
        zi = z_[i]
        ri = radius[i]
        acc = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            j = nbr[k]
            if j <= i:
                continue
            lx, ly, lz = separation(xi, yi, zi, x_[j], y_[j], z_[j], Lx, Ly, Lz, ix, iy, iz)
            r2 = lx * lx + ly * ly + lz * lz
            R = ri + radius[j]
            if r2 < R * R:
                d = R - math.sqrt(r2)
                acc += h * d * d
        e[i] = acc
    return serial_sum(e)


@twin(cache=False)
def pair_forces(xs, vs, ptr, nbr, L, inv_L, rc2, fn, f):
    """``f_i += fn(l, dv, r)`` over neighbours with ``r^2 < rc2``.

    ``fn`` is a user's ``@njit`` function of ``l = x_i - x_j`` [m] and
    ``dv = v_i - v_j`` [m/s] (3-tuples of floats) and ``r = |l|`` [m],
    returning the force on i from j [N] as a 3-tuple.  For Newton's third
    law ``fn`` must be odd: ``fn(-l, -dv, r) = -fn(l, dv, r)``.

    Parameters
    ----------
    rc2 : float
        Squared cutoff [m^2].
    (others as :func:`lj_forces`; ``vs`` (3, N) velocities [m/s])
    """
    Lx, Ly, Lz, ix, iy, iz = box_scalars(L, inv_L)
    x_ = xs[0]
    y_ = xs[1]
    z_ = xs[2]
    u_ = vs[0]
    v_ = vs[1]
    w_ = vs[2]
    for i in prange(xs.shape[1]):
        xi = x_[i]
        yi = y_[i]
        zi = z_[i]
        ui = u_[i]
        vi = v_[i]
        wi = w_[i]
        fx = f[0, i]
        fy = f[1, i]
        fz = f[2, i]
        for k in range(ptr[i], ptr[i + 1]):
            j = nbr[k]
            lx, ly, lz = separation(xi, yi, zi, x_[j], y_[j], z_[j], Lx, Ly, Lz, ix, iy, iz)
            r2 = lx * lx + ly * ly + lz * lz
            if r2 < rc2:
                gx, gy, gz = fn((lx, ly, lz), (ui - u_[j], vi - v_[j], wi - w_[j]),
                                math.sqrt(r2))
                fx += gx
                fy += gy
                fz += gz
        f[0, i] = fx
        f[1, i] = fy
        f[2, i] = fz
