"""Adaptive Dormand-Prince 8(5,3), ``dop853``: its tableau against the
published one (scipy's copy), the same accepted and rejected steps as scipy's
DOP853, its error norm, tolerances, landing on times, plane contacts, its
stability limits from its stability polynomial, and the blow-up guard.
(Its convergence order is measured in test_integrators.py.)"""

import math

import numba
import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods
from fastparticles.kernels import rk as krk
from fastparticles.scene import state_of

from test_integrators import anchored_oscillator, drag_exact, drag_scene, pair_exact, pair_scene
from test_integrators_rk45 import pair_F

dop = pytest.importorskip("scipy.integrate._ivp.dop853_coefficients")

M = methods.get("dop853")


def system_of(s):
    return methods.ParticleSystem(s.plan(), state_of(s).f)


# -- the tableau ------------------------------------------------------------------
def test_tableau_is_the_published_one():
    A = np.zeros((13, 13))
    for i, row in enumerate(M.A):
        A[i, :len(row)] = row
    assert np.array_equal(A[:12, :12], dop.A[:12, :12])
    assert np.array_equal(A[12, :12], dop.B) and np.array_equal(M.b[:12], dop.B)
    assert M.b[12] == 0.0 and M.c[12] == 1.0
    assert np.array_equal(M.c[:12], dop.C[:12])
    assert np.array_equal(M.E5, dop.E5) and np.array_equal(M.E3, dop.E3)
    # consistency: each row sums to its node; the weights to 1
    np.testing.assert_allclose(A.sum(axis=1), M.c, rtol=0, atol=1e-14)
    assert sum(M.b) == pytest.approx(1.0, abs=1e-14)


