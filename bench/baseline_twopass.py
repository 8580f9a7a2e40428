"""The straightforward two-pass parallel Numba kernel of the benchmark cloth:
the baseline of the goal "cloth N = 1e6 >= 1.5x the two-pass kernel".

What a Numba user writes first, untuned: pass 1 computes each spring's
force once, in parallel over springs, into a (3, M) array; pass 2 gathers
it per particle through a CSR incidence (each particle sums its springs, so
no atomics and the loop writes its own index); then the symplectic Euler
update with gravity, drag, the two pins and the ground as the NumPy baseline
(``baseline_numpy.Cloth``) has it.  int64 indices, float sign array, one
kernel per pass.
"""

import math

import numba
import numpy as np

from . import scenes

_JIT = dict(parallel=True, cache=True, nogil=True, error_model="numpy")


@numba.njit(**_JIT)
def spring_pass(x, v, a, b, ks, kd, rest, fs):
    """Force on end a of each spring, (3, M) [N]."""
    for s in numba.prange(a.shape[0]):
        i = a[s]
        j = b[s]
        lx = x[0, i] - x[0, j]
        ly = x[1, i] - x[1, j]
        lz = x[2, i] - x[2, j]
        length = math.sqrt(lx * lx + ly * ly + lz * lz)
        if length > 0:
            dvx = v[0, i] - v[0, j]
            dvy = v[1, i] - v[1, j]
            dvz = v[2, i] - v[2, j]
            mag = ks[s] * (length - rest[s]) + kd[s] * (dvx * lx + dvy * ly + dvz * lz) / length
            c = -mag / length
            fs[0, s] = c * lx
            fs[1, s] = c * ly
            fs[2, s] = c * lz
        else:
            fs[0, s] = 0.0
            fs[1, s] = 0.0
            fs[2, s] = 0.0


@numba.njit(**_JIT)
def gather_step(x, v, m, w, g, k, fs, ptr, spring, sign, dt):
    """Gather the spring forces, add gravity and drag, symplectic Euler
    update and the ground z = 0, per particle."""
    for i in numba.prange(x.shape[1]):
        fx = m[i] * g[0] - k * v[0, i]
        fy = m[i] * g[1] - k * v[1, i]
        fz = m[i] * g[2] - k * v[2, i]
        for c in range(ptr[i], ptr[i + 1]):
            s = spring[c]
            fx += sign[c] * fs[0, s]
            fy += sign[c] * fs[1, s]
            fz += sign[c] * fs[2, s]
        v[0, i] += dt * fx * w[i]
        v[1, i] += dt * fy * w[i]
        v[2, i] += dt * fz * w[i]
        x[0, i] += dt * v[0, i]
        x[1, i] += dt * v[1, i]
        x[2, i] += dt * v[2, i]
        if x[2, i] < 0:
            x[2, i] = 0.0
            if v[2, i] < 0:
                v[2, i] = 0.0


class Cloth:
    """Symplectic Euler for the benchmark cloth, two passes per step."""

    def __init__(self, n, dtype=np.float64):
        x, structural, shear, corners = scenes.cloth_arrays(n)
        self.n = x.shape[0]
        self.x = np.ascontiguousarray(x.T, dtype=dtype)
        self.v = np.zeros_like(self.x)
        pairs = np.concatenate([structural, shear]).astype(np.int64)
        (ks1, kd1), (ks2, kd2) = scenes.CLOTH_SPRINGS
        self.a = np.ascontiguousarray(pairs[:, 0])
        self.b = np.ascontiguousarray(pairs[:, 1])
        m_s = pairs.shape[0]
        self.ks = np.concatenate([np.full(len(structural), ks1),
                                  np.full(len(shear), ks2)]).astype(dtype)
        self.kd = np.concatenate([np.full(len(structural), kd1),
                                  np.full(len(shear), kd2)]).astype(dtype)
        self.rest = np.linalg.norm(self.x[:, self.a] - self.x[:, self.b], axis=0).astype(dtype)
        ends = np.concatenate([self.a, self.b])
        order = np.argsort(ends, kind="stable")
        self.spring = np.concatenate([np.arange(m_s)] * 2)[order]
        self.sign = np.concatenate([np.ones(m_s), -np.ones(m_s)])[order].astype(dtype)
        self.ptr = np.zeros(self.n + 1, np.int64)
        np.cumsum(np.bincount(ends, minlength=self.n), out=self.ptr[1:])
        self.fs = np.zeros((3, m_s), dtype)
        self.m = np.full(self.n, 0.01, dtype)
        self.w = 1 / self.m
        self.w[corners[:2]] = 0
        self.g = np.array(scenes.G, dtype)
        self.dt = np.dtype(dtype).type(scenes.CLOTH_DT)
        self.k = np.dtype(dtype).type(0.0005)

    def step(self, n=1):
        for _ in range(n):
            spring_pass(self.x, self.v, self.a, self.b, self.ks, self.kd, self.rest, self.fs)
            gather_step(self.x, self.v, self.m, self.w, self.g, self.k, self.fs, self.ptr,
                        self.spring, self.sign, self.dt)
