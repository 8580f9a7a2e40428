"""The notes' derivative loop: clear forces, add each force, gather f/m."""

import math

import numpy as np

from .._jit import jit, prange, twin
from ._lanes import (csr_gather, drag_lane, gravity_drag, norm3, scale3, spring_diff,
                     spring_pull, weight)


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
        wx, wy, wz = weight(mass[i], gx, gy, gz)
        f[0, i] += wx
        f[1, i] += wy
        f[2, i] += wz


@twin
def drag(vs, k, f):
    """``f -= k v``; vs (3, N) [m/s], k [kg/s], f (3, N) [N]."""
    for i in prange(f.shape[1]):
        f[0, i], f[1, i], f[2, i] = drag_lane(f[0, i], f[1, i], f[2, i], k, True,
                                              vs[0, i], vs[1, i], vs[2, i])


@twin
def spring_forces(xs, vs, a, b, ks, kd, rest, fs):
    """Force on end ``a`` of each spring, written to ``fs`` (3, M) [N].

    ``f_a = -[ks (L - r) + kd (ldot . l) / L] l / L`` with ``l = x_a - x_b``;
    zero where ``L = 0``.  Each spring writes only its own column, so the loop
    is safe to run in parallel; ``spring_gather`` then sums per particle.
    """
    for s in prange(a.shape[0]):
        lx, ly, lz = spring_diff(xs, s, a, b)
        # The same lanes as derivative_springs, so the same bits.
        length = norm3(lx, ly, lz)
        if length > 0:
            dvx, dvy, dvz = spring_diff(vs, s, a, b)
            fs[0, s], fs[1, s], fs[2, s] = spring_pull(lx, ly, lz, dvx, dvy, dvz, length, ks[s],
                                                       kd[s], rest[s])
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
        f[0, i], f[1, i], f[2, i] = csr_gather(f[0, i], f[1, i], f[2, i], i, ptr, spring, sign,
                                               fs)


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
        a[0, i], a[1, i], a[2, i] = scale3(f[0, i], f[1, i], f[2, i], inv_mass[i])


