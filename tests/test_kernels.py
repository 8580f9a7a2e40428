"""Every kernel against the plain NumPy reference in naive.py, both the
serial and the parallel copy, in float64 and float32."""

import numba
import numpy as np
import pytest

import naive
from fastparticles.kernels import collisions, energy, forces, fused, linalg


def tol(dtype):
    return dict(rtol=1e-12, atol=1e-12) if dtype == np.float64 else dict(rtol=2e-5, atol=2e-5)


def soa(a, dtype):
    return np.ascontiguousarray(np.asarray(a, dtype).T)


def state(rng, n, dtype):
    x = rng.normal(size=(n, 3))
    v = rng.normal(size=(n, 3))
    mass = rng.uniform(0.5, 2.0, n)
    return x.astype(dtype), v.astype(dtype), mass.astype(dtype)


def test_clear(rng, dtype, variant):
    f = soa(rng.normal(size=(50, 3)), dtype)
    getattr(forces.clear, variant)(f)
    assert np.all(f == 0)


def test_gravity(rng, dtype, variant):
    x, v, m = state(rng, 64, dtype)
    f0 = rng.normal(size=(64, 3)).astype(dtype)
    f = soa(f0, dtype)
    g = (0.5, -1.0, -9.81)
    getattr(forces.gravity, variant)(m, *(dtype.type(c) for c in g), f)
    np.testing.assert_allclose(f.T, f0 + naive.gravity(m, np.array(g, dtype)), **tol(dtype))
    assert f.dtype == dtype


def test_drag(rng, dtype, variant):
    x, v, m = state(rng, 64, dtype)
    f = np.zeros((3, 64), dtype)
    getattr(forces.drag, variant)(soa(v, dtype), dtype.type(0.3), f)
    np.testing.assert_allclose(f.T, naive.drag(v, dtype.type(0.3)), **tol(dtype))


def random_springs(rng, n, m):
    a = rng.integers(0, n, m)
    b = (a + rng.integers(1, n, m)) % n  # never a == b
    return np.stack([a, b], axis=1)


def csr(pairs, n, dtype):
    from fastparticles.model import Model
    from fastparticles.forces.springs import SpringSet as _Springs

    model = Model(np.dtype(dtype))
    model.mass = np.ones(n, dtype)
    model.springs = [(pairs, np.ones(len(pairs)), np.ones(len(pairs)), np.ones(len(pairs)))]
    return _Springs(model, np.dtype(dtype))


def test_springs(rng, dtype, variant):
    n, m = 40, 120
    x, v, _ = state(rng, n, dtype)
    pairs = random_springs(rng, n, m)
    ks = rng.uniform(1, 100, m).astype(dtype)
    kd = rng.uniform(0, 2, m).astype(dtype)
    rest = rng.uniform(0.1, 2, m).astype(dtype)
    x[pairs[0, 1]] = x[pairs[0, 0]]  # a coincident pair: no force from it
    fs = np.zeros((3, m), dtype)
    getattr(forces.spring_forces, variant)(soa(x, dtype), soa(v, dtype),
                                           pairs[:, 0].copy(), pairs[:, 1].copy(), ks, kd, rest, fs)
    np.testing.assert_allclose(fs.T, naive.spring_force_on_a(x, v, pairs, ks, kd, rest), **tol(dtype))
    assert np.all(fs[:, 0] == 0)
    c = csr(pairs, n, dtype)
    f = np.zeros((3, n), dtype)
    getattr(forces.spring_gather, variant)(fs, c.ptr, c.spring, c.sign, f)
    np.testing.assert_allclose(f.T, naive.springs(x, v, pairs, ks, kd, rest), **tol(dtype))


@numba.njit
def swirl_force(x, v, t):
    return (-x[1] * np.cos(t), x[0], -0.5 * v[2])


def test_field(rng, dtype, variant):
    x, v, _ = state(rng, 30, dtype)
    f = np.zeros((3, 30), dtype)
    getattr(forces.field, variant)(soa(x, dtype), soa(v, dtype), 0.7, swirl_force, f)
    np.testing.assert_allclose(f.T, naive.field(x, v, 0.7, swirl_force.py_func), **tol(dtype))


def test_accel(rng, dtype, variant):
    f0 = rng.normal(size=(20, 3)).astype(dtype)
    inv = rng.uniform(0, 2, 20).astype(dtype)
    inv[3] = 0
    a = np.zeros((3, 20), dtype)
    getattr(forces.accel, variant)(soa(f0, dtype), inv, a)
    np.testing.assert_allclose(a.T, naive.accel(f0, inv), **tol(dtype))
    assert np.all(a[:, 3] == 0)


