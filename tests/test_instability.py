"""Blow-up detection: InstabilityError, the last good state, the message."""

import math
import warnings

import numba
import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods
from fastparticles.scene import state_of

FIXED = [m for m in fp.methods() if not methods.get(m).adaptive]


def spring_pair(ks=1e4, stretch=0.1, m=1.0):
    """Two masses on one undamped spring: omega^2 = 2 ks / m (docs/numerics.md)."""
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [1.0 + stretch, 0.0, 0.0]], mass=m)
    s.add(fp.Springs([[0, 1]], ks=ks, kd=0.0, rest=1.0))
    return s


def same(a, b):
    return np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v) and a.t == b.t


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        yield


@numba.njit(cache=True)
def _nan_late(x, v, t):
    # A field that goes bad at t > 0.5 s: the state turns NaN at once.
    bad = np.nan if t > 0.5 else 0.0
    return (bad, 0.0, -1.0)


@pytest.mark.parametrize("method", fp.methods())
def test_nonfinite_detected_and_state_is_last_check(method):
    def make():
        s = spring_pair(ks=10.0)
        s.add(fp.ForceField(_nan_late))
        return s

    s = make()
    # rk45 rejects non-finite steps until its step size underflows.
    with pytest.raises(fp.InstabilityError, match="non-finite|underflowed") as e:
        s.step(0.01, n=1000, method=method, check_every=10)
    good = e.value.good_step
    if not methods.get(method).adaptive:
        assert good == 50 and e.value.step == 60
        ref = make()
        ref.step(0.01, n=good, method=method, check_every=0)
        assert same(s, ref)
    assert np.all(np.isfinite(s.x)) and e.value.t == s.t and s.t <= 0.5


def test_stiff_spring_symplectic_overflow_restores_start():
    omega = math.sqrt(2e4)
    dt = 100.0 / omega  # omega dt = 100 >> 2: |lambda| ~ 1e4 per step, inf within 100 steps
    s = spring_pair()
    with pytest.raises(fp.InstabilityError, match="non-finite") as e:
        s.step(dt, n=1000, method="symplectic_euler", check_every=100)
    assert e.value.good_step == 0 and e.value.step == 100
    assert same(s, spring_pair())


def test_growth_detected_before_overflow():
    # symplectic Euler at omega dt = 3: |lambda| = 6.85 per step, so a stretch
    # of 1e-12 m passes two checks (10 steps apart), then grows past 1e6 x.
    s = spring_pair(stretch=1e-12)
    omega = math.sqrt(2e4)
    dt = 3.0 / omega
    with pytest.raises(fp.InstabilityError, match="grew without bound") as e:
        s.step(dt, n=500, method="symplectic_euler", check_every=10)
    assert e.value.good_step >= 10
    ref = spring_pair(stretch=1e-12)
    ref.step(dt, n=e.value.good_step, method="symplectic_euler", check_every=0)
    assert same(s, ref) and np.all(np.isfinite(s.v))


def test_growth_is_relative_not_absolute():
    # A huge but steady state (1e200 m, 1e150 m/s) is not a blow-up.
    s = fp.Scene()
    s.add_particles([[1e200, 0, 0]], v=[[1e150, 0, 0]])
    s.step(1.0, n=300, method="euler")
    assert np.all(np.isfinite(s.x)) and s.t == 300.0


@pytest.mark.parametrize("slice_", [None, 300])
def test_fused_path_drag_instability(slice_, monkeypatch):
    if slice_:
        monkeypatch.setattr(methods.Guard, "SLICE", slice_)
    # Forward Euler with drag: v *= (1 - k dt / m) per step, unstable for k dt / m > 2.
    def make():
        s = fp.Scene()
        s.add_particles(np.zeros((1000, 3)) + [0, 0, 5.0], v=np.ones((1000, 3)))
        s.add(fp.Drag(k=4.0))
        s.add(fp.Gravity())
        s.add(fp.Plane())
        return s

    s = make()
    assert s.plan("euler").stages[-1] == "fused_euler"
    with pytest.raises(fp.InstabilityError) as e:
        s.step(1.0, n=5000, method="euler", check_every=7)
    assert e.value.good_step % 7 == 0
    ref = make()
    ref.step(1.0, n=e.value.good_step, method="euler", check_every=0)
    assert same(s, ref)
    assert "drag" in str(e.value)


def test_coupled_fused_path():
    # Springs with symplectic Euler take the one-pass update (_step_fused).
    s = spring_pair()
    s.add(fp.Plane(point=(0, 0, -1)))
    with pytest.raises(fp.InstabilityError):
        s.step(0.05, n=2000, method="symplectic_euler", check_every=25)
    assert np.all(np.isfinite(s.x))


