"""Explicit integrators: convergence orders, stability limits, the registry,
and each step against a plain NumPy reference."""

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods
from fastparticles.kernels import rk as krk
from fastparticles.scene import state_of

import naive_integrators as naive

G = np.array([0.0, 0.0, -9.81])
FIXED = [("euler", 1), ("symplectic_euler", 1), ("midpoint", 2), ("rk4", 4), ("verlet", 2),
         ("implicit_euler", 1)]


# -- problems with closed forms -------------------------------------------------
def drag_scene(k=2.0, m=1.0):
    s = fp.Scene()
    x0 = np.array([[0.0, 0.0, 1.0], [1.0, -1.0, 0.0]])
    v0 = np.array([[3.0, 0.0, 5.0], [-1.0, 2.0, 0.5]])
    s.add_particles(x0, v=v0, mass=m)
    s.add(fp.Gravity(G))
    s.add(fp.Drag(k))
    return s, x0, v0


def drag_exact(x0, v0, t, k=2.0, m=1.0):
    tau = m / k
    vinf = tau * G
    return x0 + vinf * t + tau * (v0 - vinf) * (1 - np.exp(-t / tau))


def pair_scene(ks=4.0, m=1.0, stretch=0.2, v_rel=0.5):
    """Two equal masses on an undamped spring along x, rest length 1."""
    s = fp.Scene()
    x0 = np.array([[-(1 + stretch) / 2, 0.0, 0.0], [(1 + stretch) / 2, 0.0, 0.0]])
    v0 = np.array([[-v_rel / 2, 0.0, 0.0], [v_rel / 2, 0.0, 0.0]])
    s.add_particles(x0, v=v0, mass=m)
    s.add(fp.Springs([[0, 1]], ks=ks, kd=0.0, rest=1.0))
    return s


def pair_exact(t, ks=4.0, m=1.0, stretch=0.2, v_rel=0.5):
    w = np.sqrt(2 * ks / m)  # reduced mass m/2
    L = 1 + stretch * np.cos(w * t) + v_rel / w * np.sin(w * t)
    return np.array([[-L / 2, 0, 0], [L / 2, 0, 0]])


def measured_order(dts, errs):
    return np.polyfit(np.log(dts), np.log(errs), 1)[0]


# -- convergence ------------------------------------------------------------------
@pytest.mark.parametrize("method,order", FIXED)
def test_order_drag_projectile(method, order):
    t_end = 1.0
    dts = [0.1, 0.05, 0.025, 0.0125] if order < 4 else [0.2, 0.1, 0.05, 0.025]
    errs = []
    for dt in dts:
        s, x0, v0 = drag_scene()
        s.run(t_end, dt=dt, method=method)
        errs.append(np.abs(s.x - drag_exact(x0, v0, t_end)).max())
    p = measured_order(dts, errs)
    assert abs(p - order) < 0.3, (method, p, errs)


@pytest.mark.parametrize("method,order", FIXED)
def test_order_spring_pair(method, order):
    t_end = 2.0
    dts = [0.04, 0.02, 0.01, 0.005]
    errs = []
    for dt in dts:
        s = pair_scene()
        s.run(t_end, dt=dt, method=method)
        errs.append(np.abs(s.x - pair_exact(t_end)).max())
    p = measured_order(dts, errs)
    assert abs(p - order) < 0.3, (method, p, errs)


def fixed_steps_error(s, method, dt, t_end, exact):
    """The largest error against ``exact(t)`` over ``round(t_end / dt)``
    fixed steps of ``method`` (an adaptive method's higher-order solution
    without error control), taken as the fixed-step driver takes them.  The
    largest over the run, not at one time: at one time the leading error term
    of an oscillation may happen to be near a zero."""
    m = methods.get(method)
    system, st = methods.ParticleSystem(s.plan(), state_of(s).f), state_of(s)
    err = 0.0
    for i in range(int(round(t_end / dt))):
        m._generic_step(system, st, i * dt, dt)
        st.t = (i + 1) * dt
        err = max(err, np.abs(s.x - exact(st.t)).max())
    return err


