"""Physics against closed forms computed in the test."""

import numba
import numpy as np
import pytest

import fastparticles as fp
import naive
from helpers import EULERS, force_generic

PATHS = ["fused", "generic"]


def make(path, dtype=np.float64):
    s = fp.Scene(dtype=dtype)
    return s, (force_generic if path == "generic" else (lambda sc: sc))


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("method", EULERS)
def test_free_fall_exact_recurrence(method, path):
    G = np.array([0.3, -0.2, -9.81])
    x0 = np.array([[0.0, 1.0, 2.0], [5.0, -1.0, 0.5]])
    v0 = np.array([[1.0, 0.0, 3.0], [-2.0, 0.5, 0.0]])
    s, finish = make(path)
    s.add_particles(x0, v=v0, mass=[1.0, 3.0])
    s.add(fp.Gravity(G))
    finish(s)
    h, n = 0.01, 250
    s.step(h, n=n, method=method)
    tri = n * (n - 1) / 2 if method == "euler" else n * (n + 1) / 2
    np.testing.assert_allclose(s.x, x0 + n * h * v0 + G * h * h * tri, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s.v, v0 + n * h * G, rtol=1e-12, atol=1e-12)
    assert s.t == pytest.approx(n * h, rel=1e-15)


def drag_closed_form(x0, v0, G, m, k, t):
    tau = m / k
    vinf = tau * G
    v = vinf + (v0 - vinf) * np.exp(-t / tau)
    x = x0 + vinf * t + tau * (v0 - vinf) * (1 - np.exp(-t / tau))
    return x, v


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("method", EULERS)
def test_drag_projectile_first_order(method, path):
    G, m, k, T = np.array([0.0, 0.0, -9.81]), 2.0, 0.8, 1.0
    x0, v0 = np.array([0.0, 0.0, 0.0]), np.array([3.0, 1.0, 10.0])
    errors = []
    dts = [1e-2, 5e-3, 2.5e-3]
    for dt in dts:
        s, finish = make(path)
        s.add_particles([x0], v=[v0], mass=m)
        s.add(fp.Gravity(G))
        s.add(fp.Drag(k))
        finish(s)
        s.run(T, dt=dt, method=method)
        xe, _ = drag_closed_form(x0, v0, G, m, k, T)
        errors.append(np.linalg.norm(s.x[0] - xe))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 1.0) < 0.3), orders
    assert errors[-1] < 10 * dts[-1]  # and it converges to the closed form


def test_spring_force_matches_notes(rng):
    n = 12
    x = rng.normal(size=(n, 3))
    v = rng.normal(size=(n, 3))
    pairs = np.array([[0, 1], [1, 2], [2, 0], [3, 4], [5, 11], [7, 3]])
    ks, kd = rng.uniform(1, 50, 6), rng.uniform(0, 1, 6)
    rest = rng.uniform(0.2, 1.5, 6)
    s = fp.Scene()
    s.add_particles(x, v=v)
    s.add(fp.Springs(pairs[:3], ks=ks[:3], kd=kd[:3], rest=rest[:3]))
    s.add(fp.Springs(pairs[3:], ks=ks[3:], kd=kd[3:], rest=rest[3:]))  # a second set
    want = naive.springs(x, v, pairs, ks, kd, rest)
    np.testing.assert_allclose(s.f, want, rtol=1e-12, atol=1e-12)
    # The notes' formula for one spring, written out by hand.
    l = x[0] - x[1]
    L = np.linalg.norm(l)
    fa = -(ks[0] * (L - rest[0]) + kd[0] * np.dot(v[0] - v[1], l) / L) * l / L
    fa_total = fa - (-(ks[2] * (np.linalg.norm(x[2] - x[0]) - rest[2])
                       + kd[2] * np.dot(v[2] - v[0], x[2] - x[0]) / np.linalg.norm(x[2] - x[0]))
                     * (x[2] - x[0]) / np.linalg.norm(x[2] - x[0]))
    np.testing.assert_allclose(s.f[0], fa_total, rtol=1e-12)


