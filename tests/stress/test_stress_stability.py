"""Stability map over (spring stiffness, dt) for each method, against
theory; long horizons (energy drift of the symplectic methods, forward
Euler's (1 + omega^2 dt^2)^n growth); a stiff cloth under implicit Euler."""

import math

import numpy as np
import pytest

import fastparticles as fp
import stability_table as tab

STRESS = pytest.mark.stress


def _map(stiffness, steps, tol):
    for m in tab.METHODS:
        want = tab.expected_boundary(m, steps)
        for ks in stiffness:
            got = tab.boundary(m, ks, steps, tol=tol)
            if math.isinf(want):
                assert math.isinf(got), (m, ks, got)
            else:
                # The measured boundary is the theory's for every stiffness
                # (it depends on omega dt only), to the bisection tolerance
                # and the slow growth right at the limit (RK4 is dissipative
                # below it, so it turns unstable just above 2 sqrt 2).
                assert got == pytest.approx(want, rel=2e-3), (m, ks, got, want)


def test_stability_map_quick():
    _map((1.0, 1e4), steps=300, tol=1e-3)


@STRESS
def test_stability_map_full():
    _map((1e-2, 1.0, 1e2, 1e4, 1e6), steps=2000, tol=1e-5)


def test_stable_dt_is_the_map():
    # scene.stable_dt * omega is the measured limit of the stable-below methods.
    for m in ("symplectic_euler", "verlet", "rk4"):
        s = tab.pair(1e4)
        assert s.stable_dt(m) * math.sqrt(2e4) == pytest.approx(tab.THEORY[m], rel=1e-9)


def _chain(n=8, ks=100.0, m=1.0):
    s = fp.Scene()
    x = np.c_[np.arange(n, dtype=float), np.zeros(n), np.zeros(n)]
    x[n // 2, 0] += 0.2
    x[1, 1] += 0.1
    s.add_particles(x, mass=m)
    s.add(fp.Springs(np.c_[np.arange(n - 1), np.arange(1, n)], ks=ks, kd=0.0, rest=1.0))
    return s


def _drift(method, steps, samples=100):
    s = _chain()
    dt = 0.1 * s.stable_dt(method)
    e0 = s.energy().total
    dev = []
    for _ in range(samples):
        s.step(dt, n=steps // samples, method=method)
        dev.append(s.energy().total - e0)
    dev = np.abs(np.array(dev))
    k = samples // 10
    return dev[:k].max(), dev[-k:].max(), e0


@pytest.mark.parametrize("method", ["symplectic_euler", "verlet"])
@pytest.mark.parametrize("steps", [pytest.param(20_000, id="2e4"),
                                   pytest.param(10**6, id="1e6", marks=STRESS)])
def test_no_secular_energy_drift(method, steps):
    early, late, e0 = _drift(method, steps)
    # Bounded oscillation: the last tenth deviates no more than the first
    # (a drift would grow linearly: over 10^6 steps, by ~10x), and the error
    # stays O(dt^p) small.
    assert late <= 1.5 * early + 1e-12 * e0
    assert late < 0.2 * e0


@pytest.mark.parametrize("y", [0.05, 0.2, 0.5])
def test_forward_euler_energy_growth(y):
    # A small stretch keeps the masses from crossing (the spring is linear
    # along its axis), over a growth of 1e8 in energy.
    n = int(math.log(1e8) / math.log(1 + y * y))
    e = tab.energies("euler", 100.0, y, n, stretch=1e-6)
    want = (1 + y * y) ** np.arange(n + 1)
    np.testing.assert_allclose(e / e[0], want, rtol=1e-6)


@pytest.mark.parametrize("shape,steps", [((20, 20), 200),
                                         pytest.param((40, 40), 1000, marks=STRESS)])
def test_stiff_cloth_implicit_large_dt(shape, steps):
    x, st, sh, corners = fp.builders.cloth(shape, 0.02, origin=(0, 0, 1.0))
    s = fp.Scene()
    s.add_particles(x, mass=1e-3)
    s.add(fp.Gravity())
    s.add(fp.Springs(st, ks=1e5, kd=0.1))
    s.add(fp.Springs(sh, ks=5e4, kd=0.1))
    s.pin(corners)
    dt = 1e-2
    explicit = s.stable_dt("symplectic_euler")
    assert dt > 100 * explicit  # far past any explicit method's limit
    for _ in range(10):
        s.step(dt, n=steps // 10, method="implicit_euler")
        assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))
    # Bounded: the cloth hangs from its corners within its own size, and
    # the pinned corners have not moved.
    span = 0.02 * (shape[0] - 1)
    assert np.all(s.x[:, 2] > 1.0 - span) and np.all(s.x[:, 2] <= 1.0 + 1e-9)
    np.testing.assert_array_equal(s.x[corners], x[corners])
    assert np.abs(s.v).max() < 10.0
