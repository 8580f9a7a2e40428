"""Every bad input: a clear ValueError/TypeError naming the field, raised
before anything changes, and the scene still usable afterwards."""

import numba
import numpy as np
import pytest

import fastparticles as fp


def populated(dtype=np.float64):
    s = fp.Scene(dtype=dtype)
    s.add_particles([[0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]], v=[[0, 0, 1]] * 4, mass=[1, 2, 3, 4])
    s.add(fp.Gravity())
    s.add(fp.Springs([[0, 1], [1, 2]], ks=10.0, kd=0.1))
    s.add(fp.Plane())
    s.pin([3])
    s.step(1e-3, n=3, method="euler")
    return s


def snapshot(s):
    return (s.x.copy(), s.v.copy(), s.mass.copy(), s.inv_mass.copy(), s.t, s.n,
            tuple(s.plan().stages), str(s.plan()), s.pinned.copy())


def same(a, b):
    for p, q in zip(a, b):
        if isinstance(p, np.ndarray):
            np.testing.assert_array_equal(p, q)
            assert p.dtype == q.dtype
        else:
            assert p == q


@numba.njit
def two_tuple(x, v, t):
    return (1.0, 2.0)


def not_jitted(x, v, t):
    return (0.0, 0.0, 0.0)


nan = float("nan")
inf = float("inf")

