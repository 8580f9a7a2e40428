"""Compiled fixed-step chunks (``kernels.stepping``, ``Plan.compiled_chunk``):
the same bits as the Python-driven steps (``plan.COMPILED = False``) for
every method that has a loop, every qualifying scene and both dtypes; the
blow-up guard's checks and restores unchanged; scenes that do not qualify
step from Python."""

import numba
import numpy as np
import pytest
from tiers import F32_SLOW

import fastparticles as fp
from fastparticles import _jit, builders
from fastparticles import plan as fplan
from fastparticles import plan_compiled
from fastparticles.errors import InstabilityError
from fastparticles.kernels import stepping as kstep

METHODS = ["rk4", "midpoint", "euler", "symplectic_euler", "verlet"]


@numba.njit
def _push(x, v, t):
    return (0.0, 0.0, 0.0)


def _cloth(dtype=np.float64, planes=False, pins=False, kd=0.04, drag=True, shape=(9, 8)):
    x, structural, shear, corners = builders.cloth(shape, spacing=0.025, origin=(0.1, 0.2, 0.31))
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, mass=0.015)
    s.add(fp.Springs(structural, ks=120.0, kd=kd))
    s.add(fp.Springs(shear, ks=35.0, kd=kd / 3))
    s.add(fp.Gravity((0.4, -0.3, -8.7)))
    if drag:
        s.add(fp.Drag(k=0.0009))
    if pins:
        s.pin(corners[:2])
    if planes:
        s.add(fp.Plane(point=(0.0, 0.0, 0.28), normal=(0.0, 0.0, 1.0), restitution=0.3,
                       friction=0.25))
        s.add(fp.Plane(point=(0.0, 0.25, 0.0), normal=(0.0, -1.0, 0.0), restitution=0.1,
                       friction=0.4))
    # Moving at the start, pinned particles too (set after the pins): the
    # first step's zeroing of the pins' velocities matters.
    s.v = np.random.default_rng(7).normal(0.0, 0.05, x.shape)
    return s


def _run(build, method, compiled, steps=250, dt=3e-4, check_every=37, monkeypatch=None):
    monkeypatch.setattr(fplan, "COMPILED", compiled)
    s = build()
    s.step(dt, steps, method=method, check_every=check_every)
    # A second call: Verlet's reuse flag and the work arrays carry over.
    s.step(dt, 13, method=method, check_every=check_every)
    return s


def _same_bits(a, b):
    for name in ("x", "v"):
        p, q = getattr(a, name), getattr(b, name)
        assert p.dtype == q.dtype
        p, q = np.ascontiguousarray(p), np.ascontiguousarray(q)
        assert np.array_equal(p.view(np.uint8), q.view(np.uint8)), name
    assert a.t == b.t


def _rain(dtype=np.float64):
    """No springs: rk4, midpoint and verlet take the compiled loop with an
    empty incidence (the fused methods take their time-fused pass)."""
    rng = np.random.default_rng(3)
    s = fp.Scene(dtype=dtype)
    s.add_particles(rng.random((150, 3)) * 0.3 + 0.02, v=rng.normal(0.0, 0.4, (150, 3)),
                    mass=0.3)
    s.add(fp.Gravity((0.2, 0.1, -9.3)))
    s.add(fp.Drag(k=0.04))
    s.add(fp.Plane(point=(0.0, 0.0, 0.05), normal=(0.0, 0.0, 1.0), restitution=0.45,
                   friction=0.2))
    return s


SCENES = {
    "rain": _rain,
    "cloth": lambda: _cloth(),
    "cloth_planes_pins": lambda: _cloth(planes=True, pins=True),
    "float32_planes_pins": lambda: _cloth(np.float32, planes=True, pins=True),
    "undamped": lambda: _cloth(kd=0.0, drag=False, pins=True),
}


@pytest.mark.filterwarnings("ignore::fastparticles.StabilityWarning")  # euler on undamped
@pytest.mark.parametrize("scene", [pytest.param(k, marks=pytest.mark.slow) if "float32" in k else k
                                   for k in sorted(SCENES)])
@pytest.mark.parametrize("method", METHODS)
def test_same_bits_as_python_steps(method, scene, monkeypatch):
    build = SCENES[scene]
    a = _run(build, method, True, monkeypatch=monkeypatch)
    b = _run(build, method, False, monkeypatch=monkeypatch)
    _same_bits(a, b)
    # Verlet's reuse flag for the next call too.
    assert a._state.method_data == b._state.method_data
    assert np.isfinite(a.x).all() and not np.array_equal(a.x, build().x)
    if scene == "rain" and method in ("rk4", "verlet"):
        monkeypatch.setattr(fplan, "COMPILED", True)
        assert _runner(build(), method) is not None


