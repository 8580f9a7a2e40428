"""scene.stable_dt(method) against the formulas of docs/numerics.md, computed
here, and the StabilityWarning of step/run."""

import math
import warnings

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods, stability

Y_IMAG = {"symplectic_euler": 2.0, "verlet": 2.0, "rk4": 2 * math.sqrt(2)}


def chain(n, ks, m, kd=0.0):
    s = fp.Scene()
    s.add_particles(np.c_[np.arange(n, dtype=float), np.zeros(n), np.zeros(n)], mass=m)
    pairs = np.c_[np.arange(n - 1), np.arange(1, n)]
    s.add(fp.Springs(pairs, ks=ks, kd=kd))
    return s


def test_limits_match_theory():
    assert stability.limits(methods.get("symplectic_euler")) == (2.0, 2.0)
    assert stability.limits(methods.get("verlet")) == (2.0, 2.0)
    yi, yr = stability.limits(methods.get("rk4"))
    assert yi == pytest.approx(2 * math.sqrt(2), rel=1e-8)
    # RK4 on the real axis: 1 + z + z^2/2 + z^3/6 + z^4/24 = 1 at z ~ -2.7853.
    assert yr == pytest.approx(2.785293563, rel=1e-8)
    assert stability.limits(methods.get("euler")) == (0.0, 2.0)
    assert stability.limits(methods.get("midpoint"))[0] == 0.0 and stability.limits(methods.get("midpoint"))[1] == 2.0
    assert stability.limits(methods.get("implicit_euler")) == (math.inf, math.inf)


@pytest.mark.parametrize("method", sorted(Y_IMAG))
def test_uniform_chain(method):
    ks, m = 400.0, 0.25
    s = chain(10, ks, m)
    omega = 2 * math.sqrt(ks / m)  # Gershgorin bound for a chain
    # (RK limits come from a bisection on |R(iy)| = 1, to about 1e-10.)
    assert s.stable_dt(method) == pytest.approx(Y_IMAG[method] / omega, rel=1e-9)


def test_lightest_particle_sets_it():
    # Two springs of different stiffness and masses: the Gershgorin row of the
    # light middle particle, sum ks (1/m_i + 1/sqrt(m_i m_j)), is the largest.
    s = fp.Scene()
    s.add_particles([[0, 0, 0], [1, 0, 0], [2, 0, 0]], mass=[2.0, 0.1, 3.0])
    s.add(fp.Springs([[0, 1], [1, 2]], ks=[50.0, 80.0], kd=0.0))
    m = [2.0, 0.1, 3.0]
    rows = [50 * (1 / m[0] + 1 / math.sqrt(m[0] * m[1])),
            50 * (1 / m[1] + 1 / math.sqrt(m[0] * m[1])) + 80 * (1 / m[1] + 1 / math.sqrt(m[1] * m[2])),
            80 * (1 / m[2] + 1 / math.sqrt(m[1] * m[2]))]
    omega = math.sqrt(max(rows))
    assert s.stable_dt("symplectic_euler") == pytest.approx(2 / omega, rel=1e-12)
    an = stability.analysis(s.plan())
    assert an.particle == 1 and an.spring == 1


def test_spring_to_pinned_particle():
    # A mass on a spring to a wall: omega = sqrt(ks / m) exactly.
    s = fp.Scene()
    s.add_particles([[0, 0, 0], [1, 0, 0]], mass=0.5)
    s.add(fp.Springs([[0, 1]], ks=200.0, kd=0.0))
    s.pin([0])
    assert s.stable_dt("verlet") == pytest.approx(2 / math.sqrt(200.0 / 0.5), rel=1e-12)


def test_drag_real_axis():
    s = fp.Scene()
    s.add_particles([[0, 0, 0], [1, 0, 0]], mass=[2.0, 0.5])
    s.add(fp.Drag(k=3.0))
    c = 3.0 / 0.5  # the lightest free particle
    assert s.stable_dt("euler") == pytest.approx(2 / c, rel=1e-12)  # k dt / m < 2
    assert s.stable_dt("symplectic_euler") == pytest.approx(2 / c, rel=1e-12)
    assert s.stable_dt("rk4") == pytest.approx(2.785293563 / c, rel=1e-8)
    assert s.stable_dt("implicit_euler") == math.inf


