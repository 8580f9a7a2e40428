"""Every call ends, and ends at one consistent step.

- rk45 with a derivative that is NaN, or huge, ends with InstabilityError
  (no hang, no raw ZeroDivisionError); rejections and accepted steps are
  bounded.
- A step count that cannot end (``dt=1e-300``) is a ValueError naming dt.
- A force field that raises mid-run leaves x, v and t of one step.
- Per-run data lives on the state: two scenes stepped from two threads give
  the bits they give alone.

Calls that used to hang run in a thread with a deadline, so a regression
fails instead of hanging the suite.
"""

import sys
import threading
import time

import numba
import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods
from fastparticles.scene import state_of

DEADLINE = 120.0  # s; the calls take well under a second once compiled


def finishes(fn, deadline=DEADLINE):
    """Run ``fn()`` in a thread; fail if it has not ended by the deadline.
    Returns ``("ok", value)`` or ``("raised", exception)``."""
    out = {}

    def target():
        try:
            out["r"] = ("ok", fn())
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            out["r"] = ("raised", exc)

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(deadline)
    assert not th.is_alive(), f"the call did not end within {deadline} s (it hangs)"
    return out["r"]


@numba.njit
def nan_force(x, v, t):
    return (np.nan, 0.0, 0.0)


@numba.njit
def nan_after_half(x, v, t):
    return (np.nan if t > 0.5 else -x[0], 0.0, 0.0)


@numba.njit
def nan_flow(x, t):
    return (np.nan, 1.0, 0.0)


@numba.njit
def nan_flow_late(x, t):
    return (np.nan if t > 0.25 else -x[1], x[0], 0.0)


def _scene(field=None, v=((0.3, -0.2, 0.1),)):
    s = fp.Scene()
    s.add_particles([[0.5, 1.0, -2.0]], v=v, mass=1.5)
    if field is not None:
        s.add(fp.ForceField(field))
    return s


# -- item: rk45 with a non-finite or huge derivative ---------------------------------
def test_rk45_nan_field_from_the_start_raises_and_keeps_state():
    s = _scene(nan_force)
    x0, v0 = s.x.copy(), s.v.copy()
    kind, exc = finishes(lambda: s.step(0.1, n=3, method="rk45", rtol=1e-7, atol=1e-10))
    assert kind == "raised" and isinstance(exc, fp.InstabilityError), exc
    assert "non-finite" in str(exc)
    np.testing.assert_array_equal(s.x, x0)
    np.testing.assert_array_equal(s.v, v0)
    assert s.t == 0.0


def test_rk45_nan_field_without_guard_ends():
    s = _scene(nan_force)
    kind, exc = finishes(lambda: s.step(0.1, method="rk45", check_every=0))
    assert kind == "raised" and isinstance(exc, fp.InstabilityError), exc


def test_rk45_nan_midway_keeps_last_accepted_step():
    s = _scene(nan_after_half)
    kind, exc = finishes(lambda: s.step(0.25, n=4, method="rk45", rtol=1e-7, atol=1e-10))
    assert kind == "raised" and isinstance(exc, fp.InstabilityError), exc
    assert 0.0 < s.t <= 0.5 + 1e-12
    assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))


def test_rk45_tracers_nan_flow_ends():
    tr = fp.Tracers([[0.1, 0.2, 0.3], [1.0, 0.0, 0.0]], nan_flow)
    x0 = tr.x.copy()
    kind, exc = finishes(lambda: tr.step(0.1, n=2, method="rk45", rtol=1e-7, atol=1e-10))
    assert kind == "raised" and isinstance(exc, fp.InstabilityError), exc
    np.testing.assert_array_equal(tr.x, x0)
    assert tr.t == 0.0


def test_rk45_tracers_nan_flow_midway_ends_at_a_step():
    tr = fp.Tracers([[0.1, 0.2, 0.3]], nan_flow_late)
    kind, exc = finishes(lambda: tr.run(1.0, dt=0.1, method="rk45", rtol=1e-7, atol=1e-10))
    assert kind == "raised" and isinstance(exc, fp.InstabilityError), exc
    assert 0.0 < tr.t <= 0.25 + 1e-12 and np.all(np.isfinite(tr.x))


