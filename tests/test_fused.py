"""The time-fused explicit kernels against the generic step-by-step path.

The fused path must give the same values (``np.array_equal``) as taking the
same steps one at a time through ``plan.derivative``, the integrator's
``step`` and ``plan.after_step``: for each fused method, with and without
drag, with 0, 1 and several planes (one tilted), with pins, in float32 and
float64, with the serial and the parallel kernels.
"""

import numpy as np
import pytest
from tiers import F32_SLOW

import fastparticles as fp
from fastparticles import _jit, methods
from fastparticles.kernels import fused
from fastparticles.scene import state_of

FUSED = [m for m in methods.names() if methods.get(m).fused_flag is not None]

PLANES = {
    0: [],
    1: [fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.5, friction=0.3)],
    3: [fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.5, friction=0.3),
        fp.Plane(point=(-0.2, 0, 0), normal=(1, 0, 0.3), restitution=0.9, friction=0.0),
        fp.Plane(point=(1.2, 0, 0), normal=(-1, 0.2, 0), restitution=0.0, friction=1.0)],
}


def make_scene(dtype, n, drag, planes, pins, gravity=True, mass=None):
    rng = np.random.default_rng(7)
    s = fp.Scene(dtype=dtype)
    x = rng.random((n, 3)) * [1.4, 1.0, 0.6] - [0.2, 0, 0]
    if pins:  # some pinned particles sit below the ground: planes leave them there
        x[0:n:74, 2] = -0.05
    v = rng.normal(size=(n, 3)) * [1.0, 1.0, 2.0]
    m = rng.uniform(0.5, 2.0, n)
    s.add_particles(x, v=v, mass=m if mass is None else mass)
    if gravity:
        s.add(fp.Gravity((0.3, 0.0, -9.81)))
    if drag:
        s.add(fp.Drag(k=0.7))
    for p in PLANES[planes]:
        s.add(p)
    if pins:
        s.pin(np.arange(0, n, 37))
    return s


def generic(scene, method, dt, n):
    """The same steps, one at a time, through the generic path."""
    plan = scene.plan(method)
    st = state_of(scene)
    integ = methods.get(method)
    system = methods.ParticleSystem(plan, st.f)
    t0 = st.t
    for i in range(n):
        system.before_step(st)
        integ.step(system, st, t0 + i * dt, dt)
        system.after_step(st, dt, integ.contact_drift * dt)
    st.t = t0 + n * dt


@pytest.fixture(params=["serial", "parallel"])
def kernels(request, monkeypatch):
    monkeypatch.setattr(_jit, "FORCE", request.param)
    return request.param


@pytest.mark.parametrize("method", FUSED)
@pytest.mark.parametrize("dtype", [np.float64, F32_SLOW])
@pytest.mark.parametrize("drag", [False, True])
@pytest.mark.parametrize("planes", [0, 1, 3])
@pytest.mark.parametrize("pins", [False, True])
def test_fused_equals_generic(kernels, method, dtype, drag, planes, pins):
    # 1300 particles: two full cache blocks and a partial one.
    n, dt, steps = 1300, 5e-3, 120
    a = make_scene(dtype, n, drag, planes, pins)
    b = make_scene(dtype, n, drag, planes, pins)
    assert a.plan(method).stages[-1] == f"fused_{method}"
    a.step(dt, n=steps, method=method)
    generic(b, method, dt, steps)
    assert a.x.dtype == dtype and a.v.dtype == dtype
    assert np.array_equal(a.x, b.x)
    assert np.array_equal(a.v, b.v)
    assert a.t == b.t
    if planes:  # the scene exercised contacts: some particles rest on the ground
        assert np.any(np.abs(a.x[:, 2]) < 1e-6)
    if pins:
        x0 = make_scene(dtype, n, drag, planes, pins).x
        assert np.array_equal(a.x[a.pinned], x0[a.pinned])


