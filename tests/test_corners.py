"""Several planes at once: wedges and the corners of boxes.

After every step each particle is on the allowed side of every plane
(within rounding), for every method and both paths (the time-fused kernels
and the generic ``collisions.planes``); contacts add no energy; an empty
allowed region ends and stays finite."""

import warnings

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import _jit
from fastparticles.kernels import collisions
from helpers import force_generic

METHODS = fp.methods()
FUSED = ["euler", "symplectic_euler"]
G = np.array([0.4, -0.3, -9.7])


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        yield


def wedge_normals(opening_deg):
    """Two planes through the y axis whose allowed region (above both) is a
    wedge of the given opening angle: N = (+-cos(a/2), 0, sin(a/2))."""
    h = np.radians(opening_deg) / 2
    return [(np.cos(h), 0.0, np.sin(h)), (-np.cos(h), 0.0, np.sin(h))]


def setup(kind, rng, n=300):
    """Planes (point, normal) and particles thrown at the corner or edge."""
    if kind == "box":
        lo, hi = np.array([-0.3, 0.1, 0.2]), np.array([0.9, 0.7, 1.1])
        planes = []
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1.0
            planes += [(lo, e), (hi, -e)]
        mid = (lo + hi) / 2
        x = mid + 0.1 * rng.uniform(-1, 1, (n, 3))
        # Each particle is aimed at one of the 8 corners, fast enough to get there.
        corners = lo + (hi - lo) * rng.integers(0, 2, (n, 3))
        v = 12.0 * (corners - x) + 0.3 * rng.normal(size=(n, 3))
        return planes, x, v
    normals = {"wedge60": wedge_normals(60.0), "wedge20": wedge_normals(20.0),
               "tilted": [(1.0, 0.0, 0.1), (-1.0, 0.0, 0.1)]}[kind]
    apex = np.array([0.2, -0.1, 0.3])
    planes = [(apex, np.array(nrm)) for nrm in normals]
    x = apex + np.column_stack([0.02 * rng.uniform(-1, 1, n), rng.uniform(-1, 1, n),
                                0.05 + 0.3 * rng.random(n)])
    v = np.column_stack([rng.normal(0, 3.0, n), rng.normal(0, 1.0, n), -4.0 - rng.random(n)])
    return planes, x, v


def scene(planes, x, v, path, dtype=np.float64, kr=(0.8, 0.3), mu=(0.25, 0.0), g=G):
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, v=v, mass=0.6)
    if g is not None:
        s.add(fp.Gravity(tuple(g)))
    for j, (p, nrm) in enumerate(planes):
        s.add(fp.Plane(point=p, normal=nrm, restitution=kr[j % 2], friction=mu[j % 2]))
    return force_generic(s) if path == "generic" else s


def unit(nrm):
    nrm = np.asarray(nrm, float)
    return nrm / np.linalg.norm(nrm)


def worst(s, planes):
    """min over particles and planes of N.(x - P) / tol, tol a few ulps of the
    magnitudes involved (>= -1 passes; a point exactly on a plane through
    the origin, 0 / 0, passes; NaN fails)."""
    eps = np.finfo(s.x.dtype).eps
    x = s.x.astype(np.float64)
    w = [np.inf]
    for p, nrm in planes:
        d = (x - p) @ unit(nrm)
        tol = 32 * eps * (np.abs(x).sum(axis=1) + np.abs(p).sum())
        with np.errstate(divide="ignore", invalid="ignore"):
            w.append(np.where(d >= 0, 0.0, d / tol).min())
    return float(np.min(w))


def paths(method):
    return ["fused", "generic"] if method in FUSED else ["generic"]


CASES = [(m, p) for m in METHODS for p in paths(m)]


@pytest.mark.parametrize("kind", ["wedge60", "tilted", "box", "wedge20"])
@pytest.mark.parametrize("method, path", CASES)
def test_every_particle_on_the_allowed_side_after_every_step(kind, method, path):
    rng = np.random.default_rng(11)
    planes, x, v = setup(kind, rng)
    s = scene(planes, x, v, path)
    if path == "fused":
        assert s.plan(method).stages[-1] == f"fused_{method}"
    hits = 0
    for _ in range(60):
        s.step(2e-3, n=1, method=method)
        assert worst(s, planes) >= -1.0
        # Count particles touching two planes at once (the case under test).
        x = s.x
        touch = sum((np.abs((x - p) @ unit(nrm)) < 1e-9) for p, nrm in planes)
        hits += int((touch >= 2).sum())
    assert hits > 0  # the scene does put particles in corners
    assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))