def test_rest_none_takes_current_length_and_coincident_ends_give_no_force():
    s = fp.Scene()
    s.add_particles([[0, 0, 0], [0, 3, 4], [1, 1, 1], [1, 1, 1]], v=[[0, 0, 0], [0, 1, 0], [0, 0, 0], [2, 0, 0]])
    s.add(fp.Springs([[0, 1]], ks=10.0, kd=0.0))
    s.add(fp.Springs([[2, 3]], ks=10.0, kd=5.0, rest=1.0))
    f = s.f
    np.testing.assert_array_equal(f, np.zeros((4, 3)))  # at rest length; coincident pair
    s.x[1] = [0, 6, 8]  # stretched to 10 from 5
    np.testing.assert_allclose(s.f[0], 10.0 * 5.0 * np.array([0, 0.6, 0.8]), rtol=1e-14)


@pytest.mark.parametrize("method", EULERS)
def test_spring_pair_period(method):
    m, ks, r = 0.5, 200.0, 1.0
    omega = np.sqrt(2 * ks / m)
    s = fp.Scene()
    s.add_particles([[0, 0, 0], [r + 0.1, 0, 0]], mass=m)
    s.add(fp.Springs([[0, 1]], ks=ks, kd=0.0, rest=r))
    dt = 1e-4
    period = 2 * np.pi / omega
    traj = s.run(3 * period, dt=dt, method=method, record_every=1)
    stretch = traj.x[:, 1, 0] - traj.x[:, 0, 0] - r
    # upward zero crossings, linearly interpolated
    i = np.flatnonzero((stretch[:-1] < 0) & (stretch[1:] >= 0))
    tc = traj.t[i] - stretch[i] * (traj.t[i + 1] - traj.t[i]) / (stretch[i + 1] - stretch[i])
    measured = np.diff(tc).mean()
    assert len(tc) >= 2
    assert measured == pytest.approx(period, rel=2e-3)


@pytest.mark.parametrize("method", EULERS)
def test_momentum_conserved_under_springs(method, rng):
    n = 30
    s = fp.Scene()
    s.add_particles(rng.normal(size=(n, 3)), v=rng.normal(size=(n, 3)), mass=rng.uniform(0.5, 2, n))
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if (i * 7 + j) % 5 == 0])
    s.add(fp.Springs(pairs, ks=rng.uniform(10, 100, len(pairs)), kd=0.3, rest=0.5))
    p0 = (s.mass[:, None] * s.v).sum(axis=0)
    s.step(1e-3, n=500, method=method)
    p1 = (s.mass[:, None] * s.v).sum(axis=0)
    np.testing.assert_allclose(p1, p0, atol=1e-11 * np.abs(s.v).max() * s.mass.sum())
    assert np.abs(s.v).max() > 0.1  # it did move


@numba.njit
def gusty(x, v, t):
    return (0.3 * np.sin(t), 0.1 * x[0], -0.2 * v[2])


@pytest.mark.parametrize("method", EULERS)
def test_force_field_against_hand_recurrence(method):
    m = 2.0
    x = np.array([0.5, 0.0, 1.0])
    v = np.array([0.0, 1.0, 2.0])
    s = fp.Scene()
    s.add_particles([x], v=[v], mass=m)
    s.add(fp.ForceField(gusty))
    h, n = 0.01, 100
    s.step(h, n=n, method=method)
    t = 0.0
    for i in range(n):
        f = np.array([0.3 * np.sin(t), 0.1 * x[0], -0.2 * v[2]])
        if method == "euler":
            x, v = x + h * v, v + h * f * (1 / m)
        else:
            v = v + h * f * (1 / m)
            x = x + h * v
        t = (i + 1) * h
    np.testing.assert_allclose(s.x[0], x, rtol=1e-13)
    np.testing.assert_allclose(s.v[0], v, rtol=1e-13)


