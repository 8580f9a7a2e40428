"""The compiled adaptive loop (``kernels.adaptive_loop``, offered by
``Plan.compiled_chunk``) for ``rk45`` and ``dop853``: the same accepted and
rejected steps, derivative evaluations and bits of x, v, t and the step size
as the Python-driven loop (``plan.COMPILED = False``), on a pinned cloth and
a field-free drag projectile in both dtypes, at tolerances other than the
defaults, and the same with planes (contact events); the guard's checks,
restores and messages, and the failures of the loop, unchanged; scenes with
pair forces keep the Python loop."""

import numba
import numpy as np
import pytest
from tiers import F32_SLOW

import fastparticles as fp
from fastparticles import _jit, builders
from fastparticles import guard as fguard
from fastparticles import methods
from fastparticles import plan as fplan
from fastparticles import plan_compiled
from fastparticles.kernels import adaptive_loop as kadapt
from fastparticles.methods.adaptive_run import AdaptiveRun
from fastparticles.scene import state_of

METHODS = ["rk45", "dop853"]
DTYPES = [np.float64, F32_SLOW]  # float32 copies: slow tier (tests/tiers.py)


def _cloth(dtype=np.float64, planes=False, shape=(7, 6)):
    x, structural, shear, corners = builders.cloth(shape, spacing=0.025, origin=(0.1, 0.2, 0.31))
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, mass=0.015)
    s.add(fp.Springs(structural, ks=140.0, kd=0.03))
    s.add(fp.Springs(shear, ks=35.0, kd=0.01))
    s.add(fp.Gravity((0.4, -0.3, -8.7)))
    s.add(fp.Drag(k=0.0009))
    s.pin(corners[:2])
    if planes:
        s.add(fp.Plane(point=(0.0, 0.0, 0.28), normal=(0.0, 0.0, 1.0), restitution=0.3,
                       friction=0.25))
    # Moving at the start, the pins too: restart's zeroing of them matters.
    s.v = np.random.default_rng(11).normal(0.0, 0.05, x.shape)
    return s


def _projectile(dtype=np.float64):
    """Gravity and drag only: independent particles, no springs."""
    rng = np.random.default_rng(5)
    s = fp.Scene(dtype=dtype)
    s.add_particles(rng.normal(0.0, 1.0, (40, 3)), v=rng.normal(0.0, 3.0, (40, 3)),
                    mass=rng.uniform(0.5, 2.0, 40))
    s.add(fp.Gravity((0.3, -0.2, -9.6)))
    s.add(fp.Drag(k=0.7))
    return s


def _bouncing(dtype=np.float64):
    """The projectile over a floor and a wall: contact events, bounces,
    resting and sliding particles."""
    s = _projectile(dtype)
    s.add(fp.Plane(point=(0.0, 0.0, -1.5), normal=(0.0, 0.0, 1.0), restitution=0.6,
                   friction=0.3))
    s.add(fp.Plane(point=(2.0, 0.0, 0.0), normal=(-1.0, 0.0, 0.0), restitution=0.4,
                   friction=0.1))
    return s


SCENES = {"cloth": _cloth, "projectile": _projectile, "bouncing": _bouncing,
          "cloth_planes": lambda dtype=np.float64: _cloth(dtype, planes=True)}
TOL = {"rk45": (3e-5, 2e-8), "dop853": (2e-8, 5e-11)}


def _system(s):
    return methods.ParticleSystem(s.plan(), state_of(s).f)


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint8).copy()


def _advance(build, method, compiled, monkeypatch, t_end=0.06, check_every=3, h=None):
    monkeypatch.setattr(fplan, "COMPILED", compiled)
    s = build()
    st = state_of(s)
    if h is not None:
        st.h = h  # a first step far too large: rejections
    rtol, atol = TOL[method]
    counts = methods.get(method).advance_to(_system(s), st, t_end, rtol, atol,
                                            check_every=check_every)
    # A second call resumes from the kept step size and work arrays.
    counts2 = methods.get(method).advance_to(_system(s), st, t_end + 0.0137, rtol, atol,
                                             check_every=check_every)
    return s, counts, counts2


