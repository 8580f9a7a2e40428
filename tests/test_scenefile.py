"""Scene files: the schema of docs/cli.md and docs/design.md, its errors, and the scenes built from it."""

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import builders, scenefile
from fastparticles import methods as integrators
from fastparticles.scenefile import SceneFileError, build, loads

# The scene-file example of the project's command-line contract, verbatim.
DESIGN_EXAMPLE = """
[scene]
dtype = "float64"

[run]
method = "symplectic_euler"
dt = 1e-3
t_end = 2.0            # or steps = 2000
record_every = 10

[gravity]
g = [0.0, 0.0, -9.81]

[drag]
k = 0.1

[[particles]]          # one or more blocks
kind = "box"           # box | grid | cloth | file
count = 1000
low = [0.0, 0.0, 1.0]
high = [1.0, 1.0, 2.0]
mass = 1.0
seed = 0

[[particles]]
kind = "cloth"         # a grid with structural and shear springs
shape = [50, 50]
spacing = 0.02
origin = [0.0, 0.0, 1.0]
ks = 500.0
kd = 0.5
pin = "corners"

[[planes]]
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
restitution = 0.5
friction = 0.2
"""


def problems(text, path="s.toml"):
    with pytest.raises(SceneFileError) as info:
        loads(text, path)
    msg = str(info.value)
    assert all(line.startswith(f"{path}: ") for line in msg.splitlines())
    return msg


def test_design_example_builds_the_scene_it_describes():
    spec = loads(DESIGN_EXAMPLE, "design.toml")
    assert spec.run.method == "symplectic_euler" and spec.run.dt == 1e-3
    assert spec.run.n_steps() == 2000 and spec.run.every() == 10
    scene, springs = build(spec)
    assert scene.n == 1000 + 2500 and scene.dtype == np.float64
    # the box block: the builder's positions with the same seed
    np.testing.assert_array_equal(scene.x[:1000], builders.box(1000, (0, 0, 1), (1, 1, 2), seed=0))
    x, structural, shear, corners = builders.cloth((50, 50), 0.02, (0.0, 0.0, 1.0))
    np.testing.assert_array_equal(scene.x[1000:], x)
    np.testing.assert_array_equal(scene.pinned, 1000 + np.sort(corners))
    np.testing.assert_array_equal(springs, 1000 + np.concatenate([structural, shear]))
    assert len(springs) == 2 * 49 * 50 + 2 * 49 * 49


def test_built_scene_steps_like_the_same_scene_built_by_hand():
    spec = loads(DESIGN_EXAMPLE)
    scene, _ = build(spec)
    hand = fp.Scene()
    hand.add_particles(builders.box(1000, (0, 0, 1), (1, 1, 2), seed=0), mass=1.0)
    x, structural, shear, corners = builders.cloth((50, 50), 0.02, (0.0, 0.0, 1.0))
    hand.add_particles(x, mass=1.0)
    hand.add(fp.Springs(1000 + structural, ks=500.0, kd=0.5))
    hand.add(fp.Springs(1000 + shear, ks=500.0, kd=0.5))  # shear defaults to ks, kd
    hand.pin(1000 + corners)
    hand.add(fp.Gravity((0.0, 0.0, -9.81)))
    hand.add(fp.Drag(k=0.1))
    hand.add(fp.Plane((0, 0, 0), (0, 0, 1), restitution=0.5, friction=0.2))
    scene.step(1e-3, n=30, method="symplectic_euler")
    hand.step(1e-3, n=30, method="symplectic_euler")
    np.testing.assert_array_equal(scene.x, hand.x)
    np.testing.assert_array_equal(scene.v, hand.v)


