"""Compiled chunks for scenes with force fields (``kernels.stepping`` and
``kernels.adaptive_loop`` with ``ff``, offered by ``Plan.compiled_chunk``):
the bits of x, v, t (and for the adaptive methods the step counts and the
step size) of the Python-driven path (``plan.COMPILED = False``) for every
method with a compiled loop, on a field alone, a field with springs and pins,
a field with planes and a time-dependent field, in both dtypes; a field that
raises mid-chunk leaves the step the Python path leaves; scenes that do not
qualify keep the Python path."""

import numba
import numpy as np
import pytest
from tiers import F32_SLOW

import fastparticles as fp
from fastparticles import methods
from fastparticles import plan as fplan
from fastparticles import plan_compiled
from fastparticles.methods import base as mbase
from fastparticles.methods.adaptive_run import AdaptiveRun
from fastparticles.scene import state_of

FIXED = ["euler", "midpoint", "rk4", "symplectic_euler", "verlet"]


@pytest.fixture(autouse=True)
def _compile_at_once(monkeypatch):
    # These tests compare the compiled loops with the Python path from the
    # first call (the break-even wait has its own test below).
    monkeypatch.setattr(plan_compiled, "FIELD_COMPILE_AFTER", 0)
ADAPTIVE = ["rk45", "dop853"]
DTYPES = [np.float64, F32_SLOW]  # float32 copies: slow tier (tests/tiers.py)

# The loops that take a user's function are compiled in every process (no
# disk cache), 2-9 s per method kind and tuple of functions on 2 cores: the
# default tier checks rk4 (the tableau loop) and dop853 (the adaptive loop,
# which rk45 shares) on the one-field scenes; the other methods and the
# two-field scene are in the slow tier, which CI runs.
DEFAULT_TIER = {"rk4", "dop853"}


def _tier(method, scene=None, adaptive_scenes=("field", "springs_pins", "planes")):
    slow = method not in DEFAULT_TIER or (method == "dop853" and scene is not None
                                          and scene not in adaptive_scenes)
    values = (method,) if scene is None else (method, scene)
    if slow:
        return pytest.param(*values, marks=pytest.mark.slow)
    return method if scene is None else values


@numba.njit
def _swirl(x, v, t):
    # Reads x and v, not t.
    return (-0.7 * x[1] - 0.05 * v[0], 0.7 * x[0] - 0.1 * v[1], -0.3 * x[2] - 0.2 * v[2])


@numba.njit
def _gust(x, v, t):
    # Reads t: the stage times must be the Python path's to the bit.
    return (0.4 * np.sin(7.0 * t + x[1]), -0.3 * np.cos(5.0 * t) * v[2], 1.5 * t - 0.2 * v[2])


def _base(dtype, n=24, seed=3):
    rng = np.random.default_rng(seed)
    s = fp.Scene(dtype=dtype)
    s.add_particles(rng.normal(0.0, 0.6, (n, 3)) + [0.0, 0.0, 1.0],
                    v=rng.normal(0.0, 0.4, (n, 3)), mass=rng.uniform(0.4, 1.7, n))
    return s


def _field_only(dtype):
    s = _base(dtype)
    s.add(fp.ForceField(_swirl))
    return s


def _springs_pins(dtype):
    s = _base(dtype)
    s.add(fp.Gravity((0.2, -0.4, -6.3)))
    s.add(fp.Drag(k=0.013))
    s.add(fp.Springs([[i, i + 1] for i in range(0, 22, 2)], ks=37.0, kd=0.07, rest=0.45))
    s.add(fp.Springs([[i, i + 3] for i in range(0, 20, 3)], ks=11.0, kd=0.02))
    s.add(fp.ForceField(_swirl))
    s.pin([4, 9])
    # Moving pins: the first step's zeroing of their velocities matters.
    s.v = np.random.default_rng(8).normal(0.0, 0.3, (24, 3))
    return s


def _planes(dtype):
    s = _base(dtype)
    s.add(fp.Gravity((0.0, 0.3, -9.1)))
    s.add(fp.ForceField(_swirl))
    s.add(fp.Plane(point=(0.0, 0.0, 0.35), normal=(0.0, 0.0, 1.0), restitution=0.45,
                   friction=0.3))
    s.add(fp.Plane(point=(0.8, 0.0, 0.0), normal=(-1.0, 0.0, 0.0), restitution=0.2,
                   friction=0.15))
    return s