# -- the controller against scipy ---------------------------------------------------
@pytest.mark.parametrize("ks, t_end, rtol, atol, h", [
    (4.0, 3.0, 1e-7, 1e-9, None),
    (4.0, 7.5, 3e-5, 2e-8, None),
    (400.0, 1.0, 1e-8, 1e-10, 0.5),   # a forced first step: rejections
    (9.0, 3.0, 1e-3, 1e-6, None),
])
def test_same_steps_as_scipy_dop853(ks, t_end, rtol, atol, h):
    from scipy.integrate import solve_ivp

    s = pair_scene(ks=ks)
    if h is not None:
        state_of(s).h = h
    acc, rej, nfev = M.advance_to(system_of(s), state_of(s), t_end, rtol, atol)
    ref = pair_scene(ks=ks)
    y0 = np.concatenate([ref.x.ravel(), ref.v.ravel()])
    kw = {} if h is None else {"first_step": h}
    sol = solve_ivp(pair_F(ks), (0, t_end), y0, method="DOP853", rtol=rtol, atol=atol, **kw)
    # scipy: f(y0), the starting step's extra evaluation (unless given), 12 per try
    s_acc = sol.t.size - 1
    s_rej = (sol.nfev - (1 if h else 2)) // 12 - s_acc
    assert (acc, rej, nfev) == (s_acc, s_rej, sol.nfev)
    if h is not None:
        assert rej > 0
    np.testing.assert_allclose(s.x.ravel(), sol.y[:6, -1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.v.ravel(), sol.y[6:, -1], rtol=0, atol=1e-12)
    assert s.t == t_end


def test_error_norm_matches_scipys_formula():
    rng = np.random.default_rng(5)
    L = 3 * krk.BLOCK + 17  # several blocks
    y0, y1, k = rng.normal(size=L), rng.normal(size=L), rng.normal(size=(13, L))
    e5, e3 = np.array(M.E5), np.array(M.E3)
    h, rtol, atol = 0.037, 2e-4, 3e-7
    w = np.empty((2, krk.BLOCK))
    got = krk.error_norm_53(y0, y1, k, e5, e3, h, rtol, atol, w[0], w[1])
    scale = atol + np.maximum(abs(y0), abs(y1)) * rtol
    err5, err3 = (e5 @ k) / scale, (e3 @ k) / scale
    n5, n3 = np.sum(err5 ** 2), np.sum(err3 ** 2)
    assert got == pytest.approx(h * n5 / np.sqrt((n5 + 0.01 * n3) * L), rel=1e-12)
    assert krk.error_norm_53(y0, y1, 0 * k, e5, e3, h, rtol, atol, w[0], w[1]) == 0.0
    k[5, 7] = np.nan  # a stage both estimates weigh
    assert krk.error_norm_53(y0, y1, k, e5, e3, h, rtol, atol, w[0], w[1]) == np.inf


# -- tolerances and landing ------------------------------------------------------------
def test_meets_tolerance_and_tightens():
    errs = []
    for rtol in [1e-4, 1e-7, 1e-10]:
        s = pair_scene(ks=6.0)
        s.run(2.5, method="dop853", rtol=rtol, atol=rtol * 1e-2)
        err = np.abs(s.x - pair_exact(2.5, ks=6.0)).max()
        assert err < 10 * rtol
        errs.append(err)
    assert errs[2] < errs[1] < errs[0]


def test_drag_projectile_meets_tolerance():
    s, x0, v0 = drag_scene(k=0.7)
    s.run(1.3, method="dop853", rtol=1e-10, atol=1e-13)
    assert np.abs(s.x - drag_exact(x0, v0, 1.3, k=0.7)).max() < 1e-9


def test_lands_exactly_on_record_times_and_t_end():
    s = pair_scene()
    tr = s.run(1.1, dt=0.1, method="dop853", record_every=4, rtol=1e-9, atol=1e-11)
    np.testing.assert_array_equal(tr.t, [0.0, 0.1 * 4, 0.1 * 8, 1.1])
    assert s.t == 1.1
    for t, x in zip(tr.t, tr.x):
        assert np.abs(x - pair_exact(t)).max() < 1e-8


def test_step_advances_adaptively_to_n_dt():
    s = pair_scene()
    s.step(0.3, n=3, method="dop853", rtol=1e-10, atol=1e-12)
    assert s.t == 3 * 0.3
    assert np.abs(s.x - pair_exact(s.t)).max() < 1e-9


def test_fewer_steps_than_rk45_at_tight_tolerance():
    a, b = pair_scene(), pair_scene()
    ta = a.run(5.0, method="dop853", rtol=1e-10, atol=1e-12)
    tb = b.run(5.0, method="rk45", rtol=1e-10, atol=1e-12)
    # 12 evaluations a step against 6: fewer evaluations in all as well
    assert 12 * ta.steps < 6 * tb.steps


# -- planes ------------------------------------------------------------------------------
def test_bounce_at_its_time():
    # Dropped from rest at height H onto a plane with restitution e: the
    # impact at t1 = sqrt(2H/g), then a rise at e g t1; the state at t_end is
    # closed form, whatever the steps.
    g, H, e, t_end = 9.81, 0.8, 0.6, 0.6
    s = fp.Scene()
    s.add_particles([[0.1, -0.2, H]])
    s.add(fp.Gravity((0.0, 0.0, -g)))
    s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=e))
    s.run(t_end, method="dop853", rtol=1e-9, atol=1e-12)
    t1 = math.sqrt(2 * H / g)
    u = e * g * t1
    tau = t_end - t1
    assert 0 < tau < 2 * u / g  # one bounce in the run
    assert s.x[0, 2] == pytest.approx(u * tau - 0.5 * g * tau ** 2, abs=1e-7)
    assert s.v[0, 2] == pytest.approx(u - g * tau, abs=1e-7)


def test_bounces_at_their_times_with_long_frames():
    # frames (0.7 s) far longer than a bounce: the steps must not grow past
    # the contacts (test_contacts_adaptive's closed form, for rk45 there)
    from test_contacts_adaptive import _ball, bounce_closed_form, bounce_times

    H, e, rtol = 1.1, 0.75, 1e-7
    s = _ball(H, e)
    tr = s.run(2.8, dt=0.7, method="dop853", record_every=1, record_v=True, rtol=rtol,
               atol=1e-10)
    v0 = math.sqrt(2 * 9.81 * H)
    tb = bounce_times(H, e, 40)
    seen = set()
    for t, x, v in zip(tr.t, tr.x[:, 0], tr.v[:, 0]):
        z, vz, k = bounce_closed_form(t, H, e)
        assert abs(x[2] - z) <= 200 * rtol * H, (t, x[2], z)
        assert abs(v[2] - vz) <= 20 * rtol * v0 * (k + 1), (t, v[2], vz)
        if k:
            t_bounce = t - (math.sqrt(v[2] ** 2 + 2 * 9.81 * x[2]) - v[2]) / 9.81
            assert abs(t_bounce - tb[k - 1]) <= 100 * rtol * (k + 1)
            seen.add(k)
    assert len(seen) >= 3


