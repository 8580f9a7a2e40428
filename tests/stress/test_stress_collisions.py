"""Collisions under stress: impacts at any speed, resting contact, a closed
box of fast particles.  Every method."""

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods

STRESS = pytest.mark.stress
METHODS = fp.methods()


def _tilted_normal():
    n = np.array([0.3, -0.2, 1.0])
    return n / np.linalg.norm(n)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("speed", [1e1, 1e2, 1e3, 1e4, 1e5, 1e6])
def test_no_tunnelling(method, speed):
    # Particles 1 m above a (tilted) plane hit it at up to 1e6 m/s: a step of
    # 1e-3 s moves them up to 1000 m, far through the plane.  After every
    # step they must be on the plane's side.
    rng = np.random.default_rng(int(speed))
    nrm = _tilted_normal()
    n = 200
    x = rng.random((n, 3)) * 0.5 + nrm * 1.0
    v = -speed * (nrm + 0.3 * rng.normal(size=(n, 3)))
    s = fp.Scene()
    s.add_particles(x, v=v)
    s.add(fp.Gravity())
    s.add(fp.Plane(point=(0, 0, 0), normal=nrm, restitution=0.8, friction=0.1))
    for _ in range(20):
        s.step(1e-3, n=1, method=method, rtol=1e-3, atol=1e-6)
        d = s.x @ nrm
        assert d.min() >= -1e-12 * max(1.0, np.abs(s.x).max()), (method, speed, d.min())