@pytest.mark.parametrize("path", ["fused", "generic"])
def test_wedge_float32(path):
    rng = np.random.default_rng(5)
    planes, x, v = setup("wedge20", rng)
    s = scene(planes, x, v, path, dtype=np.float32)
    for _ in range(40):
        s.step(2e-3, n=1, method="symplectic_euler")
        assert worst(s, planes) >= -1.0
    assert s.x.dtype == np.float32


@pytest.mark.parametrize("kind", ["wedge20", "box"])
@pytest.mark.parametrize("method, path", CASES)
def test_contacts_add_no_energy(kind, method, path):
    """Without gravity, kinetic energy is the total: a run into the corners
    with restitution <= 1 never gains any (beyond rounding)."""
    rng = np.random.default_rng(23)
    planes, x, v = setup(kind, rng)
    s = scene(planes, x, v, path, kr=(1.0, 0.9), mu=(0.0, 0.4), g=None)
    ke = lambda: (s.v.astype(np.float64) ** 2).sum(axis=1)  # noqa: E731
    k0 = ke()
    for _ in range(40):
        s.step(2e-3, n=1, method=method)
        k = ke()
        assert np.all(k <= k0 * (1 + 1e-12) + 1e-300)
        k0 = k
        assert worst(s, planes) >= -1.0


@pytest.mark.parametrize("path", ["fused", "generic"])
def test_rest_in_acute_wedge_apex(path):
    """A particle at rest at the apex of a 20 degree wedge stays there: no
    sinking behind either plane, no creeping, no speed gained."""
    apex = np.array([0.1, 0.2, -0.4])
    planes = [(apex, np.array(nrm)) for nrm in wedge_normals(20.0)]
    s = scene(planes, [apex], [[0.0, 0.0, 0.0]], path, g=(0.0, 0.0, -9.7))
    for _ in range(200):
        s.step(1e-3, n=1, method="symplectic_euler")
        assert worst(s, planes) >= -1.0
    np.testing.assert_allclose(s.x[0], apex, atol=1e-12)
    assert np.linalg.norm(s.v[0]) <= 2 * 9.7 * 1e-3


def test_corner_kernel_is_exact_projection():
    """``collisions.corner`` puts a point behind both planes of a wedge on the
    nearest point of the allowed region (closed form: the edge when the
    point is in the edge's normal cone) and leaves no inward velocity."""
    nrm = np.array(wedge_normals(40.0))
    pp = np.zeros((2, 3))
    q = np.array([0.01, 0.3, -0.5])  # below the apex: both planes violated
    xs = q.reshape(3, 1).copy()
    vs = np.array([[0.2], [0.1], [-1.0]])
    X, Y, Z = xs
    VX, VY, VZ = vs
    collisions.corner(X, Y, Z, VX, VY, VZ, 0, pp, nrm)
    np.testing.assert_allclose(xs[:, 0], [0.0, 0.3, 0.0], atol=1e-15)  # onto the y axis
    np.testing.assert_allclose(vs[:, 0], [0.0, 0.1, 0.0], atol=1e-15)


@pytest.mark.parametrize("method, path", CASES)
def test_empty_allowed_region_ends_finite(method, path):
    """Two planes facing apart that do not overlap (z >= 1 and z <= 0): no
    position satisfies both.  Each step still ends (bounded work) and the
    state stays finite: the particle is left where the planes applied in
    order put it, on the last plane's side."""
    planes = [(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])),
              (np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]))]
    rng = np.random.default_rng(2)
    x = rng.random((20, 3))
    s = scene(planes, x, np.zeros((20, 3)), path)
    for _ in range(20):
        s.step(1e-3, n=1, method=method)
        assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))
        assert np.all(s.x[:, 2] <= 0.0)  # the last plane's side