@pytest.mark.parametrize("method,order,dts", [
    ("dop853", 8, [0.25, 0.2, 0.16, 0.125]),
    ("pefrl", 4, [0.1, 0.05, 0.025, 0.0125]),
    ("rk45", 5, [0.0625, 0.05, 0.04, 0.03125]),
])
def test_order_high_order_fixed_steps(method, order, dts):
    # the undamped spring pair (ks = 3, not the default) over t = 4: the
    # global error against the step
    errs = [fixed_steps_error(pair_scene(ks=3.0), method, dt, 4.0,
                              lambda t: pair_exact(t, ks=3.0)) for dt in dts]
    p = measured_order(dts, errs)
    assert abs(p - order) < 0.2, (method, p, errs)


def test_order_pefrl_spring_pair_through_run():
    dts = [0.1, 0.05, 0.025, 0.0125]
    errs = []
    for dt in dts:
        s = pair_scene(ks=5.0, stretch=0.3)
        s.run(3.0, dt=dt, method="pefrl")
        errs.append(np.abs(s.x - pair_exact(3.0, ks=5.0, stretch=0.3)).max())
    p = measured_order(dts, errs)
    assert abs(p - 4) < 0.2, (p, errs)


def test_order_dop853_adaptive_error_against_steps():
    # tight tolerances: the global error falls as steps^-8 (loosely: the
    # controller's steps are not uniform)
    errs, steps = [], []
    for rtol in [1e-6, 1e-8, 1e-10, 1e-12]:
        s = pair_scene(ks=2.0)
        tr = s.run(20.0, method="dop853", rtol=rtol, atol=rtol * 1e-2)
        errs.append(np.abs(s.x - pair_exact(20.0, ks=2.0)).max())
        steps.append(tr.steps)
    p = -measured_order(steps, errs)
    assert abs(p - 8) < 0.6, (p, steps, errs)


# -- stability limits ------------------------------------------------------------
def anchored_oscillator(omega, amp=1e-7):
    """A unit mass on a spring to a pinned anchor: omega^2 = ks / m."""
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [1.0 + amp, 0.0, 0.0]])
    s.pin([0])
    s.add(fp.Springs([[0, 1]], ks=omega ** 2, kd=0.0, rest=1.0))
    return s


@pytest.mark.parametrize("method,limit", [("symplectic_euler", 2.0), ("verlet", 2.0),
                                          ("rk4", 2 * np.sqrt(2)), ("pefrl", 2.9894495)])
def test_stability_limit(method, limit):
    amp, omega = 1e-7, 3.0
    below = anchored_oscillator(omega, amp)
    tr = below.run(400 * 0.98 * limit / omega, dt=0.98 * limit / omega, method=method,
                   record_every=1)
    dev = np.abs(tr.x[:, 1, 0] - 1.0)
    assert dev.max() < 10 * amp  # bounded (symplectic: ~ amp / sqrt(1 - y^2/4) = 5 amp)
    above = anchored_oscillator(omega, amp)
    tr = above.run(60 * 1.02 * limit / omega, dt=1.02 * limit / omega, method=method,
                   record_every=1)
    dev = np.abs(tr.x[:, 1, 0] - 1.0)
    assert dev[-10:].max() > 1e3 * amp  # grows geometrically just past the limit


def test_rk4_is_slightly_dissipative_below_its_limit():
    # |R(i y)|^2 = 1 - y^6/72 + y^8/576 < 1 for 0 < y < 2 sqrt 2
    y = 1.0
    s = anchored_oscillator(1.0, 1e-3)
    s.run(1000 * y, dt=y, method="rk4")
    r = abs(1 - y ** 2 / 2 + y ** 4 / 24 + 1j * (y - y ** 3 / 6))
    # the amplitude of the mode shrinks by |R| a step
    dev = np.hypot(s.x[1, 0] - 1.0, s.v[1, 0])
    assert dev == pytest.approx(1e-3 * r ** 1000, rel=1e-3)