def _same(a, b):
    sa, sb = a[0], b[0]
    assert a[1] == b[1] and a[2] == b[2]  # accepted, rejected, derivative evaluations
    assert np.array_equal(_bits(sa.x), _bits(sb.x)) and np.array_equal(_bits(sa.v), _bits(sb.v))
    assert sa.t == sb.t and state_of(sa).h == state_of(sb).h


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("scene", sorted(SCENES))
@pytest.mark.parametrize("method", METHODS)
def test_same_steps_and_bits_as_the_python_loop(monkeypatch, method, scene, dtype):
    build = lambda: SCENES[scene](dtype)  # noqa: E731
    t_end = 0.06 if scene.startswith("cloth") else 2.5
    fast = _advance(build, method, True, monkeypatch, t_end=t_end)
    slow = _advance(build, method, False, monkeypatch, t_end=t_end)
    _same(fast, slow)
    assert fast[1][0] > 6 and fast[0].x.dtype == dtype  # several guard chunks


@pytest.mark.parametrize("method", METHODS)
def test_rejections_the_same(monkeypatch, method):
    fast = _advance(_cloth, method, True, monkeypatch, h=0.05)
    slow = _advance(_cloth, method, False, monkeypatch, h=0.05)
    _same(fast, slow)
    assert fast[1][1] > 0  # the forced first step was rejected


@pytest.mark.parametrize("check_every", [0, 1, 5])
def test_bits_do_not_depend_on_the_guard_chunks(monkeypatch, check_every):
    ref = _advance(_cloth, "dop853", False, monkeypatch, check_every=3)
    _same(_advance(_cloth, "dop853", True, monkeypatch, check_every=check_every), ref)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
def test_run_lands_on_each_record_time(monkeypatch, method, dtype):
    def run(compiled):
        monkeypatch.setattr(fplan, "COMPILED", compiled)
        s = _cloth(dtype)
        tr = s.run(0.043, dt=1e-3, method=method, record_every=6, rtol=1e-4, atol=3e-7,
                   check_every=4)
        return s, tr

    (a, ta), (b, tb) = run(True), run(False)
    assert ta.steps == tb.steps and np.array_equal(ta.t, tb.t)
    assert np.array_equal(_bits(ta.x), _bits(tb.x))
    assert ta.t[-1] == 0.043 and ta.t[1] == 6e-3  # lands exactly on record times
    assert a.t == b.t == 0.043


def _push(x, v, t):
    return (0.0, 0.0, 0.1)


def test_no_python_step_where_compiled(monkeypatch):
    """The compiled path runs no ``AdaptiveRun.one_step``, planes and force
    fields too; with a pair force the Python loop runs."""
    calls = []
    orig = AdaptiveRun.one_step

    def counted(self, h):
        calls.append(h)
        return orig(self, h)

    monkeypatch.setattr(AdaptiveRun, "one_step", counted)
    monkeypatch.setattr(fplan, "COMPILED", True)
    s = _cloth()
    s.run(0.02, method="rk45", rtol=1e-5, atol=1e-8)
    s = _cloth(planes=True)
    s.run(0.02, method="dop853", rtol=1e-5, atol=1e-8)
    assert calls == [] and s.t == 0.02
    monkeypatch.setattr(plan_compiled, "FIELD_COMPILE_AFTER", 0)  # fields: at once
    s = _cloth()
    s.add(fp.ForceField(numba.njit(_push)))
    s.run(0.02, method="rk45", rtol=1e-5, atol=1e-8)
    assert calls == []  # force fields compile too (tests/test_compiled_fields.py)
    s.add(fp.LennardJones(epsilon=0.01, sigma=0.02, cutoff=0.05))
    s.run(0.03, method="rk45", rtol=1e-5, atol=1e-8)
    assert len(calls) > 0


def _fail(method, compiled, monkeypatch, **kw):
    monkeypatch.setattr(fplan, "COMPILED", compiled)
    s = _cloth()
    s.t = 1.0e12  # the smallest step t resolves is 3.6e-3 s: tight tolerances underflow
    with pytest.raises(fp.InstabilityError) as e:
        s.run(1.0e12 + 0.5, method=method, **kw)
    return s, e.value