CASES = [
    # (id, action, exception, words in the message)
    ("x-nan", lambda s: s.add_particles([[0, 0, nan]]), ValueError, ["x", "finite"]),
    ("x-inf", lambda s: s.add_particles([[inf, 0, 0]]), ValueError, ["x", "finite"]),
    ("x-shape", lambda s: s.add_particles([[0, 0]]), ValueError, ["x", "(n, 3)"]),
    ("x-1d", lambda s: s.add_particles([0, 0, 0]), ValueError, ["x", "(n, 3)"]),
    ("x-str", lambda s: s.add_particles([["a", "b", "c"]]), TypeError, ["x", "real numbers"]),
    ("x-complex", lambda s: s.add_particles(np.ones((1, 3), complex)), TypeError, ["x"]),
    ("x-ragged", lambda s: s.add_particles([[0, 0, 0], [1]]), TypeError, ["x"]),
    ("v-shape", lambda s: s.add_particles([[0, 0, 0]], v=[[0, 0, 0], [1, 1, 1]]), ValueError, ["v", "(1, 3)"]),
    ("v-nan", lambda s: s.add_particles([[0, 0, 0]], v=[[nan, 0, 0]]), ValueError, ["v", "finite"]),
    ("mass-zero", lambda s: s.add_particles([[0, 0, 0]], mass=0.0), ValueError, ["mass", "> 0"]),
    ("mass-negative", lambda s: s.add_particles([[0, 0, 0]], mass=-1.0), ValueError, ["mass", "> 0"]),
    ("mass-nan", lambda s: s.add_particles([[0, 0, 0]], mass=nan), ValueError, ["mass", "finite"]),
    ("mass-inf", lambda s: s.add_particles([[0, 0, 0]], mass=inf), ValueError, ["mass", "finite"]),
    ("mass-tiny", lambda s: s.add_particles([[0, 0, 0]], mass=1e-310), ValueError, ["1/mass", "finite"]),
    ("mass-shape", lambda s: s.add_particles([[0, 0, 0]], mass=[1.0, 2.0]), ValueError, ["mass", "(1,)"]),
    ("springs-range", lambda s: s.add(fp.Springs([[0, 4]])), ValueError, ["Springs.pairs", "4", "0..3"]),
    ("springs-huge", lambda s: s.add(fp.Springs([[0, 2**62]])), ValueError, ["Springs.pairs", "range"]),
    ("springs-negative", lambda s: s.add(fp.Springs([[0, -1]])), ValueError, ["Springs.pairs", ">= 0"]),
    ("springs-float", lambda s: s.add(fp.Springs([[0.0, 1.0]])), TypeError, ["Springs.pairs", "integers"]),
    ("springs-self", lambda s: s.add(fp.Springs([[2, 2]])), ValueError, ["Springs.pairs", "itself"]),
    ("springs-shape", lambda s: s.add(fp.Springs([[0, 1, 2]])), ValueError, ["Springs.pairs", "(n_springs, 2)"]),
    ("springs-ks", lambda s: s.add(fp.Springs([[0, 1]], ks=-1.0)), ValueError, ["Springs.ks", ">= 0"]),
    ("springs-kd", lambda s: s.add(fp.Springs([[0, 1]], kd=-0.1)), ValueError, ["Springs.kd", ">= 0"]),
    ("springs-ks-len", lambda s: s.add(fp.Springs([[0, 1]], ks=[1.0, 2.0])), ValueError, ["Springs.ks", "(1,)"]),
    ("springs-rest", lambda s: s.add(fp.Springs([[0, 1]], rest=-1.0)), ValueError, ["Springs.rest", ">= 0"]),
    ("springs-ks-nan", lambda s: s.add(fp.Springs([[0, 1]], ks=nan)), ValueError, ["Springs.ks", "finite"]),
    ("drag-negative", lambda s: s.add(fp.Drag(-0.1)), ValueError, ["Drag.k", ">= 0"]),
    ("drag-nan", lambda s: s.add(fp.Drag(nan)), ValueError, ["Drag.k", "finite"]),
    ("drag-str", lambda s: s.add(fp.Drag("0.1")), TypeError, ["Drag.k"]),
    ("gravity-shape", lambda s: s.add(fp.Gravity((0, -9.8))), ValueError, ["Gravity.g", "(3,)"]),
    ("gravity-nan", lambda s: s.add(fp.Gravity((0, 0, nan))), ValueError, ["Gravity.g", "finite"]),
    ("plane-zero-normal", lambda s: s.add(fp.Plane(normal=(0, 0, 0))), ValueError, ["Plane.normal", "non-zero"]),
    ("plane-restitution-high", lambda s: s.add(fp.Plane(restitution=1.5)), ValueError, ["Plane.restitution", "in [0, 1]"]),
    ("plane-restitution-low", lambda s: s.add(fp.Plane(restitution=-0.1)), ValueError, ["Plane.restitution", "in [0, 1]"]),
    ("plane-friction", lambda s: s.add(fp.Plane(friction=-0.5)), ValueError, ["Plane.friction", ">= 0"]),
    ("plane-point", lambda s: s.add(fp.Plane(point=(0, nan, 0))), ValueError, ["Plane.point", "finite"]),
    ("field-not-jitted", lambda s: s.add(fp.ForceField(not_jitted)), TypeError, ["ForceField.fn", "njit"]),
    ("field-bad-return", lambda s: s.add(fp.ForceField(two_tuple)), TypeError, ["ForceField.fn", "3-tuple"]),
    ("add-unknown", lambda s: s.add("gravity"), TypeError, ["add", "Gravity"]),
    ("add-twice", lambda s: s.add(s.forces[0]), ValueError, ["add", "already in the scene"]),
    ("remove-stranger", lambda s: s.remove(fp.Gravity()), ValueError, ["remove", "not in this scene"]),
    ("remove-unknown", lambda s: s.remove(3), TypeError, ["remove", "Gravity"]),
    ("gravity-str", lambda s: s.add(fp.Gravity("banana")), TypeError, ["Gravity.g", "real numbers"]),
    ("set-gravity-g", lambda s: setattr(s.forces[0], "g", (0, 0, -1)), AttributeError,
     ["Gravity.g", "immutable", "scene.remove"]),
    ("set-gravity-g-str", lambda s: setattr(s.forces[0], "g", "banana"), AttributeError,
     ["Gravity.g", "immutable"]),
    ("set-springs-ks", lambda s: setattr(s.forces[1], "ks", 5.0), AttributeError,
     ["Springs.ks", "immutable"]),
    ("write-springs-ks", lambda s: s.forces[1].ks.__setitem__(0, 5.0), ValueError, ["read-only"]),
    ("set-plane-friction", lambda s: setattr(s.planes[0], "friction", 0.4), AttributeError,
     ["Plane.friction", "immutable"]),
    ("del-plane-point", lambda s: delattr(s.planes[0], "point"), AttributeError,
     ["Plane.point", "immutable"]),
    ("dt-zero", lambda s: s.step(0.0), ValueError, ["dt", "> 0"]),
    ("dt-negative", lambda s: s.step(-1e-3), ValueError, ["dt", "> 0"]),
    ("dt-nan", lambda s: s.step(nan), ValueError, ["dt", "finite"]),
    ("dt-inf", lambda s: s.step(inf), ValueError, ["dt", "finite"]),
    ("dt-str", lambda s: s.step("0.01"), TypeError, ["dt", "real number"]),
    ("n-negative", lambda s: s.step(1e-3, n=-1), ValueError, ["n", ">= 0"]),
    ("n-float", lambda s: s.step(1e-3, n=2.5), TypeError, ["n", "integer"]),
    ("method-unknown", lambda s: s.step(1e-3, method="rk7"), ValueError,
     ["method", "rk7", "euler", "symplectic_euler"]),
    ("method-type", lambda s: s.step(1e-3, method=4), TypeError, ["method"]),
    ("run-method", lambda s: s.run(1.0, method="leapfrog"), ValueError, ["method", "euler"]),
    ("run-backwards", lambda s: s.run(-1.0), ValueError, ["t_end", ">="]),
    ("run-dt", lambda s: s.run(1.0, dt=0), ValueError, ["dt"]),
    ("run-every", lambda s: s.run(1.0, record_every=0), ValueError, ["record_every", ">= 1"]),
    ("plan-method", lambda s: s.plan("nope"), ValueError, ["method", "euler"]),
    ("pin-range", lambda s: s.pin([4]), ValueError, ["pin", "out of range"]),
    ("pin-negative", lambda s: s.pin([-1]), ValueError, ["pin", ">= 0"]),
    ("pin-float", lambda s: s.pin([1.0]), TypeError, ["pin", "integers"]),
    ("set-x-shape", lambda s: setattr(s, "x", np.zeros((3, 3))), ValueError, ["x", "(4, 3)"]),
    ("set-v-nan", lambda s: setattr(s, "v", np.full((4, 3), nan)), ValueError, ["v", "finite"]),
    ("set-t-nan", lambda s: setattr(s, "t", nan), ValueError, ["t", "finite"]),
]