@pytest.mark.parametrize("method", FUSED)
@pytest.mark.parametrize("dtype", [np.float64, F32_SLOW])
@pytest.mark.parametrize("drag", [False, True])
@pytest.mark.parametrize("planes", [1, 3])
def test_fused_uniform_mass_equals_generic(kernels, method, dtype, drag, planes):
    # One mass for all: the blocks take the scalar-mass lane loop, except the
    # one holding the pinned particles (the per-particle loop); both must
    # equal the generic path.
    n, dt, steps = 1300, 5e-3, 120
    scenes = []
    for _ in range(2):
        s = make_scene(dtype, n, drag, planes, False, mass=1.5)
        s.pin([1100, 1250])
        scenes.append(s)
    a, b = scenes
    assert np.all(a.plan(method).mass == dtype(1.5))
    a.step(dt, n=steps, method=method)
    generic(b, method, dt, steps)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    assert np.any(np.abs(a.x[:, 2]) < 1e-6)


@pytest.mark.parametrize("method", FUSED)
@pytest.mark.parametrize("uniform", [False, True])
def test_fused_contact_test_counts_nan_as_contact(kernels, method, uniform):
    # collide_one treats d = NaN as contact (not d > 0); the per-block test
    # that decides whether to run the collision pass must agree, or a block
    # with a NaN position would skip the pass that the generic path runs.
    scenes = []
    for _ in range(2):
        s = make_scene(np.float64, 600, True, 1, False, mass=1.0 if uniform else None)
        s.x[:, 2] += 1.0                       # all well above the ground
        st = state_of(s)
        st.xs[0, 5] = np.nan                   # x NaN, z above the plane
        st.vs[2, 5] = -3.0                     # moving towards it
        scenes.append(s)
    a, b = scenes
    a.step(1e-3, n=3, method=method, check_every=0)  # the guard would refuse NaN
    generic(b, method, 1e-3, 3)
    np.testing.assert_array_equal(a.x, b.x)   # NaN == NaN here
    np.testing.assert_array_equal(a.v, b.v)


@pytest.mark.parametrize("method", FUSED)
def test_fused_without_gravity(method):
    a = make_scene(np.float64, 600, True, 1, False, gravity=False)
    b = make_scene(np.float64, 600, True, 1, False, gravity=False)
    a.step(1e-2, n=50, method=method)
    generic(b, method, 1e-2, 50)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("method,parity", [("euler", -1), ("symplectic_euler", 1)])
def test_fused_free_fall_closed_form(dtype, method, parity):
    # x_n = x0 + n h v0 + G h^2 n(n +- 1)/2 (docs/numerics.md), for every particle.
    rng = np.random.default_rng(3)
    n, h, steps = 700, 1e-3, 200
    x0 = rng.random((n, 3))
    v0 = rng.normal(size=(n, 3))
    g = np.array([0.5, -1.0, -9.81])
    s = fp.Scene(dtype=dtype)
    s.add_particles(x0, v=v0, mass=2.0)
    s.add(fp.Gravity(g))
    s.step(h, n=steps, method=method)
    expect = x0 + steps * h * v0 + g * h * h * steps * (steps + parity) / 2
    tol = 1e-10 if dtype == np.float64 else 2e-4
    np.testing.assert_allclose(s.x, expect, rtol=0, atol=tol)
    np.testing.assert_allclose(s.v, v0 + steps * h * g, rtol=0, atol=tol * 10)


def test_block_size_is_cache_sized():
    # The kernel's speed depends on a block of 8 rows staying in L1.
    assert 8 * fused.BLOCK * 8 <= 48 * 1024


# -- coupled particles: one-pass derivative and one-pass update + planes -----