@pytest.mark.parametrize("method", fp.methods())
def test_every_method_detects_growth(method):
    # An anti-damping field, a = +k v, grows as e^(k t): 1e6 over the scale soon.
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0]], v=[[1.0, 0.0, 0.0]])
    s.add(fp.ForceField(_antidrag))
    with pytest.raises(fp.InstabilityError, match="grew without bound") as e:
        s.step(0.01, n=10000, method=method, check_every=50)
    assert e.value.particle == 0
    assert np.all(np.isfinite(s.v)) and abs(s.v[0, 0]) < 1e6 * (1.0 + 100.0)


@numba.njit(cache=True)
def _antidrag(x, v, t):
    return (20.0 * v[0], 20.0 * v[1], 20.0 * v[2])


def test_rk45_state_and_h_restored():
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0]], v=[[1.0, 0.0, 0.0]])
    s.add(fp.ForceField(_antidrag))
    with pytest.raises(fp.InstabilityError) as e:
        s.step(1.0, n=100, method="rk45", check_every=5)
    # Restored to a check that passed: the analytic e^(20 t) solution there.
    assert s.t == e.value.t and s.t < 100.0
    assert s.v[0, 0] == pytest.approx(math.exp(20 * s.t), rel=1e-3)
    assert state_of(s).h is not None and state_of(s).h > 0


def test_message_names_step_time_particle_cause_fix():
    s = spring_pair(ks=1e4)
    s.add_particles([[5.0, 0, 0]])  # a free particle, index 2
    dt = 0.05
    with pytest.raises(fp.InstabilityError) as e:
        s.step(dt, n=1000, method="verlet", check_every=10)
    msg = str(e.value)
    sdt = s.stable_dt("verlet")
    assert f"step {e.value.good_step}" in msg and f"step {e.value.step}" in msg
    assert f"t = {e.value.t!r}" in msg
    assert f"particle {e.value.particle}" in msg and e.value.particle in (0, 1)
    assert "stiffest spring is spring 0" in msg and "ks = 10000" in msg
    assert f"{sdt:.4g}" in msg and f"{0.5 * sdt:.3g}" in msg
    assert "implicit_euler" in msg
    assert e.value.stable_dt == sdt


def test_smaller_dt_continues_after_error():
    s = spring_pair()
    with pytest.raises(fp.InstabilityError):
        s.step(0.05, n=1000, method="symplectic_euler")
    t0 = s.t
    dt = 0.5 * s.stable_dt("symplectic_euler")
    with warnings.catch_warnings():
        warnings.simplefilter("error", fp.StabilityWarning)
        s.step(dt, n=2000, method="symplectic_euler")
    assert s.t == pytest.approx(t0 + 2000 * dt)
    assert np.all(np.abs(s.x) < 10)


def test_run_raises_and_keeps_last_good():
    s = spring_pair()
    with pytest.raises(fp.InstabilityError) as e:
        s.run(100.0, dt=0.05, method="rk4", record_every=3)
    ref = spring_pair()
    if e.value.good_step:
        ref.step(0.05, n=e.value.good_step, method="rk4", check_every=0)
    assert same(s, ref)


@pytest.mark.parametrize("method", fp.methods())
def test_stable_runs_identical_with_guard_on_and_off(method):
    def make():
        s = fp.Scene()
        x, st, sh, corners = fp.builders.cloth((6, 5), 0.1, origin=(0, 0, 1))
        s.add_particles(x, v=np.full(x.shape, 0.1), mass=0.1)
        s.add(fp.Gravity())
        s.add(fp.Drag(k=0.01))
        s.add(fp.Springs(st, ks=50.0, kd=0.1))
        s.add(fp.Plane(point=(0, 0, 0.5), restitution=0.3, friction=0.2))
        s.pin(corners[:1])
        return s

    a, b = make(), make()
    a.step(2e-3, n=257, method=method, check_every=10)
    b.step(2e-3, n=257, method=method, check_every=0)
    assert same(a, b)
    ta = a.run(a.t + 0.3, dt=2e-3, method=method, record_every=7, check_every=3)
    tb = b.run(b.t + 0.3, dt=2e-3, method=method, record_every=7, check_every=0)
    assert same(a, b) and np.array_equal(ta.x, tb.x)


@pytest.mark.parametrize("slice_", [None, 700])
@pytest.mark.parametrize("method", ["euler", "symplectic_euler"])
def test_fused_identical_with_guard_on_and_off(method, slice_, monkeypatch):
    if slice_:  # several slices (the fused path guards slice by slice)
        monkeypatch.setattr(methods.Guard, "SLICE", slice_)
    def make():
        s = fp.Scene()
        rng = np.random.default_rng(1)
        s.add_particles(rng.random((3000, 3)) + [0, 0, 0.01], v=rng.normal(size=(3000, 3)))
        s.add(fp.Gravity())
        s.add(fp.Drag(k=0.1))
        s.add(fp.Plane(restitution=0.5, friction=0.3))
        return s

    a, b = make(), make()
    a.step(1e-3, n=333, method=method, check_every=10)
    b.step(1e-3, n=333, method=method, check_every=0)
    assert same(a, b)


