"""Plain NumPy references for the integrator kernels (slow, obvious code).

Particle state is (N, 3) arrays here, not the kernels' (3, N) layout, and
nothing is shared with the package's kernels.
"""

import numpy as np

import naive


def accel(x, v, mass, inv_mass, g=None, k=0.0, pairs=None, ks=None, kd=None, rest=None):
    """a = f / m for gravity, drag and damped springs; (N, 3) arrays."""
    f = np.zeros_like(x)
    if g is not None:
        f += mass[:, None] * np.asarray(g)[None, :]
    f -= k * v
    if pairs is not None:
        f += naive.springs(x, v, pairs, ks, kd, rest)
    return f * inv_mass[:, None]


def rk_step(F, y, t, h, A, b, c):
    """One explicit Runge-Kutta step of ``y' = F(t, y)`` from a tableau."""
    s = len(b)
    k = []
    for i in range(s):
        yi = y + h * sum(A[i][j] * k[j] for j in range(i)) if i else y
        k.append(F(t + c[i] * h, yi))
    return y + h * sum(b[i] * k[i] for i in range(s))


DP_C = [0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1, 1]
DP_A = [[], [1 / 5], [3 / 40, 9 / 40], [44 / 45, -56 / 15, 32 / 9],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
        [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]]
DP_B5 = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0])
DP_B4 = np.array([5179 / 57600, 0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100,
                  1 / 40])


def _rms(z):
    return np.sqrt(np.mean(z * z)) if z.size else 0.0


def hairer_h0(F, t0, y0, f0, rtol, atol, span):
    """Hairer, Norsett & Wanner's starting step for an order-5(4) pair."""
    sc = atol + rtol * np.abs(y0)
    d0, d1 = _rms(y0 / sc), _rms(f0 / sc)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, span)
    f1 = F(t0 + h0, y0 + h0 * f0)
    d2 = _rms((f1 - f0) / sc) / h0
    h1 = max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** 0.2
    return min(100 * h0, h1, span)


def dopri45(F, t0, y0, t_end, rtol, atol, h=None):
    """Adaptive Dormand-Prince 5(4) with docs/numerics.md's controller, written
    out plainly.  Returns (y, accepted, rejected, h_next)."""
    t, y = t0, y0.copy()
    f = F(t, y)
    if h is None:
        h = hairer_h0(F, t, y, f, rtol, atol, t_end - t)
    acc = rej = 0
    while t < t_end:
        h_prop = h
        last = t + 1.01 * h >= t_end
        if last:
            h = t_end - t
        failed = False
        while True:
            k = [f]
            for i in range(1, 7):
                yi = y + h * sum(DP_A[i][j] * k[j] for j in range(i) if DP_A[i][j] != 0)
                k.append(F(t + DP_C[i] * h, yi))
            y1 = yi
            est = h * sum((DP_B5[j] - DP_B4[j]) * k[j] for j in range(7))
            err = _rms(est / (atol + rtol * np.maximum(np.abs(y), np.abs(y1))))
            if err <= 1:
                break
            rej += 1
            failed = True
            h *= max(0.2, min(1.0, 0.9 * err ** -0.2))
            last = False
        acc += 1
        t = t_end if last else t + h
        fac = 10.0 if err == 0 else min(10.0, max(0.2, 0.9 * err ** -0.2))
        if failed:
            fac = min(1.0, fac)
        h_next = h * fac
        if last and h < h_prop:
            h_next = max(h_next, h_prop)
        y, f = y1, k[6]
        h = h_next
    return y, acc, rej, h


def implicit_matrix(x, mass, pinned, h, k, pairs, ks, kd, rest):
    """Dense Baraff-Witkin system ``A = M + h k I - h df/dv - h^2 df/dx``
    (3N x 3N, clamped transverse stiffness) and ``df/dx``, assembled block
    by block."""
    n = x.shape[0]
    K = np.zeros((3 * n, 3 * n))
    D = np.zeros((3 * n, 3 * n))
    eye = np.eye(3)
    for s, (i, j) in enumerate(pairs):
        l = x[i] - x[j]
        L = np.linalg.norm(l)
        u = l / L
        uu = np.outer(u, u)
        kxx = -ks[s] * (uu + max(0.0, 1 - rest[s] / L) * (eye - uu))
        kvv = -kd[s] * uu
        for (p, q, sg) in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            K[3 * p:3 * p + 3, 3 * q:3 * q + 3] += sg * kxx
            D[3 * p:3 * p + 3, 3 * q:3 * q + 3] += sg * kvv
    A = np.diag(np.repeat(mass, 3)) + h * k * np.eye(3 * n) - h * D - h * h * K
    return A, K


def implicit_dv(x, v, f0, mass, pinned, h, k, pairs, ks, kd, rest):
    """``dv`` of one Baraff-Witkin step by a dense solve over the free dofs."""
    A, K = implicit_matrix(x, mass, pinned, h, k, pairs, ks, kd, rest)
    b = h * (f0.reshape(-1) + h * K @ v.reshape(-1))
    free = np.repeat(~pinned, 3)
    dv = np.zeros(3 * x.shape[0])
    dv[free] = np.linalg.solve(A[np.ix_(free, free)], b[free])
    return dv.reshape(-1, 3)