def cloth_scene(dtype, drag=True, planes=1, uniform=True, shape=(23, 31)):
    from fastparticles import builders

    s = fp.Scene(dtype=dtype)
    x, structural, shear, corners = builders.cloth(shape, spacing=0.05, origin=(0, 0, 0.02))
    rng = np.random.default_rng(11)
    x = x + rng.normal(scale=0.01, size=x.shape)
    s.add_particles(x, v=rng.normal(scale=0.3, size=x.shape) - [0, 0, 0.5],
                    mass=rng.uniform(0.01, 0.03, x.shape[0]))
    ks = 200.0 if uniform else rng.uniform(100, 300, structural.shape[0])
    s.add(fp.Springs(structural, ks=ks, kd=0.05))
    s.add(fp.Springs(shear, ks=50.0, kd=0.02, rest=0.06))
    s.pin(corners[:2])
    s.add(fp.Gravity((0.0, 0.0, -9.81)))
    if drag:
        s.add(fp.Drag(k=0.001))
    for p in PLANES[planes]:
        s.add(p)
    return s


def generic_stages(scene, method, dt, n):
    """The generic path with the derivative as separate stages."""
    plan = scene.plan(method)
    plan.derivative = plan.derivative_stages
    generic(scene, method, dt, n)


def naive_derivative(scene):
    """Plain NumPy: gravity, drag and springs with np.add.at, then f/m."""
    plan = scene.plan()
    x = scene.x.astype(np.float64)
    v = scene.v.astype(np.float64)
    m = scene.mass.astype(np.float64)
    f = np.zeros_like(x)
    if plan.gravity is not None:
        f += m[:, None] * np.array(plan.gravity, np.float64)
    if plan.drag is not None:
        f -= float(plan.drag) * v
    s = plan.springs
    a, b = s.a, s.b
    l = x[a] - x[b]
    length = np.linalg.norm(l, axis=1)
    dv = v[a] - v[b]
    mag = s.ks * (length - s.rest) + s.kd * np.sum(dv * l, axis=1) / length
    fa = -(mag / length)[:, None] * l
    np.add.at(f, a, fa)
    np.add.at(f, b, -fa)
    return f, f * scene.inv_mass.astype(np.float64)[:, None]


@pytest.mark.parametrize("dtype", [np.float64, F32_SLOW])
@pytest.mark.parametrize("drag", [False, True])
@pytest.mark.parametrize("uniform", [False, True])
def test_one_pass_derivative(kernels, dtype, drag, uniform):
    s = cloth_scene(dtype, drag=drag, uniform=uniform)
    plan = s.plan()
    st = state_of(s)
    f1, a1 = np.zeros_like(st.xs), np.zeros_like(st.xs)
    f2, a2 = np.zeros_like(st.xs), np.zeros_like(st.xs)
    plan.derivative(st.xs, st.vs, 0.0, f1, a1)
    plan.derivative_stages(st.xs, st.vs, 0.0, f2, a2)
    assert f1.dtype == dtype and a1.dtype == dtype
    assert np.array_equal(f1, f2) and np.array_equal(a1, a2)
    f_ref, a_ref = naive_derivative(s)
    tol = 1e-9 if dtype == np.float64 else 2e-3
    scale = np.abs(f_ref).max()
    np.testing.assert_allclose(f1.T, f_ref, rtol=0, atol=tol * scale)
    np.testing.assert_allclose(a1.T, a_ref, rtol=0, atol=tol * np.abs(a_ref).max())


@pytest.mark.parametrize("method", FUSED)
@pytest.mark.parametrize("dtype", [np.float64, F32_SLOW])
@pytest.mark.parametrize("planes", [0, 1, 3])
def test_coupled_step_equals_generic(kernels, method, dtype, planes):
    a = cloth_scene(dtype, planes=planes)
    b = cloth_scene(dtype, planes=planes)
    a.step(5e-4, n=150, method=method)
    generic_stages(b, method, 5e-4, 150)
    assert a.x.dtype == dtype
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    if planes:
        assert np.any(a.x[:, 2] <= 1e-6)  # the cloth reached the ground