def test_single_plane_unchanged_by_the_corner_pass():
    """With one plane the corner pass never runs; with two planes a particle
    that meets one at a time gets the in-order result bit for bit: the
    corner pass leaves points on the allowed side alone."""
    pp = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0]])
    pn = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    rng = np.random.default_rng(4)
    xs = rng.random((3, 50))
    vs = rng.normal(size=(3, 50))
    a = (xs.copy(), vs.copy())
    for i in range(50):
        collisions.corner(a[0][0], a[0][1], a[0][2], a[1][0], a[1][1], a[1][2], i, pp, pn)
    assert a[0].tobytes() == xs.tobytes() and a[1].tobytes() == vs.tobytes()


@pytest.mark.parametrize("mode", ["serial", "parallel"])
def test_corner_same_in_serial_and_parallel_kernels(mode, monkeypatch):
    rng = np.random.default_rng(9)
    planes, x, v = setup("box", rng, n=200)
    ref = scene(planes, x, v, "generic")
    ref.step(2e-3, n=30, method="euler")
    monkeypatch.setattr(_jit, "FORCE", mode)
    s = scene(planes, x, v, "generic")
    s.step(2e-3, n=30, method="euler")
    assert s.x.tobytes() == ref.x.tobytes() and s.v.tobytes() == ref.v.tobytes()


@pytest.mark.parametrize("kind", ["box", "wedge20"])
@pytest.mark.parametrize("method", FUSED)
def test_fused_and_generic_paths_agree_in_corners(kind, method):
    """The fused kernels and collisions.planes run the same corner code: the
    same bits (n = 700 spans two fused blocks)."""
    rng = np.random.default_rng(31)
    planes, x, v = setup(kind, rng, n=700)
    a, b = scene(planes, x, v, "fused"), scene(planes, x, v, "generic")
    for s in (a, b):
        s.step(2e-3, n=50, method=method)
    assert a.x.tobytes() == b.x.tobytes() and a.v.tobytes() == b.v.tobytes()


# -- apexes through the origin: the nearest point is (about) 0 ------------------
def funnel_planes():
    """Three planes through the origin whose allowed region is a cone with
    its apex at the origin (normals tilted 64 degrees from +z, 120 degrees
    apart in azimuth, roughly)."""
    return [(np.zeros(3), unit((0.9 * np.cos(a), 0.9 * np.sin(a), 0.44)))
            for a in (0.0, 2.1, 4.2)]


def acute_wedge_planes():
    """A very acute V through the y axis: opening about 20 degrees."""
    return [(np.zeros(3), np.array((sg * np.sin(1.4), 0.0, np.cos(1.4)))) for sg in (1, -1)]


def drop(planes, x, kr, g=(0.0, 0.0, -9.81), v=None):
    s = fp.Scene()
    x = np.atleast_2d(x)
    s.add_particles(x, v=np.zeros_like(x) if v is None else v, mass=0.7)
    if g is not None:
        s.add(fp.Gravity(g))
    for p, nrm in planes:
        s.add(fp.Plane(point=p, normal=nrm, restitution=kr, friction=0.0))
    return s


@pytest.mark.parametrize("method", METHODS)
def test_funnel_apex_at_origin_every_step(method):
    """A particle dropped into a 3-plane funnel with its apex at the origin
    (restitution 0) ends at the apex, where the scale ``|x|`` of the
    rounding tolerance goes to 0: after every step it is on the allowed
    side of all three planes within a few ulps of its own magnitude."""
    planes = funnel_planes()
    s = drop(planes, [0.01, 0.02, 0.3], 0.0)
    for _ in range(300):
        s.step(2e-3, n=1, method=method)
        assert worst(s, planes) >= -1.0
    # The only allowed point below every start height reached at rest: the apex.
    assert np.abs(s.x[0]).max() < 1e-6


@pytest.mark.parametrize("method", METHODS)
def test_acute_wedge_apex_at_origin_every_step(method):
    """A particle dropped into a 20 degree V whose edge is the y axis
    (restitution 0.8, steps of 1 cm of free fall and more): on the allowed
    side after every step, within a few ulps of its own magnitude."""
    planes = acute_wedge_planes()
    s = drop(planes, [0.0, 0.0, 0.5], 0.8)
    for _ in range(300):
        s.step(1e-2, n=1, method=method)
        assert worst(s, planes) >= -1.0