def test_free_fall_of_a_grid_matches_the_closed_form():
    # Symplectic Euler under constant g: v_k = v0 + k g dt and
    # x_n = x0 + n dt v0 + g dt^2 n (n + 1) / 2, exactly (up to rounding).
    text = """
    [run]
    dt = 0.01
    steps = 50
    [gravity]
    g = [0.0, 1.0, -9.81]
    [[particles]]
    kind = "grid"
    shape = [3, 2, 2]
    spacing = 0.5
    origin = [1.0, 2.0, 3.0]
    velocity = [0.5, 0.0, 2.0]
    mass = 2.0
    """
    spec = loads(text)
    scene, _ = build(spec)
    x0 = builders.grid((3, 2, 2), 0.5, (1.0, 2.0, 3.0))
    np.testing.assert_array_equal(scene.x, x0)
    np.testing.assert_array_equal(scene.mass, np.full(12, 2.0))
    n, dt = spec.run.n_steps(), spec.run.dt
    scene.step(dt, n=n, method=spec.run.method)
    g, v0 = np.array([0.0, 1.0, -9.81]), np.array([0.5, 0.0, 2.0])
    np.testing.assert_allclose(scene.x, x0 + n * dt * v0 + g * dt ** 2 * n * (n + 1) / 2,
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(scene.v, np.tile(v0 + n * dt * g, (12, 1)), rtol=1e-12)


def test_grid_index_layout():
    x = builders.grid((2, 3, 4), 0.5, (1.0, 0.0, 0.0))
    i, j, k = 1, 2, 3
    np.testing.assert_array_equal(x[(i * 3 + j) * 4 + k], [1.0 + 0.5 * i, 0.5 * j, 0.5 * k])
    with pytest.raises(ValueError, match="shape"):
        builders.grid((2, 3), 0.5)


def test_box_velocity_jitter_is_bounded_and_seeded():
    text = """
    [[particles]]
    kind = "box"
    count = 2000
    low = [0.0, 0.0, 0.0]
    high = [1.0, 1.0, 1.0]
    velocity = [1.0, 0.0, -2.0]
    velocity_jitter = 0.25
    seed = 3
    """
    a, _ = build(loads(text))
    b, _ = build(loads(text))
    np.testing.assert_array_equal(a.v, b.v)
    dv = a.v - np.array([1.0, 0.0, -2.0])
    assert np.all(np.abs(dv) <= 0.25) and np.abs(dv).max() > 0.2
    assert abs(dv.mean()) < 0.02  # uniform in [-0.25, 0.25]
    c, _ = build(loads(text.replace("seed = 3", "seed = 4")))
    assert not np.array_equal(a.v, c.v)


@pytest.mark.parametrize("pin, want", [("corners", [0, 3, 8, 11]), ("two_corners", [0, 3]),
                                       ("none", []), ([5, 6], [5, 6])])
def test_cloth_pins(pin, want):
    value = f'"{pin}"' if isinstance(pin, str) else str(pin)
    text = f"""
    [[particles]]
    kind = "cloth"
    shape = [3, 4]
    spacing = 0.1
    pin = {value}
    """
    scene, _ = build(loads(text))
    np.testing.assert_array_equal(scene.pinned, want)
    assert np.all(scene.inv_mass[want] == 0)


def test_explicit_springs_and_pins_number_particles_across_blocks():
    text = """
    [[particles]]
    kind = "grid"
    shape = [2, 1, 1]
    spacing = 1.0
    [[particles]]
    kind = "grid"
    shape = [3, 1, 1]
    spacing = 1.0
    origin = [0.0, 1.0, 0.0]
    pin = [2]
    [[springs]]
    pairs = [[1, 2], [3, 4]]
    ks = 10.0
    rest = 0.5
    """
    scene, springs = build(loads(text))
    np.testing.assert_array_equal(scene.pinned, [4])
    np.testing.assert_array_equal(springs, [[1, 2], [3, 4]])
    # potential energy = sum 1/2 ks (L - r)^2: L = sqrt(2) for (1, 2), 1 for (3, 4)
    e = scene.energy()
    assert e.potential == pytest.approx(0.5 * 10 * ((np.sqrt(2) - 0.5) ** 2 + 0.5 ** 2))


def test_file_particles(tmp_path):
    x = np.random.default_rng(0).random((5, 3))
    v = np.ones((5, 3))
    np.savez(tmp_path / "start.npz", x=x, v=v, mass=np.arange(1.0, 6.0))
    scene_path = tmp_path / "s.toml"
    scene_path.write_text('[[particles]]\nkind = "file"\npath = "start.npz"\n')
    scene, _ = build(scenefile.load(scene_path))
    np.testing.assert_array_equal(scene.x, x)
    np.testing.assert_array_equal(scene.v, v)
    np.testing.assert_array_equal(scene.mass, np.arange(1.0, 6.0))
    # an output of a run (frames, n, 3): the frame chosen, velocity from the key
    frames = np.stack([x, x + 1, x + 2])
    np.savez(tmp_path / "run.npz", t=np.arange(3.0), x=frames)
    scene_path.write_text('[[particles]]\nkind = "file"\npath = "run.npz"\nframe = 1\n'
                          'velocity = [0.0, 0.0, 3.0]\nmass = 0.5\n')
    scene, _ = build(scenefile.load(scene_path))
    np.testing.assert_array_equal(scene.x, x + 1)
    np.testing.assert_array_equal(scene.v, np.tile([0, 0, 3.0], (5, 1)))
    scene_path.write_text('[[particles]]\nkind = "file"\npath = "run.npz"\nframe = 3\n')
    with pytest.raises(SceneFileError, match=r"particles#1\.frame: 3 is not a frame"):
        scenefile.load(scene_path)
    scene_path.write_text('[[particles]]\nkind = "file"\npath = "gone.npz"\n')
    with pytest.raises(SceneFileError, match=r"particles#1\.path: no file .*gone\.npz"):
        scenefile.load(scene_path)


def test_every_registered_method_is_accepted_and_others_are_not():
    for name in integrators.names():
        assert loads(f'[run]\nmethod = "{name}"\n').run.method == name
    msg = problems('[run]\nmethod = "symplectic_eulr"\n')
    assert "run.method" in msg and "did you mean 'symplectic_euler'" in msg
    for name in integrators.names():
        assert repr(name) in msg


@pytest.mark.parametrize("text, expect", [
    ('[scene]\ndtyp = "float32"\n', r"scene\.dtyp: unknown key \(did you mean 'dtype'\?\)"),
    ('[gravty]\ng = [0, 0, -1]\n', r"gravty: unknown section \(did you mean 'gravity'\?\)"),
    ('[run]\ndt = "fast"\n', r"run\.dt: must be a real number, got 'fast'; e\.g\. dt = 1e-3"),
    ('[run]\ndt = 0\n', r"run\.dt: must be > 0, got 0"),
    ('[run]\nsteps = 2.5\n', r"run\.steps: must be an integer"),
    ('[run]\nsteps = true\n', r"run\.steps: must be an integer, got bool"),
    ('[run]\nt_end = 1.0\nsteps = 10\n', r"run\.steps: give either t_end or steps, not both"),
    ('[drag]\n', r"drag\.k: missing; add e\.g\. k = 0\.1"),
    ('[gravity]\ng = [0, 0]\n', r"gravity\.g: must be a list of 3 numbers"),
    ('[[particles]]\nkind = "bx"\n', r"particles#1\.kind: unknown kind 'bx' \(did you mean 'box'"),
    ('[[particles]]\ncount = 3\n', r"particles#1\.kind: missing"),
    ('[[particles]]\nkind = "box"\ncount = 3\nlow = [0, 0, 0]\n', r"particles#1\.high: missing"),
    ('[[particles]]\nkind = "box"\ncount = 3\nlow = [0, 0, 0]\nhigh = [1, -1, 1]\n',
     r"particles#1\.high: must be >= low"),
    ('[[particles]]\nkind = "box"\ncont = 3\nlow = [0, 0, 0]\nhigh = [1, 1, 1]\n',
     r"particles#1\.cont: unknown key \(did you mean 'count'\?\)"),
    ('[[particles]]\nkind = "cloth"\nshape = [1, 4]\nspacing = 0.1\n',
     r"particles#1\.shape: item 0: must be >= 2, got 1"),
    ('[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 1.0\npin = [2]\n',
     r"particles#1\.pin: particle 2 is not in this block of 2 particles"),
    ('[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 1.0\npin = "corners"\n',
     r'particles#1\.pin: "corners" is for cloth blocks'),
    ('[[particles]]\nkind = "box"\ncount = 2\nlow = [0, 0, 0]\nhigh = [1, 1, 1]\nmass = 0\n',
     r"particles#1\.mass: must be > 0"),
    ('[particles]\nkind = "box"\n', r"particles: must be \[\[particles\]\] blocks"),
    ('[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 1.0\n'
     '[[springs]]\npairs = [[0, 2]]\n', r"springs#1\.pairs: pair \[0, 2\] is not two different"),
    ('[[springs]]\npairs = [[0, -1]]\n', r"springs#1\.pairs: .*item 1: must be >= 0"),
    ('[[planes]]\nnormal = [0, 0, 0]\n', r"planes#1\.normal: must not be \[0, 0, 0\]"),
    ('[[planes]]\nnormal = [0, 0, 1]\nrestitution = 1.5\n', r"planes#1\.restitution: must be in \[0, 1\], got 1\.5"),
    ('[[planes]]\nnormal = [0, 0, 1]\nfriction = -1\n', r"planes#1\.friction: must be >= 0"),
    ('[[planes]]\npoint = [0, 0, 0]\n', r"planes#1\.normal: missing"),
    ('[run]\nrtol = 2\n', r"run\.rtol: must be in \(0, 1\], got 2; e\.g\. rtol = 1e-6"),
    ("[run\n", r"not valid TOML: .*line 1"),
])
def test_bad_files_name_the_key_and_the_fix(text, expect):
    import re
    assert re.search(expect, problems(text)), problems(text)


def test_all_problems_are_reported_at_once():
    msg = problems('[scene]\ndtyp = 1\n[run]\ndt = -1\n[[planes]]\nnormal = [0, 0, 0]\n')
    assert len(msg.splitlines()) == 3


def test_unreadable_files(tmp_path):
    with pytest.raises(SceneFileError, match="cannot read the file"):
        scenefile.load(tmp_path / "missing.toml")
    p = tmp_path / "latin1.toml"
    p.write_bytes(b'[scene]\ndescription = "caf\xe9"\n')
    with pytest.raises(SceneFileError, match="not UTF-8"):
        scenefile.load(p)


def test_float32_scene():
    scene, _ = build(loads('[scene]\ndtype = "float32"\n[[particles]]\nkind = "grid"\n'
                           'shape = [2, 2, 2]\nspacing = 0.1\n'))
    assert scene.dtype == np.float32 and scene.x.dtype == np.float32


def test_run_tolerances_take_the_bounds_scene_run_takes():
    # rtol = 2 used to pass validate and fail the run; atol = 0 the other way round.
    assert loads('[run]\nmethod = "rk45"\natol = 0\nrtol = 1\n').run.atol == 0.0
    with pytest.raises(ValueError, match="rtol"):
        fp.Scene().run(0.1, method="rk45", rtol=2.0)
    fp.Scene().run(0.1, method="rk45", rtol=1.0, atol=0.0)