def test_euler_on_springs():
    ks, m, kd = 400.0, 0.25, 0.5
    assert chain(5, ks, m).stable_dt("euler") == 0.0  # undamped: unstable at any dt
    omega2 = 4 * ks / m
    c = 4 * kd / m  # the damping rate of the stiffest mode, same Gershgorin bound
    got = chain(5, ks, m, kd=kd).stable_dt("euler")
    assert got == pytest.approx(min(c / omega2, 2 / c), rel=1e-12)


def test_no_limit():
    s = fp.Scene()
    s.add_particles(np.zeros((3, 3)))
    s.add(fp.Gravity())
    for m in fp.methods():
        assert s.stable_dt(m) == math.inf
    assert chain(4, 1e6, 1e-3).stable_dt("implicit_euler") == math.inf


def test_unknown_method():
    with pytest.raises(ValueError, match="method"):
        chain(3, 1.0, 1.0).stable_dt("leapfrog")


def test_estimate_is_the_measured_boundary():
    # A two-mass spring (omega^2 = 2 ks / m, and Gershgorin is exact here):
    # symplectic Euler stays bounded just below stable_dt and blows up just above.
    def make():
        s = fp.Scene()
        s.add_particles([[0, 0, 0], [1.1, 0, 0]])
        s.add(fp.Springs([[0, 1]], ks=100.0, kd=0.0, rest=1.0))
        return s

    dt = make().stable_dt("symplectic_euler")
    assert dt == pytest.approx(2 / math.sqrt(200.0), rel=1e-12)
    ok = make()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ok.step(0.98 * dt, n=3000, method="symplectic_euler")
    assert np.abs(ok.x).max() < 50
    bad = make()
    with pytest.warns(fp.StabilityWarning), pytest.raises(fp.InstabilityError):
        bad.step(1.05 * dt, n=3000, method="symplectic_euler")


def test_warning_from_step_and_run():
    s = chain(3, 1e4, 1.0)
    limit = s.stable_dt("rk4")
    with pytest.warns(fp.StabilityWarning, match="stable_dt") as rec:
        s.step(1.5 * limit, n=1, method="rk4")
    assert rec[0].filename == __file__  # points at the caller
    assert issubclass(fp.StabilityWarning, RuntimeWarning)
    with pytest.warns(fp.StabilityWarning):
        s.run(s.t + 2 * limit, dt=1.5 * limit, method="rk4", check_every=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s.step(0.5 * limit, n=2, method="rk4")
        s.step(1.0, n=1, method="rk45")  # adaptive: its own steps, no warning
        s.step(1.0, n=0, method="rk4")  # no steps, no warning


def test_cache_follows_scene_changes():
    s = chain(3, 100.0, 1.0)
    a = s.stable_dt("verlet")
    s.add(fp.Springs([[0, 2]], ks=1e4, kd=0.0))
    assert s.stable_dt("verlet") < a


def test_implicit_euler_is_limited_by_the_forces_it_takes_explicitly():
    # Implicit Euler carries springs and drag in its CG operator, but takes
    # pair forces explicitly (through f0): for those its step is a symplectic
    # Euler step, omega h < 2 with omega^2 = 2 kn / m_min.  It used to report
    # no limit at all for a contact scene.
    kn, m_min = 3.7e3, 0.013
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.5, 0.0]],
                    mass=[0.05, m_min, 0.02], radius=0.2)
    s.add(fp.Contact(stiffness=kn, damping=0.0, friction=0.0))
    want = 2.0 / np.sqrt(2.0 * kn / m_min)
    assert s.stable_dt("implicit_euler") == pytest.approx(want, rel=1e-12)
    assert s.stable_dt("symplectic_euler") == pytest.approx(want, rel=1e-12)
    # Stiff springs limit symplectic Euler further, but not implicit Euler.
    s.add(fp.Springs([[0, 1], [1, 2]], ks=5e5, kd=0.0))
    assert s.stable_dt("symplectic_euler") < 0.5 * want
    assert s.stable_dt("implicit_euler") == pytest.approx(want, rel=1e-12)