def test_rk45_huge_velocity_no_zero_division():
    # |v| ~ 1e150 from the origin: the starting-step heuristic's norms
    # overflowed and the step became 0 (ZeroDivisionError).  Free flight is
    # integrated exactly, so the call may succeed; it must not fail otherwise.
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0]], v=[[1e150, -3e149, 0.0]])
    kind, val = finishes(lambda: s.step(0.5, n=2, method="rk45", rtol=1e-7, atol=1e-10))
    if kind == "raised":
        assert isinstance(val, fp.InstabilityError), repr(val)
        assert np.all(np.isfinite(s.x))
    else:
        np.testing.assert_allclose(s.x[0], [1e150, -3e149, 0.0], rtol=1e-9)
        assert s.t == 1.0


def test_rms_scaled_does_not_overflow():
    from fastparticles.kernels import rk as krk

    y = np.array([0.0, 0.0, 1e150, 0.0])
    r = krk.rms_scaled(y, np.zeros(4), 1e-6, 1e-9)
    np.testing.assert_allclose(r, 1e159 / 2, rtol=1e-12)
    assert np.isnan(krk.rms_scaled(np.array([np.nan, 1.0]), np.zeros(2), 1e-6, 1e-9))


def test_rk45_consecutive_rejections_are_bounded(monkeypatch):
    # A stiff spring from a large step: the controller rejects several steps
    # in a row; with the bound lowered to 1 the call stops at the first
    # rejection, with the state at the start.
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [1.3, 0.0, 0.0]])
    s.add(fp.Springs([[0, 1]], ks=4e4, rest=1.0))
    state_of(s).h = 0.5
    x0 = s.x.copy()
    monkeypatch.setattr(methods.adaptive, "MAX_REJECT", 1)
    with pytest.raises(fp.InstabilityError, match="rejected"):
        s.step(1.0, method="rk45", rtol=1e-7, atol=1e-10)
    np.testing.assert_array_equal(s.x, x0)
    assert s.t == 0.0 and state_of(s).h == 0.5


def test_rk45_max_steps_stops_at_last_accepted_step():
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [1.3, 0.0, 0.0]])
    s.add(fp.Springs([[0, 1]], ks=40.0, rest=1.0))
    with pytest.raises(fp.InstabilityError, match="max_steps=7"):
        s.step(10.0, method="rk45", rtol=1e-9, atol=1e-12, max_steps=7)
    t7, x7 = s.t, s.x.copy()
    assert 0.0 < t7 < 10.0
    # the same as an uninterrupted call that ends exactly there
    r = fp.Scene()
    r.add_particles([[0.0, 0.0, 0.0], [1.3, 0.0, 0.0]])
    r.add(fp.Springs([[0, 1]], ks=40.0, rest=1.0))
    with pytest.raises(fp.InstabilityError):
        r.step(10.0, method="rk45", rtol=1e-9, atol=1e-12, max_steps=8)
    assert r.t > t7
    with pytest.raises(fp.InstabilityError):
        s.step(10.0, method="rk45", rtol=1e-9, atol=1e-12, max_steps=1)
    assert s.t == r.t  # one more accepted step from there
    np.testing.assert_array_equal(s.x, r.x)
    assert np.all(np.isfinite(x7))


# -- item: absurd step counts ---------------------------------------------------------
def _ball():
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 1.0]], v=[[0.2, 0.0, 0.0]])
    s.add(fp.Gravity((0.0, 0.0, -9.81)))
    return s


@pytest.mark.parametrize("dt", [1e-300, 5e-324])
@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_run_with_absurd_dt_is_value_error(dt, method):
    s = _ball()
    kind, exc = finishes(lambda: s.run(1.0, dt=dt, method=method))
    assert kind == "raised" and isinstance(exc, ValueError), repr(exc)
    assert "dt" in str(exc) and "max_steps" in str(exc)
    assert s.t == 0.0


