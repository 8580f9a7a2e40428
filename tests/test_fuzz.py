"""Fuzzed input over the public entry points: only ValueError/TypeError,
never a crash, never a changed scene after an error."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import fastparticles as fp

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])

weird_floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                         st.sampled_from([0.0, -0.0, 1e-320, 1e308, -1e308, 1e39, 1e-46]))
dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.uint16, np.bool_,
                          np.complex128, np.float16])


@st.composite
def arrays(draw, max_dims=3):
    shape = draw(hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=5))
    dt = draw(dtypes)
    if np.dtype(dt).kind == "f":
        elements = weird_floats.filter(lambda v: np.isnan(v) or abs(v) <= np.finfo(dt).max)
        arr = draw(hnp.arrays(dt, shape, elements=elements))
    else:
        arr = draw(hnp.arrays(dt, shape))
    how = draw(st.sampled_from(["plain", "readonly", "strided", "fortran", "list"]))
    if how == "readonly":
        arr.setflags(write=False)
    elif how == "strided" and arr.ndim >= 1 and arr.shape[0] >= 1:
        arr = np.repeat(arr, 2, axis=0)[::2]
    elif how == "fortran":
        arr = np.asfortranarray(arr)
    elif how == "list":
        return arr.tolist()
    return arr


index_like = st.one_of(
    arrays(max_dims=2),
    st.lists(st.integers(min_value=-2**70, max_value=2**70), max_size=6),
    st.lists(st.lists(st.integers(min_value=-10, max_value=2**63 - 1), min_size=2, max_size=2),
             max_size=4),
    st.lists(st.floats(), max_size=3),
)


def base_scene(dtype):
    s = fp.Scene(dtype=dtype)
    s.add_particles([[0, 0, 1], [1, 0, 1], [0, 1, 1]], v=[[0, 0, -1]] * 3)
    s.add(fp.Gravity())
    s.add(fp.Springs([[0, 1]], ks=20.0))
    s.add(fp.Plane())
    return s


def snapshot(s):
    return (s.x.tobytes(), s.v.tobytes(), s.mass.tobytes(), s.inv_mass.tobytes(), s.t, s.n,
            s.pinned.tobytes(), str(s.plan()))


def attempt(s, action):
    before = snapshot(s)
    try:
        action()
    except (ValueError, TypeError):
        assert snapshot(s) == before
        return False
    except fp.InstabilityError:
        # a valid but absurd input (dt = 1e37) blows up: within the few
        # steps these tests take, the last good state is the start
        assert snapshot(s) == before
        return False
    return True


scene_dtype = st.sampled_from([np.float64, np.float32])


@SETTINGS
@given(scene_dtype, arrays(), st.one_of(st.none(), arrays()), st.one_of(weird_floats, arrays(1)))
def test_add_particles(dtype, x, v, mass):
    s = base_scene(dtype)
    n0 = s.n
    if attempt(s, lambda: s.add_particles(x, v=v, mass=mass)):
        assert s.n >= n0 and np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))
        assert np.all(s.mass > 0) and np.all(np.isfinite(s.inv_mass))
        s.step(1e-3, n=2, method="euler")


@SETTINGS
@given(scene_dtype, index_like, st.one_of(weird_floats, arrays(1)), st.one_of(weird_floats, arrays(1)),
       st.one_of(st.none(), weird_floats, arrays(1)))
def test_springs(dtype, pairs, ks, kd, rest):
    s = base_scene(dtype)
    if attempt(s, lambda: s.add(fp.Springs(pairs, ks=ks, kd=kd, rest=rest))):
        s.step(1e-4, n=2, method="symplectic_euler")


@SETTINGS
@given(scene_dtype, index_like)
def test_pin(dtype, idx):
    s = base_scene(dtype)
    if attempt(s, lambda: s.pin(idx)):
        x = s.x[s.pinned].copy()
        s.step(1e-3, n=3, method="euler")
        np.testing.assert_array_equal(s.x[s.pinned], x)


@SETTINGS
@given(scene_dtype, st.one_of(weird_floats, arrays(1)), st.one_of(weird_floats, arrays(1)),
       st.one_of(weird_floats, st.text(max_size=3)), st.one_of(weird_floats, st.integers()))
def test_plane_gravity_drag(dtype, point, normal, kr, mu):
    s = base_scene(dtype)
    attempt(s, lambda: s.add(fp.Plane(point=point, normal=normal, restitution=kr, friction=mu)))
    attempt(s, lambda: s.add(fp.Gravity(normal)))
    attempt(s, lambda: s.add(fp.Drag(kr)))
    x0, v0 = s.x.copy(), s.v.copy()
    try:
        s.step(1e-3, method="euler")
    except fp.InstabilityError:
        # A valid but huge drag (k dt / m >> 2) blows forward Euler up: the
        # guard must then leave the scene as it was.
        assert np.array_equal(s.x, x0) and np.array_equal(s.v, v0)


@SETTINGS
@given(scene_dtype, st.one_of(weird_floats, st.integers(), st.text(max_size=2)),
       st.one_of(st.integers(min_value=-5, max_value=5), weird_floats, st.none()),
       st.one_of(st.sampled_from(fp.methods()), st.text(max_size=8), st.integers()))
def test_step(dtype, dt, n, method):
    s = base_scene(dtype)
    ok_dt = isinstance(dt, (int, float)) and not isinstance(dt, bool) and 0 < dt <= 1e-2
    if ok_dt and isinstance(n, int) and n >= 0 and method in fp.methods():
        s.step(dt, n=n, method=method)
    else:
        attempt(s, lambda: s.step(dt, n=n, method=method))


@SETTINGS
@given(scene_dtype, st.one_of(weird_floats, st.integers(min_value=-3, max_value=3)),
       st.one_of(st.integers(min_value=-2, max_value=4), st.none(), weird_floats))
def test_run(dtype, t_end, every):
    s = base_scene(dtype)
    s.t = 0.5
    if isinstance(t_end, (int, float)) and np.isfinite(t_end) and t_end > 0.6:
        t_end = 0.5 + (t_end % 0.1)  # a valid but bounded horizon: the fuzz is about input, not length
    attempt(s, lambda: s.run(t_end, dt=1e-2, record_every=every, method="euler"))


@SETTINGS
@given(scene_dtype, arrays())
def test_set_state(dtype, value):
    s = base_scene(dtype)
    attempt(s, lambda: setattr(s, "x", value))
    attempt(s, lambda: setattr(s, "v", value))
    assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))


def test_empty_scene_everything():
    s = fp.Scene()
    for m in fp.methods():
        s.step(1e-3, n=3, method=m)
    s.add(fp.Gravity())
    s.add(fp.Plane())
    s.add(fp.Springs(np.zeros((0, 2), int)))
    with pytest.raises(ValueError, match="0 particles"):
        s.add(fp.Springs([[0, 1]]))
    with pytest.raises(ValueError):
        s.pin([0])
    s.pin([])
    assert s.run(1.0, dt=0.1, method="euler").x.shape == (2, 0, 3)


GUARD = textwrap.dedent("""
    import numpy as np, fastparticles as fp
    from fastparticles.kernels import forces as kf, energy as ke
    calls = []

    def guard(kernel, check):
        def wrapped(*args):
            check(*args)
            calls.append(kernel)
            return kernel(*args)
        return wrapped

    def springs_ok(xs, vs, a, b, *rest):
        n = xs.shape[1]
        assert a.size == 0 or (a.min() >= 0 and a.max() < n and b.min() >= 0 and b.max() < n), \\
            "bad spring index reached a kernel"

    def gather_ok(fs, ptr, spring, sign, f):
        assert ptr.shape[0] == f.shape[1] + 1 and (spring.size == 0 or spring.max() < fs.shape[1])

    def one_pass_ok(xs, vs, mass, inv_mass, grav_drag, springs, *rest):
        ptr, other = springs[:2]
        n = xs.shape[1]
        assert ptr.shape[0] == n + 1 and ptr[-1] == other.shape[0]
        assert other.size == 0 or (other.min() >= 0 and other.max() < n), \
            "bad spring index reached the one-pass kernel"

    for tw, check in ((kf.spring_forces, springs_ok), (kf.spring_gather, gather_ok),
                      (kf.derivative_springs, one_pass_ok)):
        tw.serial = guard(tw.serial, check)
        tw.parallel = guard(tw.parallel, check)

    s = fp.Scene()
    s.add_particles(np.random.default_rng(0).normal(size=(5, 3)))
    bad = [[0, 5], [0, -1], [0, 2**40], [0, 2**63 - 1], [-2**63, 0], [3, 3], [0.0, 1.0]]
    for pairs in bad:
        try:
            s.add(fp.Springs([pairs]))
        except (ValueError, TypeError) as exc:
            print("rejected", pairs)
        else:
            raise SystemExit(f"accepted {pairs}")
    for idx in ([5], [-1], [2**40]):
        try:
            s.pin(idx)
        except ValueError:
            print("rejected pin", idx)
    s.add(fp.Springs([[0, 4], [1, 2]], ks=10.0))
    for m in fp.methods():
        s.step(1e-3, n=2, method=m)
    assert calls, "the spring kernels were never called"
    print("ok", len(calls))
""")


def test_bad_spring_indices_never_reach_a_kernel(tmp_path):
    script = tmp_path / "guard.py"
    script.write_text(GUARD)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr  # a segfault shows as a negative code
    assert r.stdout.count("rejected") == 10 and "ok" in r.stdout
