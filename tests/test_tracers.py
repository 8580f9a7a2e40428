"""Tracers on a rotating flow field: the notes' integral curves."""

import numba
import numpy as np
import pytest

import fastparticles as fp


@numba.njit
def swirl(x, t):
    return (-x[1], x[0], 0.0)


@numba.njit
def shear(x, t):  # time-dependent: x' = t, so x(t) = x0 + t^2/2
    return (t, 0.0, 0.0)


def ring(n=5):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = np.linspace(0.5, 2.0, n)
    return np.stack([r * np.cos(a), r * np.sin(a), np.arange(n, dtype=float)], axis=1)


def test_euler_spirals_out_by_sqrt_1_plus_h2():
    x0 = ring()
    tr = fp.Tracers(x0, field=swirl)
    h, n = 0.05, 200
    tr.step(h, n=n, method="euler")
    r0 = np.hypot(x0[:, 0], x0[:, 1])
    r = np.hypot(tr.x[:, 0], tr.x[:, 1])
    np.testing.assert_allclose(r / r0, np.sqrt(1 + h * h) ** n, rtol=1e-12)
    np.testing.assert_array_equal(tr.x[:, 2], x0[:, 2])
    assert tr.t == pytest.approx(n * h)


def test_euler_radius_per_step():
    tr = fp.Tracers([[1.0, 0.0, 0.0]], field=swirl)
    traj = tr.run(1.0, dt=0.1, method="euler", record_every=1)
    r = np.hypot(traj.x[:, 0, 0], traj.x[:, 0, 1])
    np.testing.assert_allclose(r[1:] / r[:-1], np.sqrt(1.01), rtol=1e-14)


def test_rk4_stays_on_the_circle():
    x0 = ring()
    tr = fp.Tracers(x0, field=swirl)
    h = 2 * np.pi / 100
    tr.step(h, n=100, method="rk4")  # one full turn
    r0 = np.hypot(x0[:, 0], x0[:, 1])
    r = np.hypot(tr.x[:, 0], tr.x[:, 1])
    # |R(ih)| = 1 - h^6/144 + ...: the radius shrinks by ~7e-10 over the turn
    np.testing.assert_allclose(r / r0, 1.0, atol=2e-9)
    # exactly: each step multiplies x + i y by R(ih), RK4's stability polynomial
    R = 1 + 1j * h - h ** 2 / 2 - 1j * h ** 3 / 6 + h ** 4 / 24
    z = (x0[:, 0] + 1j * x0[:, 1]) * R ** 100
    np.testing.assert_allclose(tr.x[:, 0] + 1j * tr.x[:, 1], z, rtol=1e-12)


@pytest.mark.parametrize("method,order", [("euler", 1), ("midpoint", 2), ("rk4", 4)])
def test_time_dependent_field_order(method, order):
    errs = []
    dts = [0.1, 0.05, 0.025]
    for dt in dts:
        tr = fp.Tracers([[0.0, 0.0, 0.0]], field=shear)
        tr.step(dt, n=int(round(1 / dt)), method=method)
        errs.append(abs(tr.x[0, 0] - 0.5))
    if order >= 2:  # midpoint and rk4 integrate a linear-in-t field exactly
        assert max(errs) < 1e-14
    else:
        p = np.polyfit(np.log(dts), np.log(errs), 1)[0]
        assert abs(p - 1) < 0.3


def test_rk45_tracers_meet_tolerance_and_land_on_times():
    tr = fp.Tracers(ring(), field=swirl)
    traj = tr.run(2 * np.pi, dt=np.pi / 2, method="rk45", record_every=1, rtol=1e-9,
                  atol=1e-12)
    np.testing.assert_allclose(traj.t, np.arange(5) * np.pi / 2, rtol=0, atol=1e-15)
    assert tr.t == 2 * np.pi
    np.testing.assert_allclose(tr.x, ring(), atol=1e-7)


def test_tracer_input_errors():
    with pytest.raises(TypeError, match="field"):
        fp.Tracers([[0.0, 0.0, 0.0]], field=lambda x, t: (0, 0, 0))
    with pytest.raises(ValueError, match="x0"):
        fp.Tracers([[0.0, 0.0]], field=swirl)
    tr = fp.Tracers([[1.0, 0.0, 0.0]], field=swirl)
    for m in ["symplectic_euler", "verlet", "implicit_euler"]:
        with pytest.raises(ValueError, match="tracers use one of euler, midpoint, rk4, rk45"):
            tr.step(0.1, method=m)
    with pytest.raises(ValueError, match="unknown method"):
        tr.step(0.1, method="leapfrog")
    np.testing.assert_array_equal(tr.x, [[1.0, 0.0, 0.0]])
    assert tr.t == 0.0

    @numba.njit
    def wrong(x):
        return (0.0, 0.0, 0.0)

    with pytest.raises(TypeError, match="field: must take"):
        fp.Tracers([[0.0, 0.0, 0.0]], field=wrong)
