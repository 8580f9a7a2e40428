"""The notes' derivative loop: clear forces, add each force, gather f/m."""

import math

import numpy as np

from .._jit import prange, twin


@twin
def clear(f):
    """Zero the force accumulator ``f`` (3, N)."""
    for i in prange(f.shape[1]):
        f[0, i] = 0
        f[1, i] = 0
        f[2, i] = 0


@twin
def gravity(mass, gx, gy, gz, f):
    """``f += m g``; mass (N,) [kg], g components [m/s^2], f (3, N) [N]."""
    for i in prange(f.shape[1]):
        m = mass[i]
        f[0, i] += m * gx
        f[1, i] += m * gy
        f[2, i] += m * gz


@twin
def drag(vs, k, f):
    """``f -= k v``; vs (3, N) [m/s], k [kg/s], f (3, N) [N]."""
    for i in prange(f.shape[1]):
        f[0, i] -= k * vs[0, i]
        f[1, i] -= k * vs[1, i]
        f[2, i] -= k * vs[2, i]


@twin
def spring_forces(xs, vs, a, b, ks, kd, rest, fs):
    """Force on end ``a`` of each spring, written to ``fs`` (3, M) [N].

    ``f_a = -[ks (L - r) + kd (ldot . l) / L] l / L`` with ``l = x_a - x_b``;
    zero where ``L = 0``.  Each spring writes only its own column, so the loop
    is safe to run in parallel; ``spring_gather`` then sums per particle.
    """
    for s in prange(a.shape[0]):
        i = a[s]
        j = b[s]
        lx = xs[0, i] - xs[0, j]
        ly = xs[1, i] - xs[1, j]
        lz = xs[2, i] - xs[2, j]
        # The same operations as derivative_springs, so the same bits:
        # math.sqrt (llvm.sqrt, not a libm pow) and one division.
        length = math.sqrt(lx * lx + ly * ly + lz * lz)
        if length > 0:
            dvx = vs[0, i] - vs[0, j]
            dvy = vs[1, i] - vs[1, j]
            dvz = vs[2, i] - vs[2, j]
            inv = np.reciprocal(length)  # 1 / L in the dtype (a literal 1 would promote float32)
            mag = ks[s] * (length - rest[s]) + kd[s] * (dvx * lx + dvy * ly + dvz * lz) * inv
            c = -mag * inv
            fs[0, s] = c * lx
            fs[1, s] = c * ly
            fs[2, s] = c * lz
        else:
            fs[0, s] = 0
            fs[1, s] = 0
            fs[2, s] = 0


@twin
def spring_gather(fs, ptr, spring, sign, f):
    """``f_i += sum_k sign_k fs[:, spring_k]`` over particle i's CSR row.

    ``ptr`` (N+1,), ``spring`` and ``sign`` (2M,): the incidence list, in a
    fixed order, so the sums have the same bits for any thread count.
    """
    for i in prange(f.shape[1]):
        sx = f[0, i]
        sy = f[1, i]
        sz = f[2, i]
        for k in range(ptr[i], ptr[i + 1]):
            s = spring[k]
            c = sign[k]
            sx += c * fs[0, s]
            sy += c * fs[1, s]
            sz += c * fs[2, s]
        f[0, i] = sx
        f[1, i] = sy
        f[2, i] = sz


@twin(cache=False)
def field(xs, vs, t, fn, f):
    """``f_i += fn(x_i, v_i, t)`` for a user's @njit force field."""
    for i in prange(f.shape[1]):
        fx, fy, fz = fn(xs[:, i], vs[:, i], t)
        f[0, i] += fx
        f[1, i] += fy
        f[2, i] += fz


@twin
def accel(f, inv_mass, a):
    """Gather ``a = f / m`` as ``f * inv_mass`` (pinned: inv_mass = 0)."""
    for i in prange(f.shape[1]):
        w = inv_mass[i]
        a[0, i] = f[0, i] * w
        a[1, i] = f[1, i] * w
        a[2, i] = f[2, i] * w


@twin(parallel_min=2_000)  # bench.threshold: parallel wins from 1e3 (2x at 5e3)
def derivative_springs(xs, vs, mass, inv_mass, gx, gy, gz, k, drag, ptr, other, rest, cls,
                       ks_t, kd_t, f, a):
    """The whole derivative of a scene with springs, in one pass per particle.

    ``f = 0 + m g (- k v) + sum of spring forces``, ``a = f * inv_mass``: the
    same operations in the same order as ``clear``, ``gravity``, ``drag``,
    ``spring_forces`` + ``spring_gather`` and ``accel``, so the same bits.

    Each particle computes the force of each of its springs on itself from
    its own side, ``l = x_i - x_j``: negating a difference is exact, so this
    is exactly ``sign * f_a`` of ``spring_forces``, and no (3, M) spring force
    array is written and read back.  Each particle writes only its own
    column: safe under ``prange``, and the sums run in CSR order for any
    thread count.

    Parameters
    ----------
    xs, vs : ndarray, shape (3, N)
        Positions [m], velocities [m/s].
    mass, inv_mass : ndarray, shape (N,)
        [kg], [1/kg] (0 when pinned).
    gx, gy, gz : float
        Gravity [m/s^2] (zeros when the scene has none: ``m * 0`` is the
        cleared accumulator's 0).
    k : float
        Drag [kg/s], applied when ``drag``.
    ptr : ndarray of int64, shape (N+1,)
        CSR row pointers into the incidence arrays.
    other : ndarray of int, shape (2M,)
        For each incidence, the spring's other end.
    rest : ndarray, shape (2M,)
        Rest length [m] of each incidence's spring.
    cls, ks_t, kd_t : ndarray
        Per incidence, an index into the tables of stiffness ``ks_t`` [N/m]
        and damping ``kd_t`` [N s/m] (few distinct values in practice).
    f, a : ndarray, shape (3, N)
        Out: forces [N] and accelerations [m/s^2].
    """
    for i in prange(f.shape[1]):
        m = mass[i]
        xi = xs[0, i]
        yi = xs[1, i]
        zi = xs[2, i]
        vxi = vs[0, i]
        vyi = vs[1, i]
        vzi = vs[2, i]
        sx = m * gx
        sy = m * gy
        sz = m * gz
        if drag:
            sx = sx - k * vxi
            sy = sy - k * vyi
            sz = sz - k * vzi
        for c in range(ptr[i], ptr[i + 1]):
            j = other[c]
            lx = xi - xs[0, j]
            ly = yi - xs[1, j]
            lz = zi - xs[2, j]
            length = math.sqrt(lx * lx + ly * ly + lz * lz)
            if length > 0:
                q = cls[c]
                dvx = vxi - vs[0, j]
                dvy = vyi - vs[1, j]
                dvz = vzi - vs[2, j]
                # One division per spring end (the kernel is bound by
                # divisions and square roots: gathers do not vectorise).
                inv = np.reciprocal(length)  # 1 / L in the dtype (a literal 1 would promote float32)
                mag = ks_t[q] * (length - rest[c]) + kd_t[q] * (dvx * lx + dvy * ly + dvz * lz) * inv
                cc = -mag * inv
                sx += cc * lx
                sy += cc * ly
                sz += cc * lz
        f[0, i] = sx
        f[1, i] = sy
        f[2, i] = sz
        w = inv_mass[i]
        a[0, i] = sx * w
        a[1, i] = sy * w
        a[2, i] = sz * w