@pytest.mark.parametrize("method", METHODS)
def test_underflow_the_same_message_and_state(monkeypatch, method):
    kw = dict(rtol=1e-13, atol=1e-16)
    a, ea = _fail(method, True, monkeypatch, **kw)
    b, eb = _fail(method, False, monkeypatch, **kw)
    assert "underflowed" in str(ea) and str(ea) == str(eb)
    assert (ea.step, ea.good_step, ea.t) == (eb.step, eb.good_step, eb.t)
    assert np.array_equal(_bits(a.x), _bits(b.x)) and np.array_equal(_bits(a.v), _bits(b.v))
    assert a.t == b.t == ea.t and state_of(a).h == state_of(b).h


def test_max_steps_the_same_message_and_state(monkeypatch):
    a, ea = _fail("dop853", True, monkeypatch, rtol=1e-6, atol=1e-9, max_steps=9)
    b, eb = _fail("dop853", False, monkeypatch, rtol=1e-6, atol=1e-9, max_steps=9)
    assert "9 accepted steps (max_steps=9)" in str(ea) and str(ea) == str(eb)
    assert np.array_equal(_bits(a.x), _bits(b.x)) and a.t == b.t == ea.t > 1.0e12


@pytest.mark.parametrize("method", METHODS)
def test_guard_restores_the_last_good_check(monkeypatch, method):
    """A failed check inside the compiled run puts back x, v, t and h of the
    last passed check and says so, as the Python loop does."""
    monkeypatch.setattr(fguard, "GROWTH", 0.008)  # |v| of 0.83 m/s is a "blow-up"

    def run(compiled):
        monkeypatch.setattr(fplan, "COMPILED", compiled)
        s = _cloth()
        s.v = s.v * 0  # at rest: growth comes from gravity, over several checks
        with pytest.raises(fp.InstabilityError) as e:
            s.run(0.5, method=method, rtol=1e-7, atol=1e-10, check_every=3)
        return s, e.value

    (a, ea), (b, eb) = run(True), run(False)
    assert "grew without bound" in str(ea) and str(ea) == str(eb)
    assert ea.good_step == eb.good_step > 0 and ea.good_step % 3 == 0
    assert np.array_equal(_bits(a.x), _bits(b.x)) and np.array_equal(_bits(a.v), _bits(b.v))
    assert a.t == b.t == ea.t and state_of(a).h == state_of(b).h


def test_non_finite_start_caught(monkeypatch):
    monkeypatch.setattr(fplan, "COMPILED", True)
    s = _cloth()
    s.v[4, 1] = np.nan  # into the view: no setter sees it, the guard's start scan does
    with pytest.raises(fp.InstabilityError, match="non-finite"):
        s.run(0.01, method="dop853", rtol=1e-6, atol=1e-9)
    assert s.t == 0.0 and np.isnan(s.v[4, 1])


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
def test_staged_size_and_thread_copies(monkeypatch, method, dtype):
    """A cloth of ``STAGED_SPRINGS`` size with planes (the staged
    derivative), the serial and the parallel copies forced in turn."""
    def build():
        return _cloth(dtype, planes=True, shape=(40, 26))
    assert fplan.STAGED_SPRINGS[0] <= 40 * 26 < fplan.STAGED_SPRINGS[1]
    plain = _advance(build, method, False, monkeypatch, t_end=0.015, check_every=4)
    for copy in ("serial", "parallel"):
        monkeypatch.setattr(_jit, "FORCE", copy)
        _same(_advance(build, method, True, monkeypatch, t_end=0.015, check_every=4), plain)


def test_no_checks_calls_of_compiled_work(monkeypatch):
    """``check_every=0``: calls of about ``COMPILED_WORK`` particle-steps
    (here 250 // 40 = 6 accepted steps), still the same bits."""
    monkeypatch.setattr(fp.methods.base, "COMPILED_WORK", 250)
    calls = []
    kernel = kadapt.adaptive_chunk

    def counted(*args):
        got = kernel(*args)
        calls.append((args[-1], got[4]))
        return got
    monkeypatch.setattr(kadapt, "adaptive_chunk", counted)
    a = _advance(_bouncing, "rk45", True, monkeypatch, t_end=1.5, check_every=0)
    assert len(calls) > 3 and all(c == 6 for c, _ in calls)
    # Full calls but the last of each of the two advance_to calls.
    assert sum(done == 6 for _, done in calls) >= len(calls) - 2
    _same(a, _advance(_bouncing, "rk45", False, monkeypatch, t_end=1.5, check_every=0))