def _time_dependent(dtype):
    s = _base(dtype)
    s.add(fp.Drag(k=0.021))
    s.add(fp.ForceField(_gust))
    s.add(fp.ForceField(_swirl))  # two fields: added into f in the order added
    s.t = 0.37
    return s


SCENES = {"field": _field_only, "springs_pins": _springs_pins, "planes": _planes,
          "time": _time_dependent}


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint8).copy()


def _same(a, b):
    assert a.x.dtype == b.x.dtype
    assert np.array_equal(_bits(a.x), _bits(b.x)) and np.array_equal(_bits(a.v), _bits(b.v))
    assert a.t == b.t and state_of(a).h == state_of(b).h


def _no_python_steps(monkeypatch):
    """Every step of the compiled run must come from a compiled chunk."""
    def refuse(*args):
        raise AssertionError("a step ran from Python")
    for name in ("_generic_step", "_update_step"):
        monkeypatch.setattr(mbase.Method, name, refuse)
    monkeypatch.setattr(AdaptiveRun, "one_step", refuse)


def _fixed(build, method, compiled, monkeypatch, dt=1.3e-3):
    with monkeypatch.context() as m:
        m.setattr(fplan, "COMPILED", compiled)
        if compiled:
            _no_python_steps(m)
        s = build()
        s.step(dt, 61, method=method, check_every=9)
        s.step(dt, 17, method=method, check_every=9)  # a second call resumes
    return s


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method, scene", [_tier(m, sc) for m in FIXED for sc in sorted(SCENES)])
def test_fixed_step_same_bits_as_python(monkeypatch, method, scene, dtype):
    build = lambda: SCENES[scene](dtype)  # noqa: E731
    fast = _fixed(build, method, True, monkeypatch)
    slow = _fixed(build, method, False, monkeypatch)
    _same(fast, slow)
    assert fast.t == slow.t and abs(fast.t - (build().t + 78 * 1.3e-3)) < 1e-12


#: (rtol, atol) per method and dtype size: several guard chunks per call.
TOL = {("rk45", 8): (2e-9, 3e-12), ("dop853", 8): (4e-12, 5e-15),
       ("rk45", 4): (1e-6, 1e-8), ("dop853", 4): (1e-6, 1e-8)}


def _adaptive(build, method, compiled, monkeypatch, span=0.61):
    with monkeypatch.context() as m:
        m.setattr(fplan, "COMPILED", compiled)
        if compiled:
            _no_python_steps(m)
        s = build()
        st = state_of(s)
        system = methods.ParticleSystem(s.plan(), st.f)
        rtol, atol = TOL[(method, np.dtype(s.x.dtype).itemsize)]
        t0 = s.t
        counts = methods.get(method).advance_to(system, st, t0 + span, rtol, atol, check_every=2)
        system = methods.ParticleSystem(s.plan(), st.f)
        counts += methods.get(method).advance_to(system, st, t0 + span + 0.0173, rtol, atol,
                                                 check_every=2)
    return s, counts


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method, scene", [_tier(m, sc) for m in ADAPTIVE for sc in sorted(SCENES)])
def test_adaptive_same_steps_and_bits_as_python(monkeypatch, method, scene, dtype):
    build = lambda: SCENES[scene](dtype)  # noqa: E731
    fast, cf = _adaptive(build, method, True, monkeypatch)
    slow, cs = _adaptive(build, method, False, monkeypatch)
    assert cf == cs and cf[0] >= 4  # accepted, rejected, evaluations; two chunks at least
    _same(fast, slow)


# -- a field that raises inside a chunk -----------------------------------------------
T_FAIL = 0.0427  # in the guard chunk of steps 35..41 (check_every=7, dt=1.1e-3)


@numba.njit
def _swirl_raising(x, v, t):
    if t > T_FAIL:
        raise ValueError("field failed")
    return (-0.7 * x[1] - 0.05 * v[0], 0.7 * x[0] - 0.1 * v[1], -0.3 * x[2] - 0.2 * v[2])


def _raising(fn, dtype=np.float64):
    s = _base(dtype)
    s.add(fp.Gravity((0.2, -0.4, -6.3)))
    s.add(fp.Springs([[i, i + 1] for i in range(0, 22, 2)], ks=37.0, kd=0.07, rest=0.45))
    s.add(fp.ForceField(fn))
    s.pin([4])
    return s