def test_run_rk45_recording_grid_with_absurd_dt_is_value_error():
    s = _ball()
    kind, exc = finishes(lambda: s.run(1.0, dt=1e-300, method="rk45", record_every=1))
    assert kind == "raised" and isinstance(exc, ValueError) and "dt" in str(exc), repr(exc)
    # without a recording grid dt plays no part in rk45
    kind, tr = finishes(lambda: s.run(0.1, dt=5e-324, method="rk45", rtol=1e-7, atol=1e-10))
    assert kind == "ok", tr
    assert s.t == 0.1


def test_max_steps_is_the_cap_and_can_be_set():
    s = _ball()
    with pytest.raises(ValueError, match="max_steps=4"):
        s.run(0.5, dt=0.1, method="euler", max_steps=4)
    with pytest.raises(ValueError, match="n: 5 steps"):
        s.step(0.1, n=5, method="euler", max_steps=4)
    assert s.t == 0.0
    s.step(0.1, n=4, method="euler", max_steps=4)
    assert s.t == pytest.approx(0.4, rel=1e-15)
    with pytest.raises(ValueError, match="max_steps"):
        s.step(1e-3, n=methods.MAX_STEPS + 1, method="rk4")
    with pytest.raises(ValueError, match="max_steps"):
        s.step(1e-3, max_steps=0)


def test_step_rk45_end_time_overflow_is_value_error():
    s = _ball()
    with pytest.raises(ValueError, match="overflows"):
        s.step(1e300, n=10 ** 10, method="rk45")
    assert s.t == 0.0


def test_tracers_absurd_dt_is_value_error():
    tr = fp.Tracers([[0.1, 0.2, 0.3]], nan_flow_late)
    kind, exc = finishes(lambda: tr.run(1.0, dt=1e-300, method="rk4"))
    assert kind == "raised" and isinstance(exc, ValueError) and "dt" in str(exc), repr(exc)
    with pytest.raises(ValueError, match="max_steps"):
        tr.step(1e-3, n=3, max_steps=2)
    assert tr.t == 0.0


# -- item: an exception mid-run leaves one consistent step ------------------------------
T_FAIL = 0.0305


@numba.njit
def pull_raising(x, v, t):
    if t > T_FAIL:
        raise ValueError("field failed")
    return (-2.0 * x[0] + 0.1 * v[1], -0.5 * x[1], -1.0 - 0.2 * v[2])


@numba.njit
def pull(x, v, t):
    return (-2.0 * x[0] + 0.1 * v[1], -0.5 * x[1], -1.0 - 0.2 * v[2])


def _pulled(fn):
    s = fp.Scene()
    s.add_particles([[0.5, 1.0, 2.0], [-0.3, 0.2, 1.0], [0.1, -0.4, 0.3]],
                    v=[[0.3, -0.2, 0.1], [0.0, 0.5, -0.1], [0.2, 0.2, 0.2]], mass=[1.5, 0.7, 1.1])
    s.add(fp.Springs([[0, 1], [1, 2]], ks=30.0, kd=0.1))
    s.add(fp.ForceField(fn))
    return s


@pytest.mark.parametrize("call", ["step", "run"])
@pytest.mark.parametrize("method", ["euler", "symplectic_euler", "midpoint", "rk4", "verlet",
                                    "implicit_euler"])
def test_field_raising_midrun_leaves_one_step(method, call):
    dt = 1e-3
    s = _pulled(pull_raising)
    with pytest.raises(ValueError, match="field failed"):
        if call == "step":
            s.step(dt, n=100, method=method, check_every=7)
        else:
            s.run(0.1, dt=dt, method=method, record_every=9, check_every=7)
    k = int(round(s.t / dt))
    assert abs(s.t - k * dt) < 1e-15 and 25 <= k <= 31
    ref = _pulled(pull)  # the same k whole steps, uninterrupted
    if call == "step":
        ref.step(dt, n=k, method=method, check_every=7)
    else:
        ref.run(s.t, dt=dt, method=method, record_every=9, check_every=7)
    assert ref.t == s.t
    np.testing.assert_array_equal(s.x, ref.x)
    np.testing.assert_array_equal(s.v, ref.v)


