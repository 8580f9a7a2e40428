"""Baraff & Witkin's linearised backward Euler: spring Jacobians and a
matrix-free, Jacobi-preconditioned conjugate-gradient solve.

For a spring s between a and b, ``u = l / L`` and the clamp
``c = max(0, 1 - r / L)`` (0 for a compressed spring, which drops its
negative transverse stiffness and keeps the system positive definite):

    -df_a/dx_a = ks [u u^T + c (I - u u^T)] = ks c I + ks (1 - c) u u^T
    -df_a/dv_a = kd u u^T

The system ``A dv = rhs`` with ``A = M + h k_drag I - h df/dv - h^2 df/dx``
is applied as ``(A p)_i = (m_i + h k) p_i + sum_s sign C_s (p_a - p_b)``,
``C_s = beta_s I + gamma_s u u^T``, ``beta = h^2 ks c``,
``gamma = h^2 ks (1 - c) + h kd``: one pass over springs writing each
spring's own column, then a gather over the CSR incidence in a fixed order
(the same bits for any thread count).  Dot products are serial float64 sums.

Pinned particles (``inv_mass = 0``) are filtered out of the residual and the
search direction (the paper's modified PCG), so their ``dv`` stays 0.
"""

from .._jit import inline, jit, prange, twin
from ._lanes import csr_gather, dot3, dot_f64, spring_diff


@twin
def spring_frames(xs, a, b, rest, u, c):
    """Unit vectors ``u`` (3, M) from b to a and clamps ``c`` (M,) per spring;
    ``u = 0, c = 0`` for a spring of zero length (it has no force either)."""
    for s in prange(a.shape[0]):
        lx, ly, lz = spring_diff(xs, s, a, b)
        length = (lx * lx + ly * ly + lz * lz) ** 0.5
        if length > 0:
            u[0, s] = lx / length
            u[1, s] = ly / length
            u[2, s] = lz / length
            cl = 1 - rest[s] / length
            c[s] = cl if cl > 0 else cl - cl
        else:
            u[0, s] = 0
            u[1, s] = 0
            u[2, s] = 0
            c[s] = 0


@jit
def _spring_coefs(s, ks, kd, c, h, h2):
    """Spring s's ``beta = h^2 ks c`` and ``gamma = h^2 ks (1 - c) + h kd``
    (``C_s = beta I + gamma u u^T``)."""
    beta = h2 * ks[s] * c[s]
    gamma = h2 * (ks[s] - ks[s] * c[s]) + h * kd[s]
    return beta, gamma


@jit
def _rhs_spring(s, v0, a, b, ks, u, c, w):
    """``w_s = -df_a/dx_a (v_a - v_b)`` for the right-hand side."""
    dx, dy, dz = spring_diff(v0, s, a, b)
    kc = ks[s] * c[s]
    kt = ks[s] - kc
    ud = dot3(u[0, s], u[1, s], u[2, s], dx, dy, dz)
    w[0, s] = kc * dx + kt * ud * u[0, s]
    w[1, s] = kc * dy + kt * ud * u[1, s]
    w[2, s] = kc * dz + kt * ud * u[2, s]


@jit
def _matvec_spring(s, p, a, b, ks, kd, u, c, h, h2, w):
    """``w_s = C_s (p_a - p_b)``: spring s's part of ``A p``."""
    dx, dy, dz = spring_diff(p, s, a, b)
    beta, gamma = _spring_coefs(s, ks, kd, c, h, h2)
    ud = gamma * dot3(u[0, s], u[1, s], u[2, s], dx, dy, dz)
    w[0, s] = beta * dx + ud * u[0, s]
    w[1, s] = beta * dy + ud * u[1, s]
    w[2, s] = beta * dz + ud * u[2, s]


@jit
def _jacobi_diag(i, diag0, ptr, spring, ks, kd, u, c, h, h2):
    """The diagonal of A at particle i, per axis: ``diag0 + sum_s beta +
    gamma u_d^2`` over i's springs, in CSR order."""
    d0 = diag0
    d1 = diag0
    d2 = diag0
    for k in range(ptr[i], ptr[i + 1]):
        s = spring[k]
        beta, gamma = _spring_coefs(s, ks, kd, c, h, h2)
        d0 += beta + gamma * u[0, s] * u[0, s]
        d1 += beta + gamma * u[1, s] * u[1, s]
        d2 += beta + gamma * u[2, s] * u[2, s]
    return d0, d1, d2