@pytest.mark.parametrize("method", [_tier(m) if m != "dop853" else
                                    pytest.param(m, marks=pytest.mark.slow)
                                    for m in FIXED + ADAPTIVE])
def test_field_raising_mid_chunk_leaves_the_python_step(monkeypatch, method):
    """The raise comes several steps into a guard chunk: x, v and t are
    those of the last whole (accepted) step, the step where the Python path
    stops, not the chunk's start."""
    dt, out = 1.1e-3, []
    for compiled in (True, False):
        monkeypatch.setattr(fplan, "COMPILED", compiled)
        s = _raising(_swirl_raising)
        kw = dict(rtol=3e-10, atol=1e-13) if method in ADAPTIVE else {}
        with pytest.raises(ValueError, match="field failed"):
            s.step(dt, n=100, method=method, check_every=7, **kw)
        out.append(s)
    _same(*out)
    s = out[0]
    assert np.isfinite(s.x).all()
    if method in ADAPTIVE:  # the step's end is a stage: no accepted step passes T_FAIL
        assert 0.0 < s.t <= T_FAIL
    else:
        assert T_FAIL - 2.2e-3 < s.t <= T_FAIL + 1.1e-3
        k = int(round(s.t / dt))
        assert abs(s.t - k * dt) < 1e-15 and k % 7 != 0  # mid-chunk, not a check
        monkeypatch.setattr(fplan, "COMPILED", True)
        ref = _raising(_swirl)  # the same k whole steps, uninterrupted
        ref.step(dt, n=k, method=method, check_every=7)
        _same(s, ref)


# -- which scenes compile --------------------------------------------------------------
def _runner(scene, method):
    return scene._system().compiled_chunk(fp.methods.get(method), state_of(scene), 1e-3)


def test_only_qualifying_scenes_compile(monkeypatch):
    monkeypatch.setattr(fplan, "COMPILED", True)
    for method in FIXED + ADAPTIVE:
        assert _runner(_springs_pins(np.float64), method) is not None
        assert _runner(_time_dependent(np.float64), method) is not None
    assert _runner(_springs_pins(np.float64), "pefrl") is None
    assert _runner(_springs_pins(np.float64), "implicit_euler") is None
    spheres = _planes(np.float64)
    spheres.add_particles([[0.1, 0.2, 1.0]], mass=0.6, radius=0.05)
    assert _runner(spheres, "rk4") is None
    wrapped = _field_only(np.float64)
    wrapped.add(fp.Box(lo=(-5.0, -5.0, -5.0), hi=(5.0, 5.0, 6.0), periodic=(True, False, False)))
    assert _runner(wrapped, "rk4") is None
    pairs = _field_only(np.float64)
    pairs.add(fp.LennardJones(epsilon=0.01, sigma=0.05, cutoff=0.12))
    assert _runner(pairs, "rk4") is None
    monkeypatch.setattr(fplan, "COMPILED", False)
    assert _runner(_field_only(np.float64), "rk4") is None


def test_python_path_until_it_has_cost_what_compiling_would(monkeypatch):
    """A scene with a field steps from Python until its field stage has
    taken FIELD_COMPILE_AFTER evaluations, then compiled: the same bits as
    the Python path throughout; a new scene with the same field and method
    compiles at once."""
    monkeypatch.setattr(plan_compiled, "FIELD_COMPILE_AFTER", 37)
    monkeypatch.setattr(plan_compiled, "_FIELD_LOOPS", set())
    monkeypatch.setattr(fplan, "COMPILED", True)

    def scene():
        s = _base(np.float64, seed=8)
        s.add(fp.ForceField(_swirl))  # the set of compiled loops starts empty
        return s
    a, ref = scene(), scene()
    taken = []
    for _ in range(6):  # rk4: 4 evaluations a step, 3 steps a call
        taken.append(_runner(a, "rk4") is not None)
        a.step(1e-3, n=3, method="rk4", check_every=5)
    monkeypatch.setattr(fplan, "COMPILED", False)
    for _ in range(6):
        ref.step(1e-3, n=3, method="rk4", check_every=5)
    # 12 Python evaluations a call: compiled from the fourth call (36 < 37).
    assert taken == [False, False, False, False, True, True]
    _same(a, ref)
    monkeypatch.setattr(fplan, "COMPILED", True)
    assert _runner(scene(), "rk4") is not None  # already compiled here
    assert _runner(scene(), "verlet") is None  # another loop: waits too