@pytest.mark.parametrize("dtype", [np.float64, F32_SLOW])
@pytest.mark.parametrize("method", ["rk4", "verlet", "symplectic_euler"])
def test_staged_size_and_thread_copies(method, dtype, monkeypatch):
    """A cloth of ``STAGED_SPRINGS`` size (the Python path runs the staged
    derivative there, the compiled one the one-pass kernel: same bits), with
    the serial and the parallel copies forced in turn."""
    def build():
        return _cloth(dtype, planes=True, pins=True, shape=(40, 26))
    assert fplan.STAGED_SPRINGS[0] <= 40 * 26 < fplan.STAGED_SPRINGS[1]
    plain = _run(build, method, False, steps=60, check_every=11, monkeypatch=monkeypatch)
    for copy in ("serial", "parallel"):
        monkeypatch.setattr(_jit, "FORCE", copy)
        got = _run(build, method, True, steps=60, check_every=11, monkeypatch=monkeypatch)
        _same_bits(got, plain)


def test_no_checks(monkeypatch):
    """``check_every=0``: no guard chunks; calls of ``COMPILED_WORK``
    particle-steps (here 3 steps of the 72 particles), still the same bits."""
    monkeypatch.setattr(fp.methods.base, "COMPILED_WORK", 250)
    calls = []
    kernel = kstep.tableau_chunk

    def counted(*args):
        calls.append(args[1])
        kernel(*args)
    monkeypatch.setattr(kstep, "tableau_chunk", counted)
    a = _run(lambda: _cloth(planes=True), "rk4", True, check_every=0, monkeypatch=monkeypatch)
    assert calls == [3] * 83 + [1] + [3] * 4 + [1]  # 250 steps, then 13
    b = _run(lambda: _cloth(planes=True), "rk4", False, check_every=0, monkeypatch=monkeypatch)
    _same_bits(a, b)


def _runner(scene, method):
    system = scene._system()
    return system.compiled_chunk(fp.methods.get(method), scene._state, 1e-4)


def test_only_qualifying_scenes_compile(monkeypatch):
    assert _runner(_cloth(planes=True, pins=True), "rk4") is not None
    assert _runner(_cloth(), "verlet") is not None
    monkeypatch.setattr(plan_compiled, "FIELD_COMPILE_AFTER", 0)  # at once
    field = _cloth()
    field.add(fp.ForceField(_push))
    assert _runner(field, "rk4") is not None  # fields: tests/test_compiled_fields.py
    field.add(fp.LennardJones(epsilon=0.01, sigma=0.02, cutoff=0.05))
    assert _runner(field, "rk4") is None  # pair forces step from Python
    assert _runner(_cloth(), "pefrl") is None  # no compiled loop for it
    monkeypatch.setattr(fplan, "COMPILED", False)
    assert _runner(_cloth(), "rk4") is None


class _Counting(fp.methods.ParticleSystem):
    """A system whose force evaluations are seen from Python."""

    calls = 0

    def accel(self, xs, vs, t, a):
        type(self).calls += 1
        super().accel(xs, vs, t, a)


def test_overridden_hooks_step_from_python():
    """A system that overrides a step hook steps from Python, so the
    override is called (the compiled loop would skip it)."""
    s = _cloth()
    system = _Counting(s.plan(), s._state.f)
    assert system.compiled_chunk(fp.methods.get("verlet"), s._state, 1e-4) is None
    fp.methods.get("verlet").advance(system, s._state, 2e-4, 9, check_every=4)
    assert _Counting.calls == 18  # damped springs and drag: two per step


def test_blow_up_restores_the_same_check(monkeypatch):
    """A step far above the stable limit: the compiled chunks blow up, the
    guard raises at the same check and restores the same state as the
    Python-driven steps."""
    out = []
    for compiled in (True, False):
        monkeypatch.setattr(fplan, "COMPILED", compiled)
        s = _cloth(planes=True, pins=True)
        limit = s.stable_dt("rk4")
        with pytest.warns(fp.StabilityWarning), pytest.raises(InstabilityError):
            s.step(limit * 7.0, 4000, method="rk4", check_every=29)
        out.append(s)
    _same_bits(*out)
    assert np.isfinite(out[0].x).all()
    assert round(out[0].t / (out[0].stable_dt("rk4") * 7.0)) % 29 == 0


@pytest.mark.parametrize("method", ["rk4", "verlet"])
def test_run_records_the_same_frames(method, monkeypatch):
    """``Scene.run``: one guard over the run, a compiled call per recorded
    frame's chunk of steps; the same frames and times."""
    out = []
    for compiled in (True, False):
        monkeypatch.setattr(fplan, "COMPILED", compiled)
        s = _cloth(planes=True, pins=True)
        out.append(s.run(0.05, dt=2.5e-4, method=method, record_every=23, record_v=True,
                         check_every=31))
    a, b = out
    assert np.array_equal(a.t, b.t) and a.steps == b.steps == 200
    assert np.array_equal(a.x.view(np.uint8), b.x.view(np.uint8))
    assert np.array_equal(a.v.view(np.uint8), b.v.view(np.uint8))