def test_field_raising_midrun_rk45_leaves_last_accepted_step():
    s = _pulled(pull_raising)
    with pytest.raises(ValueError, match="field failed"):
        s.step(0.1, method="rk45", rtol=1e-9, atol=1e-12)
    assert 0.0 < s.t <= T_FAIL
    t, h, x, v = s.t, state_of(s).h, s.x.copy(), s.v.copy()
    for k in range(1, 500):
        ref = _pulled(pull)
        with pytest.raises(fp.InstabilityError, match="max_steps"):
            ref.step(0.1, method="rk45", rtol=1e-9, atol=1e-12, max_steps=k)
        if ref.t >= t:
            break
    assert ref.t == t and state_of(ref).h == h
    np.testing.assert_array_equal(ref.x, x)
    np.testing.assert_array_equal(ref.v, v)


# -- item: per-run data on the state, not on the shared method instances -------------------
def _verlet_pair():
    a = fp.Scene()  # forces ignore v, no planes: Verlet reuses a(x1)
    a.add_particles([[0.0, 0.0, 0.0], [1.2, 0.1, 0.0], [2.1, -0.1, 0.3]], mass=[1.0, 2.0, 0.5])
    a.add(fp.Springs([[0, 1], [1, 2]], ks=50.0, kd=0.0, rest=1.0))
    a.add(fp.Gravity((0.0, -1.0, 0.0)))
    b = fp.Scene()  # drag reads v: a0 is evaluated afresh each step
    b.add_particles([[0.0, 0.0, 0.0], [1.3, 0.0, 0.2], [2.0, 0.4, 0.0]],
                    v=[[0.5, 0.0, 0.0], [0.0, 0.3, 0.0], [0.1, 0.1, 0.1]], mass=[0.8, 1.0, 1.3])
    b.add(fp.Springs([[0, 1], [1, 2]], ks=35.0, kd=0.3, rest=1.0))
    b.add(fp.Drag(0.4))
    # A plane nobody reaches: its collision kernel, between one step and the
    # next, lets the other thread run (the kernels release the GIL).
    b.add(fp.Plane((0.0, -50.0, 0.0), (0.0, 1.0, 0.0)))
    return a, b


def _implicit_pair():
    a, b = _verlet_pair()
    b.add(fp.Springs([[0, 2]], ks=900.0, kd=2.0))
    return a, b


def _threaded(scenes, method, calls, n, dt):
    errors = []
    start = threading.Barrier(len(scenes))

    def work(s):
        try:
            start.wait(DEADLINE)
            for _ in range(calls):
                s.step(dt, n=n, method=method)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    ths = [threading.Thread(target=work, args=(s,)) for s in scenes]
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible
    try:
        for th in ths:
            th.start()
        for th in ths:
            th.join(DEADLINE)
    finally:
        sys.setswitchinterval(old)
    assert not any(th.is_alive() for th in ths)
    assert not errors, errors


@pytest.mark.parametrize("method", ["verlet", "implicit_euler"])
def test_two_threads_give_the_bits_of_one(method):
    make = _verlet_pair if method == "verlet" else _implicit_pair
    calls, n, dt = 40, 50, 2e-3
    alone = make()
    for s in alone:
        for _ in range(calls):
            s.step(dt, n=n, method=method)
    for _ in range(3):
        pair = make()
        _threaded(pair, method, calls, n, dt)
        for s, r in zip(pair, alone):
            assert s.t == r.t
            np.testing.assert_array_equal(s.x, r.x)
            np.testing.assert_array_equal(s.v, r.v)


def test_cg_statistics_are_per_scene_and_per_thread():
    integ = methods.get("implicit_euler")
    alone = _implicit_pair()
    stats = []
    for s in alone:
        s.step(0.01, n=3, method="implicit_euler")
        stats.append(state_of(s).method_data["implicit_euler.cg"])
        assert (integ.last_iterations, integ.last_residual) == stats[-1]
    assert stats[0] != stats[1]
    pair = _implicit_pair()
    seen = [None, None]

    def work(j):
        pair[j].step(0.01, n=3, method="implicit_euler")
        seen[j] = (integ.last_iterations, integ.last_residual)

    ths = [threading.Thread(target=work, args=(j,)) for j in range(2)]
    for th in ths:
        th.start()
    for th in ths:
        th.join(DEADLINE)
    for j in range(2):
        assert state_of(pair[j]).method_data["implicit_euler.cg"] == stats[j]
        assert seen[j] == stats[j]