def test_tracers_guarded():
    @numba.njit
    def grow(x, t):
        return (30.0 * x[0], 0.0, 0.0)

    tr = fp.Tracers([[1.0, 0, 0]], field=grow)
    with pytest.raises(fp.InstabilityError):
        tr.step(0.01, n=10000, method="rk4")
    assert np.all(np.isfinite(tr.x))


@pytest.mark.parametrize("bad", [-1, 1.5, True, "10", None])
def test_check_every_validated(bad):
    s = spring_pair()
    x0 = s.x.copy()
    with pytest.raises((TypeError, ValueError), match="check_every"):
        s.step(1e-3, n=3, check_every=bad)
    with pytest.raises((TypeError, ValueError), match="check_every"):
        s.run(1.0, dt=1e-3, check_every=bad)
    assert np.array_equal(s.x, x0) and s.t == 0


def test_default_check_interval():
    assert methods.CHECK_EVERY >= 1
    s = spring_pair()
    with pytest.raises(fp.InstabilityError) as e:
        s.step(0.05, n=1000, method="symplectic_euler")
    assert e.value.good_step % methods.CHECK_EVERY == 0


def test_nonfinite_at_start_is_reported():
    s = spring_pair()
    s.x[1, 0] = np.nan  # through the live view: the setter would refuse it
    with pytest.raises(fp.InstabilityError, match="start of the call"):
        s.step(1e-3, method="euler")


@pytest.mark.parametrize("n", [0, 1, 4095, 4097, 30000])
def test_guard_kernels_match_numpy(n, rng):
    from fastparticles.kernels import guard as kguard

    xs = rng.normal(size=(3, n)) * 10
    vs = rng.normal(size=(3, n))
    if n > 3:
        xs[1, n // 2] = np.nan
        vs[2, n - 1] = -np.inf
    ok = np.isfinite(xs).all(0) & np.isfinite(vs).all(0)
    with np.errstate(invalid="ignore"):
        want = (np.nanmax(np.abs(xs), initial=0.0), np.nanmax(np.abs(vs), initial=0.0),
                int((~ok).sum()))
    out = np.zeros((kguard.blocks(n), 3))
    for variant in ("serial", "parallel"):
        assert getattr(kguard.scan, variant)(xs, vs, out) == want
        sx, sv = np.zeros_like(xs), np.zeros_like(vs)
        assert getattr(kguard.scan_copy, variant)(xs, vs, sx, sv, out) == want
        assert np.array_equal(sx, xs, equal_nan=True) and np.array_equal(sv, vs, equal_nan=True)
        if n > 10:  # a column slice, as the fused path passes
            sl = slice(3, n - 2)
            got = getattr(kguard.scan, variant)(xs[:, sl], vs[:, sl], out)
            assert got[0] == np.nanmax(np.abs(xs[:, sl]))


@pytest.mark.parametrize("method", ["euler", "symplectic_euler"])
def test_fused_steps_that_cannot_blow_up_skip_the_snapshot(method):
    # Independent particles below the drag limit cannot blow up: after the
    # first (scanned) call, per-step calls run the plain fused kernel with
    # analytic bounds instead of a snapshot, and give the same bits.
    def rain():
        s = fp.Scene()
        rng = np.random.default_rng(3)
        s.add_particles(rng.uniform(0, 1, (3000, 3)) + [0, 0, 0.2],
                        v=rng.normal(scale=2.0, size=(3000, 3)), mass=rng.uniform(0.5, 2, 3000))
        s.add(fp.Gravity())
        s.add(fp.Drag(k=0.3))
        s.add(fp.Plane(restitution=0.7, friction=0.2))
        return s

    a, b = rain(), rain()
    dt = 1e-3
    for _ in range(40):
        a.step(dt, method=method)
    b.step(dt, n=40, method=method, check_every=0)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    st = state_of(a)
    assert ("work", "guard.x") not in st._scratch  # no snapshot was ever needed
    xb, vb = st.scan_max
    assert np.abs(a.x).max() <= xb and np.abs(a.v).max() <= vb  # the bounds hold
    # Past the drag limit (k dt / m > 2 for the lightest mass) the guard is back.
    with pytest.raises(fp.InstabilityError):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fp.StabilityWarning)
            a.step(10.0, n=200, method=method)
    assert np.isfinite(a.x).all() and np.isfinite(a.v).all() and a.t >= 40 * dt - 1e-12