@inline
def _start(i, mass, inv_mass, kdrag, h, h2, f0, ks, kd, u, c, ptr, spring, sign, dv, r, p, z,
           dinv, w):
    """Particle i's start of the PCG: ``dv = 0``, the residual
    ``r = h f0 - h^2 sum sign w`` (``w`` from :func:`_rhs_spring`), the
    Jacobi preconditioner ``dinv``, ``z = dinv r``, ``p = z``; all 0 for a
    pinned particle (the filter)."""
    zero = f0[0, i] - f0[0, i]
    gx, gy, gz = csr_gather(zero, zero, zero, i, ptr, spring, sign, w)
    d0, d1, d2 = _jacobi_diag(i, mass[i] + h * kdrag, ptr, spring, ks, kd, u, c, h, h2)
    dv[0, i] = 0
    dv[1, i] = 0
    dv[2, i] = 0
    if inv_mass[i] == 0:
        for d in range(3):
            r[d, i] = 0
            z[d, i] = 0
            p[d, i] = 0
            dinv[d, i] = 0
    else:
        r[0, i] = h * f0[0, i] - h2 * gx
        r[1, i] = h * f0[1, i] - h2 * gy
        r[2, i] = h * f0[2, i] - h2 * gz
        dinv[0, i] = 1 / d0
        dinv[1, i] = 1 / d1
        dinv[2, i] = 1 / d2
        for d in range(3):
            z[d, i] = dinv[d, i] * r[d, i]
            p[d, i] = z[d, i]


@jit
def _matvec_particle(i, p, mass, inv_mass, kdrag, h, ptr, spring, sign, w, q):
    """``q_i = (m_i + h k) p_i + sum sign w`` (``w`` from
    :func:`_matvec_spring`), 0 for a pinned particle (the filter)."""
    if inv_mass[i] == 0:
        q[0, i] = 0
        q[1, i] = 0
        q[2, i] = 0
        return
    diag0 = mass[i] + h * kdrag
    q[0, i], q[1, i], q[2, i] = csr_gather(diag0 * p[0, i], diag0 * p[1, i], diag0 * p[2, i],
                                           i, ptr, spring, sign, w)


@twin
def cg_solve(mass, inv_mass, kdrag, h, f0, v0, cg_operator, tol, max_iter, cg_work):
    """Solve ``A dv = h (f0 + h df/dx v0)`` for ``dv`` (3, N) by Jacobi-PCG.

    mass, inv_mass (N,); kdrag [kg/s] (0 without drag); h [s]; f0 [N] and
    v0 [m/s] (3, N); ``cg_operator`` the record ``(a, b, ks, kd, u, c, ptr,
    spring, sign)``: a, b, ks, kd (M,) springs, u (3, M), c (M,) from
    :func:`spring_frames`, ptr, spring, sign the CSR incidence.  Stops when
    ``r^T z <= tol^2 r0^T z0`` or after ``max_iter`` iterations.
    ``cg_work`` the record ``(dv, r, p, q, z, dinv, w)``: dv (3, N) out, r, p,
    q, z, dinv (3, N) and w (3, M) work arrays.  Returns (iterations, the final
    relative preconditioned residual ``sqrt(r^T z / r0^T z0)``).

    The ``prange`` loops stay here (a helper's loop would run serially in
    the parallel copy); their bodies are the helpers above.
    """
    a, b, ks, kd, u, c, ptr, spring, sign = cg_operator  # records unpacked (free)
    dv, r, p, q, z, dinv, w = cg_work
    n = mass.shape[0]
    m_springs = a.shape[0]
    h2 = h * h
    # Right-hand side: w_s = -df_a/dx_a (v_a - v_b), so h^2 (df/dx v0)_i = -h^2 sum sign w.
    for s in prange(m_springs):
        _rhs_spring(s, v0, a, b, ks, u, c, w)
    for i in prange(n):
        _start(i, mass, inv_mass, kdrag, h, h2, f0, ks, kd, u, c, ptr, spring, sign, dv, r, p,
               z, dinv, w)
    delta = dot_f64(r, z)
    delta0 = delta
    it = 0
    while it < max_iter and delta > tol * tol * delta0:
        # q = A p, filtered.
        for s in prange(m_springs):
            _matvec_spring(s, p, a, b, ks, kd, u, c, h, h2, w)
        for i in prange(n):
            _matvec_particle(i, p, mass, inv_mass, kdrag, h, ptr, spring, sign, w, q)
        pq = dot_f64(p, q)
        if not pq > 0:
            break  # p = 0 (converged to round-off) or a non-finite state
        alpha = delta / pq
        for i in prange(n):
            for d in range(3):
                dv[d, i] += alpha * p[d, i]
                r[d, i] -= alpha * q[d, i]
                z[d, i] = dinv[d, i] * r[d, i]
        delta_old = delta
        delta = dot_f64(r, z)
        beta_cg = delta / delta_old
        for i in prange(n):
            for d in range(3):
                p[d, i] = z[d, i] + beta_cg * p[d, i]
        it += 1
    rel = (delta / delta0) ** 0.5 if delta0 > 0 else 0.0
    return it, rel


@twin
def implicit_update(xs, vs, dv, h):
    """``v += dv; x += h v`` for (3, N) arrays."""
    for i in prange(xs.shape[1]):
        for d in range(3):
            v = vs[d, i] + dv[d, i]
            vs[d, i] = v
            xs[d, i] = xs[d, i] + h * v