def test_energy_closed_form():
    s = fp.Scene()
    x = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 3.0], [1.0, 0.0, 0.0]])
    v = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, -3.0]])
    m = np.array([1.0, 2.0, 0.5])
    s.add_particles(x, v=v, mass=m)
    s.add(fp.Gravity((0, 0, -10.0)))
    s.add(fp.Springs([[0, 1]], ks=4.0, kd=1.0, rest=1.5))
    kin = 0.5 * (1 * 1 + 2 * 4 + 0.5 * 9)
    pot = 10.0 * (1 * 1 + 2 * 3 + 0.5 * 0) + 0.5 * 4.0 * (2.0 - 1.5) ** 2
    e = s.energy()
    assert e.kinetic == pytest.approx(kin, rel=1e-15)
    assert e.potential == pytest.approx(pot, rel=1e-15)
    assert e.total == pytest.approx(kin + pot, rel=1e-15)


def test_symplectic_energy_bounded_forward_euler_grows():
    m, ks = 1.0, 100.0
    omega, dt, n = np.sqrt(2 * ks / m), 1e-3, 5000
    out = {}
    for method in EULERS:
        s = fp.Scene()
        s.add_particles([[0, 0, 0], [1.2, 0, 0]], mass=m)
        s.add(fp.Springs([[0, 1]], ks=ks, kd=0.0, rest=1.0))
        e0 = s.energy().total
        s.step(dt, n=n, method=method)
        out[method] = s.energy().total / e0
    # forward Euler on the oscillator: energy x (1 + (omega dt)^2) per step
    assert out["euler"] == pytest.approx((1 + (omega * dt) ** 2) ** n, rel=0.02)
    assert abs(out["symplectic_euler"] - 1) < 0.02


@pytest.mark.parametrize("method", EULERS)
def test_float32_tracks_float64(method, rng):
    x = rng.uniform(0, 1, (50, 3)) + [0, 0, 1]
    v = rng.normal(size=(50, 3))
    res = {}
    for dt in (np.float64, np.float32):
        s = fp.Scene(dtype=dt)
        s.add_particles(x, v=v, mass=1.5)
        s.add(fp.Gravity())
        s.add(fp.Drag(0.2))
        s.add(fp.Springs([[i, i + 1] for i in range(49)], ks=20.0, kd=0.1))
        s.add(fp.Plane(restitution=0.5, friction=0.1))
        s.step(1e-3, n=300, method=method)
        assert s.x.dtype == dt and s.v.dtype == dt and s.f.dtype == dt
        res[dt] = s.x.copy()
    np.testing.assert_allclose(res[np.float32], res[np.float64], atol=2e-4)


def test_run_counts_steps_and_records():
    s = fp.Scene()
    s.add_particles([[0, 0, 0]], v=[[1, 0, 0]])
    traj = s.run(0.3, dt=0.1, record_every=1, record_v=True, method="euler")  # 0.3/0.1 = 2.9999999999999996
    assert traj.steps == 3 and len(traj) == 4
    np.testing.assert_allclose(traj.t, [0, 0.1, 0.2, 0.3], rtol=1e-15)
    np.testing.assert_allclose(traj.x[:, 0, 0], [0, 0.1, 0.2, 0.3], rtol=1e-15)
    assert traj.v.shape == (4, 1, 3)
    traj = s.run(1.0, dt=0.1, record_every=3, method="euler")  # from t = 0.3: 7 steps, frames 0, 3, 6, 7
    assert traj.steps == 7
    np.testing.assert_allclose(traj.t, [0.3, 0.6, 0.9, 1.0], rtol=1e-14)
    assert traj.v is None and traj.x.shape == (4, 1, 3)


def test_empty_scene_steps():
    s = fp.Scene()
    s.add(fp.Gravity())
    s.step(0.01, n=10, method="euler")
    traj = s.run(1.0, dt=0.1, method="euler")
    assert s.n == 0 and traj.x.shape == (2, 0, 3)
    assert s.energy() == (0.0, 0.0, 0.0)
