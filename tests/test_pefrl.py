"""PEFRL (Omelyan, Mryglod & Folk 2002): the composition against the
published parameters, a step against a plain NumPy reference, four force
evaluations per step at the drifts' times, symplectic energy behaviour,
time reversibility, its stability limits from the composition, the documented
first order under drag, and a force that raises leaving the step's start.
(Its fourth order is measured in test_integrators.py.)"""

import numba
import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods
from fastparticles.scene import state_of

import naive_integrators as naive
from test_integrators import anchored_oscillator, measured_order, network, pair_exact, pair_scene

M = methods.get("pefrl")
# Omelyan, Mryglod & Folk, Comput. Phys. Commun. 146 (2002) 188, eq. 20
XI, LAM, CHI = 0.1786178958448091, -0.2123418310626054, -0.06626458266981849


def composition():
    drifts = [XI, CHI, 1 - 2 * (CHI + XI), CHI, XI]
    kicks = [(1 - 2 * LAM) / 2, LAM, LAM, (1 - 2 * LAM) / 2]
    return drifts, kicks


def test_composition_is_the_published_one():
    d, k = composition()
    np.testing.assert_allclose(M.composition[0], d, rtol=1e-15)
    np.testing.assert_allclose(M.composition[1], k, rtol=1e-15)
    assert sum(d) == pytest.approx(1.0, abs=1e-15) and sum(k) == pytest.approx(1.0, abs=1e-15)


def test_step_matches_numpy():
    x, v, mass, pairs, ks, _, rest = network(n=7, seed=3)
    g = np.array([0.3, -0.2, -9.81])
    s = fp.Scene()
    s.add_particles(x, v=v, mass=mass)
    s.add(fp.Gravity(g))
    s.add(fp.Springs(pairs, ks=ks, kd=0.0, rest=rest))
    h = 0.013
    s.step(h, n=5, method="pefrl")
    d, k = composition()
    xx, vv = x.copy(), v.copy()
    for _ in range(5):
        for i in range(4):
            xx = xx + d[i] * h * vv
            vv = vv + k[i] * h * naive.accel(xx, vv, mass, 1 / mass, g, 0.0, pairs, ks,
                                             np.zeros(len(ks)), rest)
        xx = xx + d[4] * h * vv
    np.testing.assert_allclose(s.x, xx, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s.v, vv, rtol=1e-12, atol=1e-12)
    assert s.t == 5 * h or s.t == pytest.approx(5 * h, rel=1e-15)


class Counting(methods.ParticleSystem):
    """A particle system that records the time of each force evaluation."""

    def __init__(self, plan, f):
        super().__init__(plan, f)
        self.times = []

    def accel(self, xs, vs, t, a):
        self.times.append(t)
        super().accel(xs, vs, t, a)


def test_four_evaluations_per_step_at_the_drifts_times():
    s = pair_scene(ks=3.0)
    system = Counting(s.plan(), state_of(s).f)
    t0, h = 0.25, 0.04
    M.step(system, state_of(s), t0, h)
    d, _ = composition()
    expect = t0 + h * np.cumsum(d)[:4]
    np.testing.assert_allclose(system.times, expect, rtol=1e-15)


@numba.njit(cache=True)
def _push(x, v, t):
    return (np.cos(3.0 * t), 0.0, 0.0)


def test_time_dependent_force_keeps_fourth_order():
    # x'' = cos(3 t): x = x0 + v0 t + (1 - cos 3t) / 9; wrong kick times lose the order
    def err(dt):
        s = fp.Scene()
        s.add_particles([[0.2, 0.0, 0.0]], v=[[-0.5, 0.0, 0.0]])
        s.add(fp.ForceField(_push))
        s.run(2.0, dt=dt, method="pefrl")
        return abs(s.x[0, 0] - (0.2 - 0.5 * 2.0 + (1 - np.cos(6.0)) / 9))

    dts = [0.2, 0.1, 0.05, 0.025]
    p = measured_order(dts, [err(dt) for dt in dts])
    assert abs(p - 4) < 0.2, p


def test_energy_error_bounded_over_long_runs():
    # symplectic: the energy error oscillates at O(h^4) and does not drift
    def energy(s, ks=5.0):
        L = np.linalg.norm(s.x[1] - s.x[0])
        return 0.5 * (s.v ** 2).sum() + 0.5 * ks * (L - 1.0) ** 2

    s = pair_scene(ks=5.0)
    e0 = energy(s)
    tr = s.run(200.0, dt=0.1, method="pefrl", record_every=50, record_v=True)
    errs = []
    for x, v in zip(tr.x, tr.v):
        L = np.linalg.norm(x[1] - x[0])
        errs.append(abs(0.5 * (v ** 2).sum() + 0.5 * 5.0 * (L - 1.0) ** 2 - e0))
    errs = np.array(errs[1:])
    assert errs.max() < 1e-3 * e0
    half = len(errs) // 2
    assert errs[half:].max() < 2 * errs[:half].max() + 1e-15  # no secular growth
    r = pair_scene(ks=5.0)
    r.run(200.0, dt=0.1, method="rk4")
    assert abs(energy(r) - e0) > 10 * errs.max()  # rk4 at the same dt drifts


