"""Values written into the ``scene.x`` / ``scene.v`` views are seen by the
blow-up guard on the time-fused path (euler / symplectic_euler with only
gravity, drag and planes), where a call that provably cannot blow up skips
the snapshot: the bounds carried from the last scan must not hide what was
written since."""

import warnings

import numpy as np
import pytest

import fastparticles as fp

from helpers import EULERS


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        yield


def rain(n=700):
    """Gravity, drag and a rough ground; n > one fused block (512)."""
    rng = np.random.default_rng(7)
    x = rng.random((n, 3))
    x[:, 2] = 0.3 + 2.0 * x[:, 2]
    v = np.zeros((n, 3))
    v[:, 2] = -0.7
    x[-1] = (0.25, 0.5, 0.0)  # one particle resting on the ground
    v[-1] = 0.0
    s = fp.Scene()
    s.add_particles(x, v=v, mass=0.3)
    s.add(fp.Gravity((0.0, 0.0, -9.7)))
    s.add(fp.Drag(k=0.04))
    s.add(fp.Plane(point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), restitution=0.3,
                   friction=0.2))
    return s


def snap(s):
    return s.x.copy(), s.v.copy(), s.t


def same_bits(s, ref):
    x, v, t = ref
    return (s.x.tobytes() == x.tobytes() and s.v.tobytes() == v.tobytes() and s.t == t)


@pytest.mark.parametrize("method", EULERS)
@pytest.mark.parametrize("field, index", [("x", (3, 0)), ("v", (600, 2)), ("x", (699, 1))])
def test_nan_written_into_view_raises_with_state_as_written(method, field, index):
    s = rain()
    assert s.plan(method).stages[-1] == f"fused_{method}"
    s.step(1e-3, n=20, method=method)  # the guard now carries bounds for the next call
    getattr(s, field)[index] = np.nan  # through the view: no setter sees it
    written = snap(s)
    with pytest.raises(fp.InstabilityError, match="non-finite"):
        s.step(1e-3, n=30, method=method)
    assert same_bits(s, written)


@pytest.mark.parametrize("method", EULERS)
def test_absurd_value_written_into_view_raises_with_last_good_state(method):
    # 1e306 m/s on the particle that rests on the rough ground: the friction's
    # |v_t| = sqrt(vx^2 + ...) overflows to inf within the step, then NaN.
    s = rain()
    s.step(1e-3, n=20, method=method)
    s.v[-1] = (1e306, 0.0, -1.0)
    written = snap(s)
    with pytest.raises(fp.InstabilityError):
        s.step(1e-3, n=30, method=method)
    assert same_bits(s, written)
    assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))


@pytest.mark.parametrize("method", EULERS)
def test_finite_value_written_into_view_same_bits_as_setter(method):
    a, b = rain(), rain()
    for s in (a, b):
        s.step(1e-3, n=20, method=method)
    a.x[5] = (0.1, 0.2, 0.05)  # view
    xb = b.x.copy()
    xb[5] = (0.1, 0.2, 0.05)
    b.x = xb  # setter: clears the carried bounds
    for s in (a, b):
        s.step(1e-3, n=40, method=method)
    assert same_bits(a, snap(b))


@pytest.mark.parametrize("method", EULERS)
def test_nan_written_between_short_calls_is_seen_within_check_every(method):
    # Calls of fewer than guard.SHORT_CALL steps skip the start scan while
    # fewer than check_every steps have passed since the last one (a scan per
    # one-step call would cost 40% of the step): a NaN written into a view is
    # then seen within check_every steps, at one consistent step.
    from fastparticles.guard import SHORT_CALL
    every = 37  # not the default check_every (100)
    s = rain()
    s.step(1e-3, n=20, method=method, check_every=every)  # scanned: a long call
    s.v[650] = (np.nan, 0.0, 0.0)
    calls = 0
    with pytest.raises(fp.InstabilityError, match="non-finite") as err:
        while calls < 10 * every:
            s.step(1e-3, n=SHORT_CALL - 1, method=method, check_every=every)
            calls += 1
    steps = calls * (SHORT_CALL - 1)
    assert steps <= every  # seen within check_every steps of the write
    # The refused call left the scene at its start: every particle at the
    # same step, t counts the steps that were taken.
    assert s.t == pytest.approx(1e-3 * (20 + steps), rel=1e-12)
    assert err.value.particle == 650
    assert np.isfinite(s.x[:650]).all() and np.isfinite(s.x[651:]).all()


@pytest.mark.parametrize("method", EULERS)
def test_short_calls_skip_the_start_scan_until_check_every(method, monkeypatch):
    # The point of guard.SHORT_CALL: one-step calls do not pay a scan each.
    # Counted here, with check_every=10: the first one-step call after a long
    # call scans (20 steps have passed since the long call's scan), the next
    # nine do not, the one after them does; a call of SHORT_CALL steps does.
    from fastparticles import guard as g
    scans = []

    class Counting:
        def __init__(self, twin):
            self.twin = twin

        def pick(self, n):
            fn = self.twin.pick(n)

            def counted(*a):
                scans.append(1)
                return fn(*a)
            return counted
    s = rain()
    s.step(1e-3, n=20, method=method, check_every=10)  # a long call: scans at its start
    monkeypatch.setattr(g.kguard, "scan", Counting(g.kguard.scan))
    s.step(1e-3, n=1, method=method, check_every=10)
    assert scans == [1]
    for _ in range(9):
        s.step(1e-3, n=1, method=method, check_every=10)
    assert scans == [1]
    s.step(1e-3, n=1, method=method, check_every=10)
    assert scans == [1, 1]
    s.step(1e-3, n=g.SHORT_CALL, method=method, check_every=10)  # not short: scans
    assert scans == [1, 1, 1]