@twin(parallel_min=2_000)  # bench.threshold: parallel wins from 1e3 (2x at 5e3)
def derivative_springs(xs, vs, mass, inv_mass, grav_drag, springs, f, a):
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
    grav_drag : tuple ``(gx, gy, gz, k, drag)``
        Gravity [m/s^2] (zeros when the scene has none: ``m * 0`` is the
        cleared accumulator's 0); drag ``k`` [kg/s], applied when ``drag``
        (bool).  Built once per scene contents by the Plan.
    springs : tuple ``(ptr, other, rest, cls, ks_t, kd_t)``
        The springs' CSR incidence, built once by the Plan: ``ptr`` int64
        (N+1,) row pointers into the incidence arrays; ``other`` int (2M,),
        for each incidence the spring's other end; ``rest`` (2M,), rest length
        [m] of each incidence's spring; ``cls`` per incidence an index into the
        tables of stiffness ``ks_t`` [N/m] and damping ``kd_t`` [N s/m] (few
        distinct values in practice).
    f, a : ndarray, shape (3, N)
        Out: forces [N] and accelerations [m/s^2].
    """
    gx, gy, gz, k, drag = grav_drag  # records unpacked before the loop (free)
    ptr, other, rest, cls, ks_t, kd_t = springs
    for i in prange(f.shape[1]):
        xi = xs[0, i]
        yi = xs[1, i]
        zi = xs[2, i]
        vxi = vs[0, i]
        vyi = vs[1, i]
        vzi = vs[2, i]
        sx, sy, sz = gravity_drag(mass[i], gx, gy, gz, k, drag, vxi, vyi, vzi)
        for c in range(ptr[i], ptr[i + 1]):
            j = other[c]
            lx = xi - xs[0, j]
            ly = yi - xs[1, j]
            lz = zi - xs[2, j]
            length = norm3(lx, ly, lz)
            if length > 0:  # a zero-length spring has no force (and adds no -0)
                q = cls[c]
                px, py, pz = spring_pull(lx, ly, lz, vxi - vs[0, j], vyi - vs[1, j],
                                         vzi - vs[2, j], length, ks_t[q], kd_t[q], rest[c])
                sx += px
                sy += py
                sz += pz
        f[0, i] = sx
        f[1, i] = sy
        f[2, i] = sz
        a[0, i], a[1, i], a[2, i] = scale3(sx, sy, sz, inv_mass[i])


# -- building the springs' structures (once per scene contents) --------------------
@jit
def spring_rows_ptr(a, b, ptr):
    """CSR row pointers of the springs' incidence: ``ptr[i+1] - ptr[i]`` is
    the number of springs at particle i; ``ptr`` (N+1,) int64, zeroed."""
    for s in range(a.shape[0]):
        ptr[a[s] + 1] += 1
        ptr[b[s] + 1] += 1
    for i in range(ptr.shape[0] - 1):
        ptr[i + 1] += ptr[i]


@jit
def spring_incidence(a, b, pos, lo, rest, cls, inc, other, rest_inc, cls_inc):
    """Springs ``lo .. lo + len(rest)`` into the CSR incidence, by a counting
    sort: one serial pass per spring set, the sets in order.

    ``pos`` (N,) is each row's next free entry (``ptr[:-1]`` before the first
    set).  Row i ends up listing, in spring order, ``s`` where ``a[s] == i``
    and ``~s`` (= ``-s - 1``) where ``b[s] == i``: the order
    ``lexsort((spring, end))`` gives, in O(M) instead of a sort.  Per
    incidence also the other end, the rest length [m] (``rest`` is the set's,
    float64, stored in the dtype of ``rest_inc``) and the (ks, kd) class of
    its spring (``derivative_springs``'s arrays).
    """
    for t in range(rest.shape[0]):
        s = lo + t
        i = a[s]
        j = b[s]
        c = pos[i]
        inc[c] = s
        other[c] = j
        rest_inc[c] = rest[t]
        cls_inc[c] = cls[s]
        pos[i] = c + 1
        c = pos[j]
        inc[c] = ~s
        other[c] = i
        rest_inc[c] = rest[t]
        cls_inc[c] = cls[s]
        pos[j] = c + 1


@jit
def spring_lengths(xs, pairs, out):
    """``out[s] = |x_a - x_b|`` [m] in float64 for pairs (M, 2), as
    ``sqrt((lx^2 + ly^2) + lz^2)``: the bits of ``np.linalg.norm`` along the
    component axis, without its (3, M) temporaries."""
    for s in range(pairs.shape[0]):
        i = pairs[s, 0]
        j = pairs[s, 1]
        lx = np.float64(xs[0, i]) - np.float64(xs[0, j])
        ly = np.float64(xs[1, i]) - np.float64(xs[1, j])
        lz = np.float64(xs[2, i]) - np.float64(xs[2, j])
        out[s] = math.sqrt(lx * lx + ly * ly + lz * lz)


@jit
def spring_rows(a, b, lo, ks, kd, w, cast, ra, rb, da, db):
    """Gershgorin rows of springs ``lo .. lo + len(ks)`` (one set; the sets
    in order), float64, for ``SpringsStage.stiffness``: adds ``ks_s (w_i +
    g_s)`` with ``g_s = sqrt(w_a w_b)`` into ``ra[a_s]`` and ``rb[b_s]``, the
    same with ``kd`` into ``da``, ``db``, in spring order (the bits of
    ``np.bincount``); ``ks``, ``kd`` (the set's float64) are first rounded to
    the dtype of ``cast`` (a (1,) scratch array), as the scene holds them."""
    for t in range(ks.shape[0]):
        s = lo + t
        i = a[s]
        j = b[s]
        wa = w[i]
        wb = w[j]
        g = math.sqrt(wa * wb)
        cast[0] = ks[t]
        k1 = np.float64(cast[0])
        cast[0] = kd[t]
        k2 = np.float64(cast[0])
        ra[i] += k1 * (wa + g)
        rb[j] += k1 * (wb + g)
        da[i] += k2 * (wa + g)
        db[j] += k2 * (wb + g)
