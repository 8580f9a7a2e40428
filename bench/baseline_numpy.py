"""Plain NumPy implementations of the benchmark scenes: the baseline that the
README's ratios are taken against.  Written as a NumPy user would write them
(whole-array operations, structure-of-arrays (3, N), boolean masks for the
particles in contact, ``np.bincount`` to accumulate spring forces)."""

import numpy as np

from . import scenes


class Rain:
    """Forward Euler with gravity, drag and the ground plane z = 0."""

    def __init__(self, n, dtype=np.float64, landed=False, drag=True, plane=True):
        x, v = scenes.rain_arrays(n, landed)
        self.x = np.ascontiguousarray(x.T, dtype=dtype)
        self.v = np.ascontiguousarray(v.T, dtype=dtype)
        self.m = np.ones(n, dtype)
        self.w = 1 / self.m
        self.g = np.array(scenes.G, dtype)[:, None]
        self.k = dtype(scenes.DRAG) if drag else None
        self.plane = plane
        self.dt = dtype(scenes.RAIN_DT)
        self.kr = scenes.PLANE["restitution"]
        self.mu = scenes.PLANE["friction"]
        self.v_rest = 2 * 9.81 * scenes.RAIN_DT

    def step(self, n=1):
        x, v, dt = self.x, self.v, self.dt
        for _ in range(n):
            f = self.m * self.g
            if self.k is not None:
                f = f - self.k * v
            a = f * self.w
            x += dt * v
            v += dt * a
            if self.plane:
                self._ground()

    def _ground(self):
        x, v = self.x, self.v
        hit = np.flatnonzero(x[2] <= 0)
        if hit.size == 0:
            return
        x[2, hit] = np.maximum(x[2, hit], 0)
        vn = v[2, hit]
        app = vn < 0
        idx, vn = hit[app], vn[app]
        rest = -vn < self.v_rest
        vn_new = np.where(rest, 0.0, -self.kr * vn)
        impulse = vn_new - vn
        vt = np.hypot(v[0, idx], v[1, idx])
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(vt > 0, np.maximum(0.0, 1 - self.mu * impulse / vt), 0.0)
        v[0, idx] *= s
        v[1, idx] *= s
        v[2, idx] = vn_new


class Cloth:
    """Symplectic Euler for the benchmark cloth: springs with bincount."""

    def __init__(self, n, dtype=np.float64):
        x, structural, shear, corners = scenes.cloth_arrays(n)
        self.n = x.shape[0]
        self.x = np.ascontiguousarray(x.T, dtype=dtype)
        self.v = np.zeros_like(self.x)
        pairs = np.concatenate([structural, shear])
        (ks1, kd1), (ks2, kd2) = scenes.CLOTH_SPRINGS
        self.a, self.b = pairs[:, 0], pairs[:, 1]
        self.ks = np.concatenate([np.full(len(structural), ks1), np.full(len(shear), ks2)]).astype(dtype)
        self.kd = np.concatenate([np.full(len(structural), kd1), np.full(len(shear), kd2)]).astype(dtype)
        self.rest = np.linalg.norm(self.x[:, self.a] - self.x[:, self.b], axis=0).astype(dtype)
        self.m = np.full(self.n, 0.01, dtype)
        self.w = 1 / self.m
        self.w[corners[:2]] = 0
        self.g = np.array(scenes.G, dtype)[:, None]
        self.dt = dtype(scenes.CLOTH_DT)
        self.k = dtype(0.0005)

    def step(self, n=1):
        x, v, dt, a, b = self.x, self.v, self.dt, self.a, self.b
        for _ in range(n):
            f = self.m * self.g - self.k * v
            l = x[:, a] - x[:, b]
            length = np.sqrt(np.einsum("ij,ij->j", l, l))
            dv = v[:, a] - v[:, b]
            mag = self.ks * (length - self.rest) + self.kd * np.einsum("ij,ij->j", dv, l) / length
            fa = -(mag / length) * l
            for c in range(3):
                f[c] += np.bincount(a, fa[c], self.n) - np.bincount(b, fa[c], self.n)
            v += dt * (f * self.w)
            x += dt * v
            below = x[2] < 0
            x[2, below] = 0
            v[2, below] = np.maximum(v[2, below], 0)
