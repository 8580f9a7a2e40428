"""Runs land exactly on their recorded times: ``t0 + k dt`` as one product,
and ``t_end`` itself at the end when the steps span it within rounding
(``methods.step_time``)."""

import os

import numba
import numpy as np
import pytest

import fastparticles as fp
from fastparticles import runner
from fastparticles.scenefile import load_scene

EXAMPLES = os.path.join(os.path.dirname(__file__), os.pardir, "examples")


def falling(n=3, dtype=np.float64):
    s = fp.Scene(dtype=dtype)
    s.add_particles(np.arange(3.0 * n).reshape(n, 3), v=[[0.3, -0.2, 1.1]] * n)
    s.add(fp.Gravity((0.0, 0.0, -7.3)))
    s.add(fp.Drag(k=0.04))
    return s


@pytest.mark.parametrize("method", ["symplectic_euler", "rk4", "implicit_euler"])
@pytest.mark.parametrize("t_end, dt, every", [(2.0, 1e-3, 20), (2.0, 1e-3, 7), (0.7, 0.1, 1),
                                              (3.0, 5e-4, 40), (0.3, 0.1, None)])
def test_run_ends_on_t_end_and_records_products(method, t_end, dt, every):
    s = falling()
    traj = s.run(t_end, dt=dt, method=method, record_every=every)
    n = int(round(t_end / dt))
    ks = list(range(0, n, every or n)) + [n]
    assert traj.t[-1] == t_end and s.t == t_end
    assert traj.steps == n
    want = [k * dt for k in ks[:-1]] + [t_end]
    assert traj.t.tolist() == want  # bit for bit: products, not a running sum


def test_run_from_a_later_start_lands_on_t_end():
    s = falling()
    s.t = 1.25
    traj = s.run(3.05, dt=0.01, record_every=30, method="verlet")
    assert traj.t[-1] == 3.05 and s.t == 3.05
    assert traj.t[1] == 1.25 + 30 * 0.01 and traj.t[2] == 1.25 + 60 * 0.01


def test_a_span_that_is_not_whole_steps_ends_on_the_last_step():
    s = falling()
    traj = s.run(1.0, dt=0.3, method="symplectic_euler", record_every=2)
    assert traj.steps == 3
    assert traj.t.tolist() == [0.0, 2 * 0.3, 3 * 0.3] and s.t == 3 * 0.3 != 1.0


def test_x_and_v_are_those_of_the_same_steps():
    # Landing on t_end moves only t: x and v are bit for bit those of the
    # same number of steps taken by one step() call (no force reads t here).
    a, b = falling(), falling()
    traj = a.run(2.0, dt=1e-3, record_every=20, record_v=True, method="symplectic_euler")
    b.step(1e-3, n=2000, method="symplectic_euler")
    assert np.array_equal(traj.x[-1], b.x) and np.array_equal(traj.v[-1], b.v)
    assert np.array_equal(a.x, b.x) and a.t == 2.0


@numba.njit(cache=True)
def _spin(x, t):
    return (-x[1], x[0], 0.2)


def test_tracers_run_lands_on_t_end():
    tr = fp.Tracers([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]], field=_spin)
    traj = tr.run(2.0, dt=1e-3, record_every=20, method="rk4")
    assert traj.t[-1] == 2.0 and tr.t == 2.0
    assert traj.t[5] == 100 * 1e-3
    # The x of a circle of radius 1 after 2 s: (cos 2, sin 2), to rk4 accuracy.
    np.testing.assert_allclose(traj.x[-1, 0, :2], [np.cos(2.0), np.sin(2.0)], atol=1e-9)


@pytest.mark.parametrize("name", ["rain", "chain", "cloth", "fountain"])
def test_examples_end_on_their_t_end(name, tmp_path):
    # fastparticles run's path (runner.run_file, what the command calls)
    # and load_scene(...).run(), shortened: the file's t_end kept, dt larger.
    path = os.path.join(EXAMPLES, f"{name}.toml")
    t_end = load_scene(path).settings.t_end
    dt = {"rain": 1e-2, "chain": 1e-3, "cloth": 5e-4, "fountain": 1e-2}[name]
    every = int(round(0.1 / dt))
    out = tmp_path / f"{name}.npz"
    runner.run_file(path, out, dt=dt, record_every=every)
    got = fp.load_trajectory(out)
    assert got.t[-1] == t_end
    assert got.t[:-1].tolist() == (np.arange(len(got.t) - 1) * every * dt).tolist()
    traj = load_scene(path, dt=dt, record_every=every).run()
    assert traj.t.tolist() == got.t.tolist()


def test_adaptive_tracers_with_a_tiny_dt_still_run():
    # dt only sets the recording grid of rk45; without record_every it plays
    # no part, and a dt whose step count overflows must not be an error.
    tr = fp.Tracers([[1.0, 0.0, 0.0]], field=_spin)
    traj = tr.run(0.5, dt=1e-320, method="rk45")
    assert traj.t.tolist() == [0.0, 0.5] and tr.t == 0.5
    np.testing.assert_allclose(traj.x[-1, 0, :2], [np.cos(0.5), np.sin(0.5)], atol=1e-5)