@pytest.mark.parametrize("first, t_end", [(1e-300, 1.0), (1e-6, 1e11)])
def test_rk45_step_kept_from_a_tiny_call_does_not_underflow(first, t_end):
    # The controller's step is kept between calls; one from a call on a far
    # smaller time scale was below the smallest step t can resolve, and the
    # next run failed at once with "step size underflowed".
    s = fp.Scene()
    s.add_particles([[0.1, -0.2, 0.3]], v=[[1.5, 0.0, -2.0]])
    s.add(fp.Gravity((0.0, 0.0, -3.0)))
    s.step(first, n=1, method="rk45")
    t0, x0, v0 = s.t, s.x[0].copy(), s.v[0].copy()
    s.run(t_end, method="rk45", rtol=1e-9, atol=1e-12)
    T = t_end - t0
    want = x0 + v0 * T + 0.5 * np.array([0.0, 0.0, -3.0]) * T**2  # rk45 is exact here
    np.testing.assert_allclose(s.x[0], want, rtol=1e-9)
    assert s.t == t_end


def test_one_scene_from_two_threads_at_once_is_refused_not_corrupted():
    # Two threads stepping one scene lost steps silently (t = 0.249 instead
    # of 0.4); a second concurrent call is now a RuntimeError, and no step is
    # lost: t counts exactly the steps of the calls that ran.
    x, pairs, _, _ = fp.builders.cloth((12, 12), spacing=0.02, origin=(0, 0, 1))
    s = fp.Scene()
    s.add_particles(x, mass=0.02)
    s.add(fp.Springs(pairs, ks=80.0, kd=0.01))
    s.add(fp.Gravity((0.0, 0.0, -4.0)))
    ran = {"a": 0, "b": 0}
    refused = []

    def long_call():
        s.step(1e-4, n=4000, method="verlet")
        ran["a"] += 4000

    a = threading.Thread(target=long_call)
    a.start()
    while a.is_alive():
        try:
            s.step(1e-4, n=3, method="verlet")
            ran["b"] += 3
        except RuntimeError as e:
            assert "in use by another call" in str(e)
            refused.append(e)
        # Let the long call run: a loop that never gives up the GIL slows
        # its per-step Python work (a 30 x 30 cloth took 70 s so).
        time.sleep(1e-3)
    a.join()
    assert refused, "the concurrent calls were never refused"
    assert s.t == pytest.approx(1e-4 * (ran["a"] + ran["b"]), rel=1e-12)
    s.step(1e-4, n=2, method="verlet")  # free again afterwards


@numba.njit(cache=False)
def _swirl(x, t):
    # A rotation about z at 0.7 rad/s (closed form: |x| is kept).
    return (-0.7 * x[1], 0.7 * x[0], 0.0)


def test_one_tracers_from_two_threads_at_once_is_refused_not_corrupted():
    # Tracers had no one-call lock: two threads stepping one Tracers could
    # lose steps as a Scene did.  A second concurrent call is refused.
    tr = fp.Tracers(np.random.default_rng(3).random((2000, 3)), _swirl)
    tr.step(1e-3, n=1, method="rk4")  # compiled before the race
    ran = {"a": 1, "b": 0}
    refused = []

    def long_call():
        while True:  # until this thread's call is the one that runs
            try:
                tr.step(1e-3, n=3000, method="rk4")
            except RuntimeError:
                continue
            ran["a"] += 3000
            return

    a = threading.Thread(target=long_call)
    a.start()
    while a.is_alive():
        try:
            tr.step(1e-3, n=2, method="rk4")
            ran["b"] += 2
        except RuntimeError as e:
            assert "Tracers is in use by another call" in str(e)
            refused.append(e)
            time.sleep(1e-3)  # let the running call have the GIL
    a.join()
    assert refused, "the concurrent calls were never refused"
    assert tr.t == pytest.approx(1e-3 * (ran["a"] + ran["b"]), rel=1e-12)
