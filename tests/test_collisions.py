"""Plane collisions: exact response, bounce heights, friction, resting
contact, boxes; every case on both Euler methods and both paths."""

import numpy as np
import pytest

import fastparticles as fp
from helpers import EULERS, force_generic

PATHS = ["fused", "generic"]


def finish(scene, path):
    return force_generic(scene) if path == "generic" else scene


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("method", EULERS)
def test_single_collision_tilted_offset_plane(method, path):
    P = np.array([0.3, -0.2, 0.5])
    N = np.array([1.0, 2.0, 2.0]) / 3.0  # unit
    kr = 0.7
    x0 = P + 0.05 * N + np.array([0.2, -0.1, 0.0]) - np.dot([0.2, -0.1, 0.0], N) * N
    v0 = -2.0 * N + np.array([0.4, 0.0, -0.2])  # toward the plane, with a tangential part
    dt = 0.05  # the particle crosses the plane within this one step
    s = fp.Scene()
    s.add_particles([x0], v=[v0])
    s.add(fp.Plane(point=P, normal=N * 3.7, restitution=kr, friction=0.0))  # normalised
    finish(s, path)
    s.step(dt, method=method)
    free = x0 + dt * v0  # no force: both methods move straight
    d = np.dot(free - P, N)
    assert d < 0
    vn = np.dot(v0, N) * N
    np.testing.assert_allclose(s.x[0], free - d * N, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(np.dot(s.x[0] - P, N), 0.0, atol=1e-15)
    np.testing.assert_allclose(s.v[0], (v0 - vn) - kr * vn, rtol=1e-14, atol=1e-15)
    s.step(dt, method=method)  # moving away now: free flight
    np.testing.assert_allclose(s.x[0], free - d * N + dt * ((v0 - vn) - kr * vn), rtol=1e-14)


def apexes(z, skip=1):
    i = np.flatnonzero((z[1:-1] > z[:-2]) & (z[1:-1] >= z[2:])) + 1
    return z[i]


@pytest.mark.parametrize("method", EULERS)
@pytest.mark.parametrize("e", [0.9, 0.5])
def test_bounce_apex_ratio(method, e):
    h0, g = 1.0, 9.81
    s = fp.Scene()
    s.add_particles([[0, 0, h0]])
    s.add(fp.Gravity((0, 0, -g)))
    s.add(fp.Plane(restitution=e))
    traj = s.run(2.5, dt=1e-5, method=method, record_every=10)
    peaks = apexes(traj.x[:, 0, 2])
    assert len(peaks) >= 2
    want = h0 * e ** (2 * np.arange(1, len(peaks) + 1))
    np.testing.assert_allclose(peaks[:3], want[:3], rtol=3e-3)
    assert traj.x[:, 0, 2].min() >= -1e-12  # never below the ground


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("method", EULERS)
def test_coulomb_friction_slide(method, path):
    mu, g, u = 0.4, 9.81, 2.0
    s = fp.Scene()
    s.add_particles([[0, 0, 0]], v=[[u, 0, 0]])
    s.add(fp.Gravity((0, 0, -g)))
    s.add(fp.Plane(restitution=0.5, friction=mu))
    finish(s, path)
    dt = 1e-4
    t_stop = u / (mu * g)
    traj = s.run(0.5 * t_stop, dt=dt, method=method, record_v=True)
    assert traj.v[-1, 0, 0] == pytest.approx(u - mu * g * 0.5 * t_stop, rel=1e-3)
    s.run(2 * t_stop, dt=dt, method=method)
    # stops at u^2 / (2 mu g) and stays there: friction never reverses the motion
    assert s.x[0, 0] == pytest.approx(u * u / (2 * mu * g), rel=2e-3)
    assert s.v[0, 0] == 0.0 and s.x[0, 2] == 0.0


def test_no_friction_keeps_tangential_speed():
    s = fp.Scene()
    s.add_particles([[0, 0, 0]], v=[[1.5, -0.5, 0]])
    s.add(fp.Gravity())
    s.add(fp.Plane(friction=0.0))
    s.step(1e-3, n=1000, method="euler")
    np.testing.assert_array_equal(s.v[0, :2], [1.5, -0.5])


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("method", fp.methods())
def test_resting_contact_no_jitter_no_sinking(method, path, rng):
    n = 500
    x = np.column_stack([rng.uniform(0, 1, n), rng.uniform(0, 1, n), np.zeros(n)])
    s = fp.Scene()
    s.add_particles(x)
    s.add(fp.Gravity())
    s.add(fp.Plane(restitution=0.8, friction=0.3))
    finish(s, path)
    s.step(1e-3, n=2000, method=method)
    np.testing.assert_array_equal(s.x, x)
    np.testing.assert_array_equal(s.v, np.zeros_like(x))


@pytest.mark.parametrize("method", fp.methods())
def test_resting_on_tilted_plane_with_friction_does_not_sink(method):
    N = np.array([0.0, 0.3, 1.0]) / np.linalg.norm([0.0, 0.3, 1.0])
    s = fp.Scene()
    s.add_particles([[0, 0, 0]])
    s.add(fp.Gravity())
    s.add(fp.Plane(normal=N, restitution=0.5, friction=1.0))  # tan 16.7 deg < mu: sticks
    s.step(1e-3, n=3000, method=method)
    assert abs(np.dot(s.x[0], N)) < 1e-12
    # Without the friction drift correction symplectic Euler crept 8e-3 m here.
    assert np.linalg.norm(s.x[0]) < 1e-9


@pytest.mark.parametrize("method", fp.methods())
def test_closed_box_holds_particles(method, rng):
    # rk45 locates every impact within its tolerance, so its one step size
    # must fit the scene's closest pair of impacts: fewer particles keep the
    # test short (2000 took minutes).
    n = 200 if fp.methods.get(method).adaptive else 2000
    s = fp.Scene()
    s.add_particles(rng.uniform(-0.9, 0.9, (n, 3)), v=rng.normal(scale=20.0, size=(n, 3)))
    s.add(fp.Gravity())
    for axis in range(3):
        for sign in (1, -1):
            nrm = np.zeros(3)
            nrm[axis] = sign
            s.add(fp.Plane(point=-nrm, normal=nrm, restitution=1.0, friction=0.0))
    s.step(1e-3, n=1000, method=method)
    assert np.all(np.abs(s.x) <= 1.0)
    speed = np.linalg.norm(s.v, axis=1)
    assert speed.max() > 5.0  # still bouncing around
