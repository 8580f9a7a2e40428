"""Pins hold still; plan() names exactly the stages that run."""

import numba
import numpy as np
import pytest

import fastparticles as fp
from helpers import EULERS


@numba.njit
def shove(x, v, t):
    return (100.0, -50.0 * t, 30.0)


@pytest.mark.parametrize("method", EULERS)
def test_pinned_particles_do_not_move(method):
    x, structural, shear, corners = fp.builders.cloth((6, 5), spacing=0.1, origin=(0, 0, 1))
    s = fp.Scene()
    s.add_particles(x, v=np.ones_like(x))
    s.add(fp.Springs(structural, ks=300.0, kd=0.5))
    s.add(fp.Gravity())
    s.add(fp.Drag(0.1))
    s.add(fp.ForceField(shove))
    s.add(fp.Plane(point=(0, 0, 1.05), normal=(0, 0, -1)))  # a ceiling a pin sits under
    s.pin(corners)
    x_pinned = s.x[corners].copy()
    assert np.all(s.v[corners] == 0) and np.all(s.inv_mass[corners] == 0)
    s.step(1e-3, n=200, method=method)
    s.v[corners[0]] = [5.0, 5.0, 5.0]  # a user's write: pins still hold
    s.step(1e-3, n=200, method=method)
    np.testing.assert_array_equal(s.x[corners], x_pinned)
    free = np.setdiff1d(np.arange(s.n), corners)
    assert np.all(np.linalg.norm(s.x[free] - x[free], axis=1) > 1e-3)


@pytest.mark.parametrize("method", EULERS)
def test_pinned_in_fused_path(method):
    s = fp.Scene()
    s.add_particles([[0, 0, 1], [1, 0, 1]], v=[[1, 0, 0], [1, 0, 0]])
    s.add(fp.Gravity())
    s.pin([1])
    assert s.plan(method).stages == ["pins", f"fused_{method}"]
    s.v[1] = [3.0, 0, 0]
    s.step(1e-2, n=50, method=method)
    np.testing.assert_array_equal(s.x[1], [1, 0, 1])
    assert s.x[0, 0] == pytest.approx(0.5)


def scene_with(*items, n=4):
    s = fp.Scene()
    s.add_particles(np.arange(3 * n, dtype=float).reshape(n, 3))
    for it in items:
        s.add(it)
    return s


@numba.njit
def nothing(x, v, t):
    return (0.0, 0.0, 0.0)


@pytest.mark.parametrize("items, method, stages", [
    ((), "euler", ["fused_euler"]),
    ((fp.Gravity(),), "euler", ["fused_euler"]),
    ((fp.Gravity(), fp.Drag(0.1), fp.Plane()), "symplectic_euler", ["fused_symplectic_euler"]),
    ((fp.Drag(0.0),), "euler", ["fused_euler"]),
    ((fp.Springs([[0, 1]]),), "euler", ["clear_forces", "springs", "gather_accel", "euler"]),
    ((fp.Springs([[0, 1]]), fp.Gravity(), fp.Plane()), "symplectic_euler",
     ["clear_forces", "gravity", "springs", "gather_accel", "symplectic_euler", "planes"]),
    ((fp.ForceField(nothing), fp.Drag(0.2)), "euler",
     ["clear_forces", "drag", "force_fields", "gather_accel", "euler"]),
])
def test_plan_stages(items, method, stages):
    s = scene_with(*items)
    assert s.plan(method).stages == stages


def test_plan_text_names_only_what_runs():
    s = scene_with(fp.Springs([[0, 1], [1, 2]], ks=10.0), fp.Gravity(), n=3)
    text = str(s.plan("symplectic_euler"))
    assert "springs (2 in 1 set(s)" in text and "gravity" in text
    for absent in ("drag", "plane", "pin", "force field", "fused"):
        assert absent not in text.lower()
    s.add(fp.Plane())
    s.pin([2])
    text = str(s.plan("symplectic_euler"))
    assert "planes (1)" in text and "pins (hold 1 particles)" in text
    rain = scene_with(fp.Gravity(), fp.Drag(0.1), fp.Plane())
    text = str(rain.plan("euler"))
    assert "fused euler" in text and "springs" not in text


def test_plan_rebuilt_after_changes():
    s = scene_with(fp.Gravity())
    assert s.plan().stages == ["fused_euler"]
    s.add(fp.Springs([[0, 1]]))
    assert "springs" in s.plan().stages
    s.add_particles([[9, 9, 9]])
    assert s.plan().n == 5


def test_one_plan_per_scene_contents_shared_by_every_method():
    # scene.plan(method) is the scene's one plan seen by that method: the
    # same CSR structures, its own text and stages.
    s = scene_with(fp.Springs([[0, 1], [1, 2]], ks=10.0), fp.Gravity(), n=3)
    base = s.plan()
    for m in fp.methods():
        view = s.plan(m)
        assert view.plan is base and view.springs is base.springs
        assert view.stages[-1] == m and f"method {m}" in str(view)
    s.add(fp.Drag(0.3))
    assert s.plan() is not base and s.plan("rk4").plan is s.plan()
