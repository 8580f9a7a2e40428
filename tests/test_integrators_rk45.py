"""Adaptive Dormand-Prince 5(4): tolerance, landing on times, the controller
against a plain NumPy implementation of docs/numerics.md, and scipy's RK45."""

import numpy as np
import pytest

import fastparticles as fp
from fastparticles.scene import state_of

import naive_integrators as naive
from test_integrators import drag_exact, drag_scene, pair_exact, pair_scene


def pair_F(ks=4.0):
    def F(t, y):
        x, v = y[:6].reshape(2, 3), y[6:].reshape(2, 3)
        a = naive.accel(x, v, np.ones(2), np.ones(2), None, 0.0, np.array([[0, 1]]),
                        [ks], [0.0], [1.0])
        return np.concatenate([v.ravel(), a.ravel()])
    return F


def test_meets_tolerance_and_tightens():
    errs = []
    rtols = [1e-3, 1e-5, 1e-7, 1e-9]
    for rtol in rtols:
        s = pair_scene()
        s.run(2.0, method="rk45", rtol=rtol, atol=rtol * 1e-2)
        err = np.abs(s.x - pair_exact(2.0)).max()
        assert err < 10 * rtol  # positions are O(1): a global error within 10x rtol
        errs.append(err)
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < errs[0] * 1e-4  # about rtol's six decades, less the order's slack


def test_drag_projectile_meets_tolerance():
    s, x0, v0 = drag_scene()
    s.run(1.5, method="rk45", rtol=1e-9, atol=1e-12)
    assert np.abs(s.x - drag_exact(x0, v0, 1.5)).max() < 1e-8


def test_controller_matches_numpy_reference():
    s = pair_scene()
    tr = s.run(3.0, method="rk45", rtol=1e-7, atol=1e-9)
    y0 = np.concatenate([pair_scene().x.ravel(), pair_scene().v.ravel()])
    y, acc, rej, h = naive.dopri45(pair_F(), 0.0, y0, 3.0, 1e-7, 1e-9)
    assert tr.steps == acc
    assert state_of(s).h == pytest.approx(h, rel=1e-6)  # err^(-1/5) of a cancelling sum
    np.testing.assert_allclose(s.x.ravel(), y[:6], rtol=1e-12, atol=1e-13)


def test_rejections_happen_and_are_handled():
    # A loose start step forced on a stiff-ish spring: the controller must reject,
    # shrink and still meet the tolerance.
    s = pair_scene(ks=400.0)
    state_of(s).h = 0.5
    s.run(1.0, method="rk45", rtol=1e-8, atol=1e-10)
    y0 = np.concatenate([pair_scene(ks=400.0).x.ravel(), pair_scene(ks=400.0).v.ravel()])
    y, acc, rej, _ = naive.dopri45(pair_F(400.0), 0.0, y0, 1.0, 1e-8, 1e-10, h=0.5)
    assert rej > 0
    np.testing.assert_allclose(s.x.ravel(), y[:6], rtol=1e-11, atol=1e-12)
    assert np.abs(s.x - pair_exact(1.0, ks=400.0)).max() < 1e-6


def test_close_to_scipy_rk45():
    from scipy.integrate import solve_ivp

    s = pair_scene()
    tr = s.run(3.0, method="rk45", rtol=1e-6, atol=1e-9)
    y0 = np.concatenate([pair_scene().x.ravel(), pair_scene().v.ravel()])
    sol = solve_ivp(pair_F(), (0, 3.0), y0, method="RK45", rtol=1e-6, atol=1e-9)
    # same tableau and controller: the same number of steps, give or take the last one
    assert abs(tr.steps - (sol.t.size - 1)) <= 2
    np.testing.assert_allclose(s.x.ravel(), sol.y[:6, -1], atol=1e-6)


def test_lands_exactly_on_record_times_and_t_end():
    s = pair_scene()
    tr = s.run(1.0, dt=0.1, method="rk45", record_every=3)
    np.testing.assert_array_equal(tr.t, [0.0, 0.1 * 3, 0.1 * 6, 0.1 * 9, 1.0])
    assert s.t == 1.0
    for t, x in zip(tr.t, tr.x):
        assert np.abs(x - pair_exact(t)).max() < 1e-5


def test_step_size_is_state_and_resumes():
    a, b = pair_scene(), pair_scene()
    a.run(2.0, method="rk45")
    b.run(1.0, method="rk45")
    h = state_of(b).h
    assert h is not None and h > 0
    b.run(2.0, method="rk45")  # continues with the stored step, no new starting step
    assert np.abs(a.x - b.x).max() < 1e-6


def test_step_advances_adaptively_to_n_dt():
    s = pair_scene()
    s.step(0.25, n=4, method="rk45", rtol=1e-9, atol=1e-12)
    assert s.t == 1.0
    assert np.abs(s.x - pair_exact(1.0)).max() < 1e-8


def test_blow_up_raises_and_keeps_last_good_state():
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0]], v=[[1.0, 0.0, 0.0]])

    import numba

    @numba.njit
    def explode(x, v, t):  # finite-time blow-up: x' = x^2-like growth in v
        return (v[0] ** 3 * 1e3, 0.0, 0.0)

    s.add(fp.ForceField(explode))
    with pytest.raises(fp.InstabilityError):
        s.run(10.0, method="rk45")
    assert np.all(np.isfinite(s.x)) and 0 < s.t < 10.0