@pytest.mark.parametrize("kr", [1.0, 0.8])
@pytest.mark.parametrize("method", METHODS)
def test_acute_wedge_contacts_add_no_energy(method, kr):
    """Without gravity kinetic energy is the total: particles thrown into the
    20 degree V through the origin (restitution <= 1) never gain speed."""
    planes = acute_wedge_planes()
    rng = np.random.default_rng(17)
    n = 200
    x = np.column_stack([rng.uniform(-0.01, 0.01, n), rng.uniform(-1, 1, n),
                         0.1 + 0.2 * rng.random(n)])
    v = np.column_stack([rng.normal(0, 1.0, n), rng.normal(0, 0.5, n), -3.0 - rng.random(n)])
    s = drop(planes, x, kr, g=None, v=v)
    k0 = (s.v ** 2).sum(axis=1)
    for _ in range(100):
        s.step(1e-2, n=1, method=method)
        k = (s.v ** 2).sum(axis=1)
        assert np.all(k <= k0 * (1 + 1e-12) + 1e-300)
        k0 = k
        assert worst(s, planes) >= -1.0


def test_rk45_acute_wedge_under_gravity_gains_no_energy():
    """rk45 resolves impacts inside the step: 200 particles bouncing
    elastically in the 20 degree V under gravity keep kinetic plus potential
    energy (no growth beyond rounding, no blow-up) and stay on the allowed
    side."""
    planes = acute_wedge_planes()
    rng = np.random.default_rng(3)
    n = 200
    x = np.column_stack([rng.uniform(-0.02, 0.02, n), rng.uniform(-1, 1, n),
                         0.3 + 0.3 * rng.random(n)])
    g = 9.81
    s = drop(planes, x, 1.0)
    energy = lambda: 0.5 * (s.v ** 2).sum(axis=1) + g * s.x[:, 2]  # noqa: E731
    e0 = energy()
    for _ in range(100):
        s.step(1e-2, n=1, method="rk45")
        assert np.all(energy() <= e0 + 1e-9 * (1 + np.abs(e0)))
        assert worst(s, planes) >= -1.0


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_corner_kernel_lands_in_any_nonempty_region(dtype):
    """``collisions.corner`` on random sets of 2 to 6 planes whose allowed
    region is not empty (each plane put at or below a chosen point z0;
    half the sets have every plane through z0 = 0, a cone with its apex at
    the origin; a third are narrow funnels), from random points at distances
    of 1e-8 to 10 times the scale, scales 1e-4 to 1e3 m: the new position is
    on the allowed side of every plane within a few ulps of its own
    magnitudes, and the speed never grows."""
    rng = np.random.default_rng(41)
    eps = np.finfo(dtype).eps
    for t in range(1500):
        n = int(rng.integers(2, 7))
        nrm = rng.normal(size=(n, 3))
        if t % 3 == 0:
            nrm[:, 2] = np.abs(nrm[:, 2]) * rng.uniform(2, 200)
        nrm = (nrm / np.linalg.norm(nrm, axis=1)[:, None]).astype(dtype)
        scale = 10.0 ** int(rng.integers(-4, 4))
        z0 = rng.normal(size=3) * scale * (t % 2)
        depth = rng.random((n, 1)) * scale * (rng.random((n, 1)) < 0.5)
        pp = (z0 - nrm * depth).astype(dtype)
        q = z0 + rng.normal(size=3) * scale * 10.0 ** rng.uniform(-8 if dtype == np.float64 else -4, 1)
        xs = q.astype(dtype).reshape(3, 1).copy()
        vs = rng.normal(size=(3, 1)).astype(dtype)
        v0 = vs.astype(np.float64)[:, 0].copy()
        collisions.corner(xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], 0, pp, nrm)
        x = xs.astype(np.float64)[:, 0]
        d = np.einsum("ij,ij->i", nrm.astype(np.float64), x - pp)
        tol = 32 * eps * (np.abs(x).sum() + np.abs(pp.astype(np.float64)).sum(axis=1))
        assert np.all(d >= -tol), (t, (d / np.maximum(tol, 1e-300)).min())
        speed = np.linalg.norm(vs.astype(np.float64)[:, 0])
        assert speed <= np.linalg.norm(v0) * (1 + 8 * eps), t