@pytest.mark.parametrize("action, exc, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_leaves_scene_unchanged(action, exc, words):
    s = populated()
    before = snapshot(s)
    with pytest.raises(exc) as info:
        action(s)
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    same(snapshot(s), before)
    s.step(1e-3, n=2, method="symplectic_euler")  # still usable
    assert s.t == pytest.approx(before[4] + 2e-3)


@pytest.mark.parametrize("bad", [1e39, 1e-46], ids=["overflow", "underflow"])
def test_float32_mass_limits(bad):
    s = populated(np.float32)
    before = snapshot(s)
    with pytest.raises(ValueError, match="mass"):
        s.add_particles([[0, 0, 0]], mass=bad)
    same(snapshot(s), before)


def test_float32_position_overflow():
    s = populated(np.float32)
    with pytest.raises(ValueError, match="x: must be finite in float32"):
        s.add_particles([[1e39, 0, 0]])


def test_bad_dtype():
    with pytest.raises(ValueError, match="dtype"):
        fp.Scene(dtype=np.int32)
    with pytest.raises(TypeError, match="dtype"):
        fp.Scene(dtype="not a dtype")


def test_good_inputs_accepted():
    s = fp.Scene(dtype=np.float32)
    idx = s.add_particles(np.ones((2, 3), np.float64), v=np.zeros((2, 3), np.int64), mass=[1, 2])
    np.testing.assert_array_equal(idx, [0, 1])
    np.testing.assert_array_equal(s.add_particles(np.zeros((0, 3))), np.zeros(0, np.int64))
    assert s.add_particles([[0, 0, 0]])[0] == 2
    p = s.add(fp.Plane(normal=(0, 0, 1e-200)))
    np.testing.assert_allclose(p.normal, [0, 0, 1])
    s.add(fp.Springs(np.zeros((0, 2), np.int64)))
    s.add(fp.Springs(np.array([[0, 1]], np.uint8), ks=[5.0], rest=[0.5]))
    s.pin(np.array([0], np.int32))
    s.step(np.float32(1e-3), n=np.int64(3), method="euler")
    assert s.x.dtype == np.float32


# -- one vocabulary: the API, scene files and the command line say the same rule --------
def _rule(exc):
    """A message without its field name: the rule and the value."""
    return str(exc).split(": ", 1)[1]


@pytest.mark.parametrize("api, key, toml", [
    (lambda: fp.Plane(restitution=1.5), "planes#1.restitution",
     "[[planes]]\nnormal = [0, 0, 1]\nrestitution = 1.5\n"),
    (lambda: fp.Plane(friction=-0.25), "planes#1.friction",
     "[[planes]]\nnormal = [0, 0, 1]\nfriction = -0.25\n"),
    (lambda: fp.Drag(k=-2), "drag.k", "[drag]\nk = -2\n"),
    (lambda: fp.Drag(k="strong"), "drag.k", '[drag]\nk = "strong"\n'),
])
def test_scene_files_and_the_api_state_a_rule_alike(api, key, toml):
    from fastparticles import scenefile

    with pytest.raises((TypeError, ValueError)) as from_api:
        api()
    with pytest.raises(scenefile.SceneFileError) as from_file:
        scenefile.loads(toml, "s.toml")
    line = str(from_file.value)
    assert line.startswith(f"s.toml: {key}: {_rule(from_api.value)}; e.g. "), line


def test_the_physics_rules_are_checked_once_for_everyone():
    from fastparticles import _checks

    with pytest.raises(ValueError, match=r"^n: must not be \[0, 0, 0\]"):
        _checks.direction([0.0, 0.0, 0.0], "n")
    np.testing.assert_array_equal(_checks.direction([0, 0, 3], "n"), [0.0, 0.0, 3.0])
    with pytest.raises(ValueError, match=r"^up: must be >= low in every component"):
        _checks.box_bounds([0, 0, 0], [1, -1, 1], "up")
    with pytest.raises(ValueError, match=r"high - low overflows float64"):
        _checks.box_bounds([-1e308, 0, 0], [1e308, 1, 1])
    with pytest.raises(ValueError, match=r"^p: pair \[2, 2\] is not two different particles, "
                                         r"at item 1"):
        _checks.pairs([[0, 1], [2, 2]], "p")
    with pytest.raises(ValueError, match=r"pair \[1, 3\] .* of the scene's 3 \(valid: 0\.\.2\)"):
        _checks.pairs([[0, 1], [1, 3]], "p", n=3)
    assert _checks.pairs([[4, 1]], "p", n=5).tolist() == [[4, 1]]
    with pytest.raises(TypeError, match=r"^s: item 1: must be a real number, got 'a'"):
        _checks.sequence([1, "a"], "s", _checks.scalar)
    with pytest.raises(ValueError, match=r"did you mean 'verlet'"):
        _checks.choice("verlt", "m", ("euler", "verlet"))
    with pytest.raises(ValueError, match=r"^r: must be in \(0, 1\], got 0$"):
        _checks.scalar(0, "r", low=0.0, low_open=True, high=1.0)


@pytest.mark.parametrize("argv, rule", [
    (["--dt", "0"], "must be > 0, got 0.0"),
    (["--t-end", "inf"], "must be finite, got inf"),
    (["--steps", "-3"], "must be >= 0, got -3"),
    (["--record-every", "0"], "must be >= 1, got 0"),
])
def test_command_line_options_use_the_same_checks(capsys, argv, rule):
    from fastparticles import cli

    with pytest.raises(SystemExit) as info:
        cli.main(["run", *argv])
    assert info.value.code == 2
    assert f"argument {argv[0]}: {rule}" in capsys.readouterr().err