def _resting(n, steps, method):
    rng = np.random.default_rng(0)
    x = rng.random((n, 3)) * 10
    x[:, 2] = 0.0
    s = fp.Scene()
    s.add_particles(x)
    s.add(fp.Gravity())
    s.add(fp.Plane(restitution=0.5, friction=0.3))
    dt = 1e-3
    s.step(dt, n=steps, method=method)
    # No sinking (z >= 0), no jitter (no height gained, no normal speed left
    # beyond what one step of gravity gives), no creep along the plane.
    z = s.x[:, 2]
    assert z.min() >= 0.0 and z.max() <= 9.81 * dt * dt, (method, z.min(), z.max())
    assert np.abs(s.v[:, 2]).max() <= 9.81 * dt + 1e-12
    np.testing.assert_allclose(s.x[:, :2], x[:, :2], rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_resting_contact_quick(method):
    _resting(1000, 2000 if method in ("euler", "symplectic_euler") else 300, method)


@STRESS
@pytest.mark.parametrize("method", METHODS)
def test_resting_contact_full(method):
    _resting(10**4, 10**4, method)


def _box(n, steps, method, speed=300.0, seed=0):
    rng = np.random.default_rng(seed)
    s = fp.Scene()
    s.add_particles(0.05 + 0.9 * rng.random((n, 3)), v=speed * rng.normal(size=(n, 3)))
    s.add(fp.Gravity())
    for axis in range(3):
        for side in (0.0, 1.0):
            nrm = np.zeros(3)
            nrm[axis] = 1.0 if side == 0.0 else -1.0
            p = np.zeros(3)
            p[axis] = side
            s.add(fp.Plane(point=p, normal=nrm, restitution=1.0, friction=0.0))
    dt = 1e-3  # a step moves a particle about a third of the box
    for _ in range(10):
        s.step(dt, n=steps // 10, method=method, rtol=1e-3, atol=1e-6)
        assert s.x.min() >= 0.0 and s.x.max() <= 1.0, (method, s.x.min(), s.x.max())
    assert np.all(np.isfinite(s.v))


@pytest.mark.parametrize("method", METHODS)
def test_closed_box_quick(method):
    # The adaptive methods locate every impact inside their step, so their
    # step fits the closest pair of impacts (its cost grows like n^2): fewer
    # particles and steps for them; the full tier runs 5000 for 2000 steps.
    adaptive = methods.get(method).adaptive
    _box(600 if adaptive else 2000, 20 if adaptive else 100, method)


@STRESS
@pytest.mark.parametrize("method", METHODS)
def test_closed_box_full(method):
    _box(5000, 2000, method, speed=3000.0)


# -- several planes at once: wedges and skewed boxes ---------------------------------
def _corner_planes(kind):
    """(points (P, 3), unit normals (P, 3)) of an acute region."""
    if kind == "wedge60":  # a 60 degree wedge along y
        h = np.radians(30.0)
        nrm = np.array([[np.cos(h), 0.0, np.sin(h)], [-np.cos(h), 0.0, np.sin(h)]])
    elif kind == "tilted":  # normals (+-1, 0, 0.1): an 11.4 degree wedge
        nrm = np.array([[1.0, 0.0, 0.1], [-1.0, 0.0, 0.1]])
    elif kind == "vee0":  # a 19.6 degree V whose edge is the y axis
        nrm = np.array([[np.sin(1.4), 0.0, np.cos(1.4)], [-np.sin(1.4), 0.0, np.cos(1.4)]])
        return np.zeros((2, 3)), nrm
    elif kind == "funnel0":  # 3 planes meeting at the origin: a cone, apex 0
        a = np.array([0.0, 2.1, 4.2])
        nrm = np.column_stack([0.9 * np.cos(a), 0.9 * np.sin(a), np.full(3, 0.44)])
        return np.zeros((3, 3)), nrm / np.linalg.norm(nrm, axis=1)[:, None]
    else:  # a skewed box: 3 pairs of faces, non-orthogonal, 0.5 m apart
        e = np.array([[1.0, 0.0, 0.0], [0.4, 1.0, 0.0], [0.3, -0.5, 1.0]])
        e /= np.linalg.norm(e, axis=1)[:, None]
        nrm = np.concatenate([e, -e])
        pts = np.concatenate([np.zeros((3, 3)), 0.5 * e])
        return pts + 0.25, nrm
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    return np.tile([0.1, -0.2, 0.05], (2, 1)), nrm


def _corners(kind, n, steps, method, speed):
    rng = np.random.default_rng(n + steps)
    pts, nrm = _corner_planes(kind)
    if kind == "box":
        x = 0.25 + 0.25 * (nrm[:3].sum(axis=0) / 3) + 0.05 * rng.normal(size=(n, 3))
        v = speed * rng.normal(size=(n, 3))
    elif kind == "funnel0":
        x = np.column_stack([0.01 * rng.normal(size=(n, 2)), 0.05 + rng.random(n)])
        v = speed * np.column_stack([0.2 * rng.normal(size=(n, 2)), -1.0 - rng.random(n)])
    else:
        x = pts[0] + np.column_stack([0.01 * rng.normal(size=n), rng.random(n),
                                      0.05 + rng.random(n)])
        v = speed * np.column_stack([rng.normal(size=n), 0.2 * rng.normal(size=n),
                                     -1.0 - rng.random(n)])
    s = fp.Scene()
    s.add_particles(x, v=v, mass=0.2)
    s.add(fp.Gravity((0.2, 0.0, -9.81)))
    for j in range(len(pts)):
        s.add(fp.Plane(point=pts[j], normal=nrm[j], restitution=(0.9, 0.4)[j % 2],
                       friction=(0.0, 0.3)[j % 2]))
    for _ in range(steps):
        s.step(1e-3, n=1, method=method, rtol=1e-3, atol=1e-6)
        d = np.einsum("ipk,pk->ip", s.x[:, None, :] - pts[None], nrm)
        # A few ulps of each particle's own magnitudes: near an apex or an
        # edge through the origin that is far below 1e-13 m.
        eps = np.finfo(s.x.dtype).eps
        tol = 32 * eps * (np.abs(s.x).sum(axis=1)[:, None] + np.abs(pts).sum(axis=1)[None])
        assert (d + tol).min() >= 0, (method, kind, d.min())
    assert np.all(np.isfinite(s.v))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", ["wedge60", "tilted", "box", "vee0", "funnel0"])
def test_corners_quick(method, kind):
    _corners(kind, 2000, 20, method, speed=5.0)


@STRESS
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", ["wedge60", "tilted", "box", "vee0", "funnel0"])
@pytest.mark.parametrize("speed", [1.0, 1e2, 1e4])
def test_corners_full(method, kind, speed):
    _corners(kind, 20000, 300, method, speed=speed)
