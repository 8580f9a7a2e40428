"""Plain NumPy references for every kernel, written for clarity, not speed.

They work on (N, 3) arrays, the way users see the state, and follow the
formulas of docs/design.md / docs/numerics.md literally.
"""

import numpy as np


def gravity(mass, g):
    return mass[:, None] * np.asarray(g)[None, :]


def drag(v, k):
    return -k * v


def springs(x, v, pairs, ks, kd, rest):
    """Force on every particle from damped springs, summed per particle."""
    f = np.zeros_like(x)
    for s, (a, b) in enumerate(pairs):
        l = x[a] - x[b]
        length = np.linalg.norm(l)
        if length == 0:
            continue
        ldot = v[a] - v[b]
        fa = -(ks[s] * (length - rest[s]) + kd[s] * np.dot(ldot, l) / length) * l / length
        f[a] += fa
        f[b] -= fa
    return f


def spring_force_on_a(x, v, pairs, ks, kd, rest):
    out = np.zeros((len(pairs), 3), dtype=x.dtype)
    for s, (a, b) in enumerate(pairs):
        l = x[a] - x[b]
        length = np.linalg.norm(l)
        if length > 0:
            ldot = v[a] - v[b]
            out[s] = -(ks[s] * (length - rest[s]) + kd[s] * np.dot(ldot, l) / length) * l / length
    return out


def field(x, v, t, fn):
    return np.array([fn(x[i], v[i], t) for i in range(len(x))], dtype=float).reshape(-1, 3)


def accel(f, inv_mass):
    return f * inv_mass[:, None]


def collide(x, v, inv_mass, planes, v_rest, drift=0.0):
    """Point-plane response of docs/numerics.md, one particle and plane at a time.

    planes: list of (P, N, kr, mu) with N a unit vector.  ``drift``: the
    position gives back ``drift`` times the tangential velocity friction takes.
    """
    x = x.copy()
    v = v.copy()
    for i in range(len(x)):
        if inv_mass[i] == 0:
            continue
        for P, N, kr, mu in planes:
            # written out, in the kernel's order: the branch on d's sign is
            # decided by rounding for a particle left on the plane
            d = N[0] * (x[i, 0] - P[0]) + N[1] * (x[i, 1] - P[1]) + N[2] * (x[i, 2] - P[2])
            if d > 0:
                continue
            x[i] = x[i] - d * N
            vn = N[0] * v[i, 0] + N[1] * v[i, 1] + N[2] * v[i, 2]
            if vn >= 0:
                continue
            vt = v[i] - vn * N
            if -vn < v_rest:
                vn_new, impulse = 0.0, -vn
            else:
                vn_new, impulse = -kr * vn, (1 + kr) * -vn
            speed_t = np.linalg.norm(vt)
            if mu > 0:
                new_t = vt * max(0.0, 1 - mu * impulse / speed_t) if speed_t > 0 else vt * 0
                x[i] = x[i] + drift * (new_t - vt)
                vt = new_t
            v[i] = vt + vn_new * N
    return x, v


def kinetic(v, mass):
    return float(0.5 * np.sum(mass * np.sum(v.astype(float) ** 2, axis=1)))


def gravity_potential(x, mass, g):
    return float(-np.sum(mass * (x.astype(float) @ np.asarray(g, float))))


def spring_potential(x, pairs, ks, rest):
    l = np.linalg.norm(x[pairs[:, 0]].astype(float) - x[pairs[:, 1]].astype(float), axis=1)
    return float(np.sum(0.5 * ks * (l - rest) ** 2))


def total_force(x, v, t, mass, g=None, k=None, spring_sets=(), fields=()):
    f = np.zeros_like(x, dtype=float)
    if g is not None:
        f += gravity(mass, g)
    if k is not None:
        f += drag(v, k)
    for pairs, ks, kd, rest in spring_sets:
        f += springs(x, v, pairs, ks, kd, rest)
    for fn in fields:
        f += field(x, v, t, fn)
    return f


def euler_step(x, v, t, dt, mass, inv_mass, **forces):
    a = accel(total_force(x, v, t, mass, **forces), inv_mass)
    return x + dt * v, v + dt * a


def symplectic_euler_step(x, v, t, dt, mass, inv_mass, **forces):
    a = accel(total_force(x, v, t, mass, **forces), inv_mass)
    v1 = v + dt * a
    return x + dt * v1, v1