def test_axpy(rng, dtype, variant):
    x = rng.normal(size=99).astype(dtype)
    y = rng.normal(size=99).astype(dtype)
    want = y + dtype.type(0.25) * x
    getattr(linalg.axpy, variant)(dtype.type(0.25), x, y)
    np.testing.assert_array_equal(y, want)


def plane_set(dtype):
    n1 = np.array([0.3, -0.2, 1.0])
    n2 = np.array([1.0, 0.4, 0.1])
    planes = [(np.array([0.1, 0.0, -0.5]), n1 / np.linalg.norm(n1), 0.6, 0.3),
              (np.array([-0.4, 0.2, 0.0]), n2 / np.linalg.norm(n2), 1.0, 0.0)]
    pp = np.array([p[0] for p in planes], dtype)
    pn = np.array([p[1] for p in planes], dtype)
    kr = np.array([p[2] for p in planes], dtype)
    mu = np.array([p[3] for p in planes], dtype)
    return planes, (pp, pn, kr, mu)


def test_planes(rng, dtype, variant):
    x, v, m = state(rng, 200, dtype)
    inv = (1 / m).astype(dtype)
    inv[:5] = 0  # pinned: untouched
    planes, arrays = plane_set(dtype)
    v_rest = dtype.type(0.05)
    xs, vs = soa(x, dtype), soa(v, dtype)
    drift = dtype.type(0.01)
    getattr(collisions.planes, variant)(xs, vs, inv, tuple(arrays), v_rest, drift)
    nplanes = [tuple(np.asarray(c, dtype) for c in p) for p in planes]
    wx, wv = naive.collide(x, v, inv, nplanes, v_rest, drift)
    np.testing.assert_allclose(xs.T, wx, **tol(dtype))
    np.testing.assert_allclose(vs.T, wv, **tol(dtype))
    moved = np.any(wx != x, axis=1)
    assert moved.sum() > 20  # the test data does collide
    assert xs.dtype == dtype and vs.dtype == dtype


@pytest.mark.parametrize("symplectic", [False, True], ids=["euler", "symplectic_euler"])
def test_explicit_free(rng, dtype, variant, symplectic):
    n, steps, dt = 100, 7, 0.01
    x, v, m = state(rng, n, dtype)
    x[:, 2] = np.abs(x[:, 2]).astype(dtype)
    inv = (1 / m).astype(dtype)
    inv[0] = 0
    v[0] = 0
    g, k = (0.0, 0.5, -9.81), 0.2
    planes, arrays = plane_set(dtype)
    v_rest = dtype.type(2 * 9.81 * dt)
    xs, vs = soa(x, dtype), soa(v, dtype)
    gd = (*(dtype.type(c) for c in g), dtype.type(k), True)
    getattr(fused.explicit_free, variant)(*xs, *vs, m, inv, gd, tuple(arrays), v_rest,
                                          dtype.type(dt), steps, symplectic)
    nplanes = [tuple(np.asarray(c, dtype) for c in p) for p in planes]
    step = naive.symplectic_euler_step if symplectic else naive.euler_step
    # The reference in the kernel's own precision: a float64 reference can
    # decide a borderline contact differently from float32 arithmetic.
    wx, wv = x.copy(), v.copy()
    for _ in range(steps):
        wx, wv = step(wx, wv, 0.0, dtype.type(dt), m, inv, g=tuple(dtype.type(c) for c in g),
                      k=dtype.type(k))
        wx, wv = naive.collide(wx, wv, inv, nplanes, v_rest, dtype.type(dt) if symplectic else 0)
    t = dict(rtol=1e-10, atol=1e-10) if dtype == np.float64 else dict(rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(xs.T, wx, **t)
    np.testing.assert_allclose(vs.T, wv, **t)
    np.testing.assert_array_equal(xs[:, 0], x[0])  # pinned


def test_energy_kernels(rng, dtype):
    x, v, m = state(rng, 50, dtype)
    pairs = random_springs(rng, 50, 80)
    ks = rng.uniform(1, 10, 80).astype(dtype)
    rest = rng.uniform(0.1, 1, 80).astype(dtype)
    g = (0.0, 0.0, -9.81)
    assert energy.kinetic(soa(v, dtype), m) == pytest.approx(naive.kinetic(v, m), rel=1e-12)
    assert energy.gravity_potential(soa(x, dtype), m, *g) == pytest.approx(
        naive.gravity_potential(x, m, g), rel=1e-12, abs=1e-12)
    assert energy.spring_potential(soa(x, dtype), pairs[:, 0].copy(), pairs[:, 1].copy(), ks,
                                   rest) == pytest.approx(
        naive.spring_potential(x, pairs, ks.astype(float), rest.astype(float)), rel=1e-12)