# -- steps against NumPy references -------------------------------------------------
def network(n=6, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    v = rng.normal(size=(n, 3))
    pairs = np.array([[i, j] for i in range(n) for j in range(i + 1, n) if (i + j) % 3])
    m = len(pairs)
    ks, kd = rng.uniform(1, 5, m), rng.uniform(0, 0.3, m)
    rest = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) * rng.uniform(0.7, 1.3, m)
    mass = rng.uniform(0.5, 2.0, n)
    return x, v, mass, pairs, ks, kd, rest


@pytest.mark.parametrize("method", ["euler", "midpoint", "rk4"])
def test_rk_step_matches_numpy(method):
    x, v, mass, pairs, ks, kd, rest = network()
    s = fp.Scene()
    s.add_particles(x, v=v, mass=mass)
    s.add(fp.Gravity(G))
    s.add(fp.Drag(0.2))
    s.add(fp.Springs(pairs, ks=ks, kd=kd, rest=rest))
    s.step(0.01, n=3, method=method)
    integ = methods.get(method)
    A, b, c = integ.A or ((),), integ.b, integ.c
    n = len(mass)

    def F(t, y):
        xx, vv = y[:3 * n].reshape(n, 3), y[3 * n:].reshape(n, 3)
        a = naive.accel(xx, vv, mass, 1 / mass, G, 0.2, pairs, ks, kd, rest)
        return np.concatenate([vv.ravel(), a.ravel()])

    y = np.concatenate([x.ravel(), v.ravel()])
    for i in range(3):
        y = naive.rk_step(F, y, 0.01 * i, 0.01, A, b, c)
    np.testing.assert_allclose(s.x, y[:3 * n].reshape(n, 3), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s.v, y[3 * n:].reshape(n, 3), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("drag", [0.0, 0.4])
def test_verlet_step_matches_numpy(drag):
    x, v, mass, pairs, ks, kd, rest = network()
    kd = kd * (drag > 0)
    s = fp.Scene()
    s.add_particles(x, v=v, mass=mass)
    s.add(fp.Gravity(G))
    if drag:
        s.add(fp.Drag(drag))
    s.add(fp.Springs(pairs, ks=ks, kd=kd, rest=rest))
    h = 0.01
    s.step(h, n=4, method="verlet")

    def a_of(xx, vv):
        return naive.accel(xx, vv, mass, 1 / mass, G, drag, pairs, ks, kd, rest)

    xx, vv = x.copy(), v.copy()
    for _ in range(4):
        a0 = a_of(xx, vv)
        vh = vv + h / 2 * a0
        xx = xx + h * vh
        vv = vh + h / 2 * a_of(xx, vv + h * a0)
    np.testing.assert_allclose(s.x, xx, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s.v, vv, rtol=1e-12, atol=1e-12)


def test_verlet_without_velocity_forces_is_one_evaluation_and_same_bits():
    # The cached a1 must equal a fresh a0 exactly: n steps at once == n calls.
    x, v, mass, pairs, ks, _, rest = network()
    scenes = []
    for _ in range(2):
        s = fp.Scene()
        s.add_particles(x, v=v, mass=mass)
        s.add(fp.Gravity(G))
        s.add(fp.Springs(pairs, ks=ks, kd=0.0, rest=rest))
        scenes.append(s)
    scenes[0].step(0.01, n=10, method="verlet")
    for _ in range(10):
        scenes[1].step(0.01, method="verlet")
    assert np.array_equal(scenes[0].x, scenes[1].x)
    assert np.array_equal(scenes[0].v, scenes[1].v)


def test_generic_euler_matches_fused_bits():
    s1, _, _ = drag_scene()
    s2, _, _ = drag_scene()
    s1.step(1e-3, n=50, method="euler")  # fused (independent particles)
    plan = s2.plan("euler")
    sysm = methods.ParticleSystem(plan, state_of(s2).f)
    assert methods.get("euler").fused_with(sysm)
    for i in range(50):
        methods.get("euler").step(sysm, state_of(s2), i * 1e-3, 1e-3)
    assert np.array_equal(s1.x, s2.x) and np.array_equal(s1.v, s2.v)


def test_combine_matches_numpy():
    rng = np.random.default_rng(0)
    y0, k = rng.normal(size=50), rng.normal(size=(4, 50))
    coef = np.array([0.1, 0.0, -2.0, 0.3])
    out = np.empty(50)
    krk.combine(y0, 0.5, k, coef, 3, out)
    np.testing.assert_allclose(out, y0 + 0.5 * (0.1 * k[0] - 2.0 * k[2]), rtol=1e-14)


def test_error_norm_matches_numpy():
    rng = np.random.default_rng(1)
    y0, y1, k = rng.normal(size=40), rng.normal(size=40), rng.normal(size=(7, 40))
    e = naive.DP_B5 - naive.DP_B4
    got = krk.error_norm(y0, y1, k, e, 0.1, 1e-3, 1e-6, np.empty(krk.BLOCK))
    est = 0.1 * (e @ k)
    ref = np.sqrt(np.mean((est / (1e-6 + 1e-3 * np.maximum(abs(y0), abs(y1)))) ** 2))
    assert got == pytest.approx(ref, rel=1e-13)


def test_float32_scene_stays_float32():
    s = fp.Scene(dtype=np.float32)
    s.add_particles(np.zeros((3, 3)), v=np.ones((3, 3)))
    s.add(fp.Gravity(G))
    s.add(fp.Springs([[0, 1], [1, 2]], ks=10.0, kd=0.1, rest=0.5))
    for m in ["midpoint", "rk4", "verlet", "rk45", "implicit_euler", "dop853", "pefrl"]:
        s.step(1e-3, n=2, method=m)
        assert s.x.dtype == np.float32 and np.all(np.isfinite(s.x))


# -- registry and inputs ---------------------------------------------------------
def test_registry_has_every_method():
    assert fp.methods() == ["euler", "symplectic_euler", "midpoint", "rk4", "verlet", "rk45",
                            "implicit_euler", "dop853", "pefrl"]
    with pytest.raises(ValueError, match="rk45.*implicit_euler|implicit_euler"):
        fp.Scene().step(0.1, method="rk3")


@pytest.mark.parametrize("method", ["midpoint", "rk4", "verlet", "rk45", "implicit_euler",
                                    "dop853", "pefrl"])
def test_planes_and_pins_after_every_method(method):
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.05], [1.0, 0.0, 0.5], [1.0, 0.0, 0.6]])
    s.pin([2])
    s.add(fp.Gravity(G))
    s.add(fp.Springs([[1, 2]], ks=100.0, kd=1.0))
    s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.0))
    s.step(1e-3, n=500, method=method)
    assert s.x[0, 2] >= 0.0 and abs(s.x[0, 2]) < 1e-6  # rests on the ground
    np.testing.assert_array_equal(s.x[2], [1.0, 0.0, 0.6])  # pinned


@pytest.mark.parametrize("kw", [dict(rtol=0.0), dict(rtol=-1e-3), dict(atol=-1.0),
                                dict(rtol=float("nan")), dict(rtol=2.0)])
def test_bad_tolerances_rejected_before_any_change(kw):
    s, _, _ = drag_scene()
    x = s.x.copy()
    with pytest.raises(ValueError, match="tol"):
        s.run(1.0, method="rk45", **kw)
    with pytest.raises(ValueError, match="tol"):
        s.run(1.0, method="dop853", **kw)
    assert np.array_equal(s.x, x) and s.t == 0.0