def test_time_reversible():
    x, v, mass, pairs, ks, _, rest = network(n=5, seed=9)
    s = fp.Scene()
    s.add_particles(x, v=v, mass=mass)
    s.add(fp.Springs(pairs, ks=ks, kd=0.0, rest=rest))
    s.step(0.02, n=40, method="pefrl")
    s.v = -s.v
    s.step(0.02, n=40, method="pefrl")
    np.testing.assert_allclose(s.x, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(-s.v, v, rtol=0, atol=1e-12)


# -- stability limits ------------------------------------------------------------------
def _harmonic_limit():
    d, k = composition()

    def trace(y):
        m = np.eye(2)
        for i in range(5):
            m = np.array([[1.0, d[i] * y], [0.0, 1.0]]) @ m
            if i < 4:
                m = np.array([[1.0, 0.0], [-k[i] * y, 1.0]]) @ m
        return abs(np.trace(m))

    assert all(trace(y) < 2 for y in np.linspace(0.1, 2.9, 200))
    lo, hi = 2.9, 3.1
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if trace(mid) <= 2 else (lo, mid)
    return lo


def test_stable_dt_from_the_composition():
    y_i = _harmonic_limit()
    omega = 4.1
    assert anchored_oscillator(omega).stable_dt("pefrl") == pytest.approx(y_i / omega, rel=1e-8)
    # pure damping: v *= prod (1 - k_i c h), |.| <= 1 up to the root of
    # (1 - k1 y)(1 - lam y) = -1 (the factor is a square)
    k1 = (1 - 2 * LAM) / 2
    a, b = k1 * LAM, -(k1 + LAM)
    y_r = (-b - np.sqrt(b * b - 4 * a * 2)) / (2 * a)
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0]], mass=2.0)
    s.add(fp.Drag(3.0))
    assert s.stable_dt("pefrl") == pytest.approx(y_r / 1.5, rel=1e-8)


@pytest.mark.parametrize("factor, bounded", [(0.98, True), (1.02, False)])
def test_stable_below_the_harmonic_limit_only(factor, bounded):
    omega, amp = 3.0, 1e-7
    s = anchored_oscillator(omega, amp)
    dt = factor * _harmonic_limit() / omega
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        tr = s.run(300 * dt, dt=dt, method="pefrl", record_every=1)
    dev = np.abs(tr.x[:, 1, 0] - 1.0)
    if bounded:
        assert dev.max() < 30 * amp
    else:
        assert dev[-10:].max() > 1e3 * amp


# -- velocity-dependent forces: documented first order ----------------------------------
def test_drag_is_first_order():
    # v' = -c v alone: the kicks are Euler steps of the damping (the class
    # docstring), so the error is first order in dt.
    c, v0, t_end = 1.3, 2.0, 1.0

    def err(dt):
        s = fp.Scene()
        s.add_particles([[0.0, 0.0, 0.0]], v=[[v0, 0.0, 0.0]])
        s.add(fp.Drag(c))
        s.run(t_end, dt=dt, method="pefrl")
        return abs(s.v[0, 0] - v0 * np.exp(-c * t_end))

    dts = [0.05, 0.025, 0.0125, 0.00625]
    p = measured_order(dts, [err(dt) for dt in dts])
    assert abs(p - 1) < 0.2, p


# -- planes and failures ----------------------------------------------------------------
@numba.njit(cache=True)
def _raise_late(x, v, t):
    if t > 0.0185:
        raise ValueError("field fails")
    return (0.0, 0.0, -1.0)


def test_a_force_that_raises_leaves_the_start_of_the_step():
    # step 2 (from t = 0.01) evaluates at 0.0118, 0.0111, then 0.0189: raises
    # at its third evaluation, after two kicks and three drifts
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 1.0]], v=[[0.4, 0.0, 0.0]])
    s.add(fp.ForceField(_raise_late))
    ref = fp.Scene()
    ref.add_particles([[0.0, 0.0, 1.0]], v=[[0.4, 0.0, 0.0]])
    ref.add(fp.ForceField(_raise_late))
    ref.step(0.01, n=1, method="pefrl")
    with pytest.raises(ValueError, match="field fails"):
        s.step(0.01, n=2, method="pefrl", check_every=0)
    assert s.t == 0.01
    np.testing.assert_array_equal(s.x, ref.x)
    np.testing.assert_array_equal(s.v, ref.v)


@numba.njit(cache=True)
def _swirl(x, t):
    return (-x[1], x[0], 0.0)


def test_tracers_are_refused_and_dop853_steps_them():
    tr = fp.Tracers([[1.0, 0.0, 0.0]], field=_swirl)
    with pytest.raises(ValueError, match="pefrl"):
        tr.step(0.1, method="pefrl")
    assert tr.t == 0.0
    tr.step(0.5, n=3, method="dop853", rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(tr.x[0], [np.cos(1.5), np.sin(1.5), 0.0], atol=1e-9)