def test_friction_stops_at_the_closed_form_distance():
    g, mu, u0 = 9.81, 0.45, np.array([-1.7, 2.1, 0.0])
    speed = np.linalg.norm(u0)
    d_stop, t_stop = speed ** 2 / (2 * mu * g), speed / (mu * g)
    s = fp.Scene()
    x0 = np.array([0.1, -0.3, 0.0])
    s.add_particles([x0], v=[u0], mass=1.5)
    s.add(fp.Gravity((0.0, 0.0, -g)))
    s.add(fp.Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), restitution=0.4, friction=mu))
    s.run(1.5, dt=0.5, method="dop853", record_every=1, rtol=1e-8, atol=1e-10)
    assert t_stop < 1.5
    assert abs(np.linalg.norm(s.x[0] - x0) - d_stop) <= 50 * 1e-8 * d_stop
    assert np.all(s.v[0] == 0.0)


# -- stability limits --------------------------------------------------------------------
def _R():
    A = np.zeros((12, 12))
    A[:, :] = dop.A[:12, :12]
    b = dop.B
    return lambda z: 1 + z * b @ np.linalg.solve(np.eye(12) - z * A, np.ones(12))


def _boundary(f, lo, hi):
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) <= 1 else (lo, mid)
    return lo


def test_stable_dt_from_the_stability_polynomial():
    R = _R()
    # |R| < 1 on the imaginary axis up to its first exit, found in [5, 7]
    assert all(abs(R(1j * y)) < 1 for y in np.linspace(0.5, 5.0, 100))
    y_i = _boundary(lambda y: abs(R(1j * y)), 5.0, 7.0)
    y_r = _boundary(lambda y: abs(R(-y)), 5.0, 7.0)
    omega = 3.7
    s = anchored_oscillator(omega)
    assert s.stable_dt("dop853") == pytest.approx(y_i / omega, rel=1e-8)
    d, _, _ = drag_scene(k=1.9, m=1.0)
    assert d.stable_dt("dop853") == pytest.approx(y_r / 1.9, rel=1e-8)


@pytest.mark.parametrize("factor, bounded", [(0.98, True), (1.03, False)])
def test_fixed_steps_stable_below_the_limit_only(factor, bounded):
    omega, amp = 2.5, 1e-7
    s = anchored_oscillator(omega, amp)
    dt = factor * s.stable_dt("dop853")
    system, st = system_of(s), state_of(s)
    dev = []
    for i in range(300):
        M._generic_step(system, st, i * dt, dt)
        dev.append(abs(s.x[1, 0] - 1.0))
    if bounded:
        assert max(dev) <= 1.01 * amp
    else:
        assert max(dev[-10:]) > 1e3 * amp


# -- every call ends -----------------------------------------------------------------------
@numba.njit(cache=True)
def _explode(x, v, t):
    return (v[0] ** 3 * 1e3, 0.0, 0.0)


def test_blow_up_raises_and_keeps_last_good_state():
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0]], v=[[1.0, 0.0, 0.0]])
    s.add(fp.ForceField(_explode))
    with pytest.raises(fp.InstabilityError, match="dop853"):
        s.run(10.0, method="dop853", rtol=1e-8, atol=1e-10)
    assert np.all(np.isfinite(s.x)) and 0 < s.t < 10.0


def test_max_steps_stops_with_the_method_named():
    s = pair_scene()
    with pytest.raises(fp.InstabilityError, match="dop853: 7 accepted steps") as e:
        s.run(50.0, method="dop853", rtol=1e-11, atol=1e-13, max_steps=7)
    assert 0 < s.t < 50.0 and e.value.t == s.t


def test_float32_scene():
    s = fp.Scene(dtype=np.float32)
    s.add_particles(np.zeros((3, 3)), v=np.ones((3, 3)))
    s.add(fp.Gravity((0.0, 0.1, -9.81)))
    s.add(fp.Springs([[0, 1], [1, 2]], ks=10.0, kd=0.1, rest=0.5))
    s.run(0.2, method="dop853", rtol=1e-5, atol=1e-7)
    assert s.x.dtype == np.float32 and np.all(np.isfinite(s.x)) and s.t == 0.2
