"""Scene files with particle interactions (issue 11): [box], [lennard_jones],
[contact], the ``radius`` key, the ``fcc`` kind with a temperature, the
neighbour list in the memory estimate, and ``radius`` in VTK outputs.
Every value differs from its default."""

import math
import subprocess
import sys

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import scenefile
from fastparticles.scenefile import SceneFileError, build, loads

PAIRS = """
[box]
lo = [-1.5, 0.5, -2.0]
hi = [6.5, 9.0, 7.0]
periodic = [true, false, true]

[lennard_jones]
epsilon = 0.7
sigma = 0.9
cutoff = 2.1
shift = true
skin = 0.35

[contact]
stiffness = 2500.0
damping = 1.25
friction = 0.45
skin = 0.04

[[particles]]
kind = "grid"
shape = [4, 3, 5]
spacing = 1.3
origin = [-1.0, 1.0, -1.5]
radius = 0.3
mass = 1.5
"""


def test_every_pair_key_reaches_the_scene():
    scene, _ = build(loads(PAIRS))
    box = scene.box
    assert box.lo.tolist() == [-1.5, 0.5, -2.0] and box.hi.tolist() == [6.5, 9.0, 7.0]
    assert box.periodic == (True, False, True)
    lj, = [f for f in scene.forces if isinstance(f, fp.LennardJones)]
    assert (lj.epsilon, lj.sigma, lj.cutoff, lj.shift, lj.skin) == (0.7, 0.9, 2.1, True, 0.35)
    c, = [f for f in scene.forces if isinstance(f, fp.Contact)]
    assert (c.stiffness, c.damping, c.friction, c.skin) == (2500.0, 1.25, 0.45, 0.04)
    assert scene.n == 60 and np.all(scene.radius == 0.3) and np.all(scene.mass == 1.5)
    assert "Lennard-Jones" in str(scene.plan()) and "contact" in str(scene.plan())


def test_defaults_are_the_records_defaults():
    spec = loads('[box]\nlo = [0, 0, 0]\nhi = [9, 9, 9]\n[lennard_jones]\n'
                 '[contact]\nstiffness = 10.0\n'
                 '[[particles]]\nkind = "grid"\nshape = [2, 2, 2]\nspacing = 1.2\n'
                 '[[particles]]\nkind = "grid"\nshape = [1, 1, 1]\nspacing = 1.0\n'
                 'origin = [5.0, 5.0, 5.0]\nradius = 0.1\n')
    scene, _ = build(spec)
    ref = fp.LennardJones()
    lj, = [f for f in scene.forces if isinstance(f, fp.LennardJones)]
    assert repr(lj) == repr(ref) and lj.skin is None
    c, = [f for f in scene.forces if isinstance(f, fp.Contact)]
    assert repr(c) == repr(fp.Contact(10.0)) and scene.box.periodic == (True, True, True)
    assert not np.any(scene.radius[:8]) and scene.radius[8] == 0.1  # default 0: a point


def problems(text):
    with pytest.raises(SceneFileError) as e:
        build(loads(text))
    return e.value.problems


BAD = [
    ("[contact]\nstiffness = -1\n",
     "contact.stiffness: must be > 0, got -1; e.g. stiffness = 1e4"),
    ("[contact]\nstiffness = 5.0\ndamping = -0.5\n", "contact.damping: must be >= 0"),
    ("[contact]\nstiffness = 5.0\nfriction = nan\n", "contact.friction: must be"),
    ("[contact]\nstiffness = 5.0\nskin = -1.0\n", "contact.skin: must be >= 0"),
    ("[contact]\ndamping = 1.0\n", "contact.stiffness: missing; add e.g. stiffness = 1e4"),
    ("[contact]\nstifness = 5.0\n", "contact.stifness: unknown key (did you mean"),
    ("[lennard_jones]\nsigma = 0\n", "lennard_jones.sigma: must be > 0, got 0; e.g. sigma"),
    ("[lennard_jones]\nepsilon = -2.0\n", "lennard_jones.epsilon: must be > 0"),
    ("[lennard_jones]\ncutoff = \"far\"\n", "lennard_jones.cutoff:"),
    ("[lennard_jones]\nshift = 1\n", "lennard_jones.shift:"),
    ("[lennard_jones]\nskin = -0.1\n", "lennard_jones.skin: must be >= 0"),
    ("[box]\nlo = [0, 0, 0]\nhi = [1, 0, 1]\n", "box.hi: must be > lo in every component"),
    ("[box]\nlo = [0, 0]\nhi = [1, 1, 1]\n", "box.lo:"),
    ("[box]\nlo = [0, 0, 0]\n", "box.hi: missing; add e.g. hi ="),
    ("[box]\nlo = [0, 0, 0]\nhi = [1, 1, 1]\nperiodic = [true, false]\n", "box.periodic:"),
    ("[box]\nlo = [0, 0, 0]\nhi = [1, 1, 1]\nperiodic = [1, 0, 1]\n", "box.periodic:"),
    ("[box]\nlo = [0, 0, 0]\nhi = [4, 4, 4]\n[lennard_jones]\ncutoff = 3.0\n",
     "lennard_jones.cutoff: cannot build: LennardJones.cutoff: the pair range 3"),
    ('[[particles]]\nkind = "grid"\nshape = [1, 1, 1]\nspacing = 1.0\nradius = -0.1\n',
     "particles#1.radius: must be >= 0, got -0.1; e.g. radius = 0.05"),
    ('[[particles]]\nkind = "grid"\nshape = [1, 1, 1]\nspacing = 1.0\nradius = [0.1]\n',
     "particles#1.radius:"),
    ('[scene]\ndtype = "float32"\n[[particles]]\nkind = "grid"\nshape = [1, 1, 1]\n'
     'spacing = 1.0\nradius = 1e39\n', "particles#1.radius: cannot build: radius:"),
    ('[scene]\ndtype = "float32"\n[contact]\nstiffness = 1e39\n',
     "contact.stiffness: cannot build: Contact.stiffness:"),
]


def test_contact_without_any_radius_is_refused():
    grid = '[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 1.0\n'
    found = problems("[contact]\nstiffness = 30.0\n" + grid)
    assert any(p.startswith("contact: no [[particles]] block has a radius > 0") for p in found)
    scene, _ = build(loads("[contact]\nstiffness = 30.0\n" + grid + "radius = 0.25\n"))
    assert scene.radius.tolist() == [0.25, 0.25]


@pytest.mark.parametrize("text, want", BAD, ids=[w.split(":")[0] + str(i)
                                                 for i, (_, w) in enumerate(BAD)])
def test_bad_pair_values_name_the_key_and_the_fix(text, want):
    found = problems(text)
    assert any(want in p for p in found), found


def test_validate_reports_a_bad_contact(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(PAIRS.replace("stiffness = 2500.0", "stiffness = -1"))
    r = subprocess.run([sys.executable, "-m", "fastparticles.cli", "validate", str(p)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode != 0
    assert f"{p}: contact.stiffness: must be > 0, got -1; e.g. stiffness = 1e4" in \
        r.stdout + r.stderr


# -- the fcc kind ---------------------------------------------------------------
FCC = ('[[particles]]\nkind = "fcc"\nshape = [3, 4, 2]\nspacing = 1.6\n'
       'origin = [0.2, -0.3, 0.1]\nmass = 2.5\ntemperature = 1.25\nseed = 9\n'
       'velocity = [0.5, 0.0, -0.25]\n')


def test_fcc_lattice_density_and_neighbours():
    scene, _ = build(loads(FCC))
    x = scene.x
    assert scene.n == 4 * 3 * 4 * 2
    assert x.min(axis=0).tolist() == [0.2, -0.3, 0.1]
    d = np.linalg.norm(x[:, None] - x[None], axis=-1) + np.eye(scene.n) * 1e9
    nearest = d.min(axis=1)
    np.testing.assert_allclose(nearest, 1.6 / math.sqrt(2), rtol=1e-12)
    # an inner atom has the 12 neighbours of the fcc lattice at a / sqrt(2)
    assert np.max(np.sum(np.abs(d - 1.6 / math.sqrt(2)) < 1e-9, axis=1)) == 12


def test_fcc_temperature_is_exact_and_momentum_is_the_velocity():
    scene, _ = build(loads(FCC))
    n, m = scene.n, 2.5
    v = scene.v - np.array([0.5, 0.0, -0.25])
    np.testing.assert_allclose(v.mean(axis=0), 0.0, atol=1e-14)
    assert m * (v * v).sum() / (3 * (n - 1)) == pytest.approx(1.25, rel=1e-12)
    again, _ = build(loads(FCC))
    other, _ = build(loads(FCC.replace("seed = 9", "seed = 10")))
    assert np.array_equal(again.v, scene.v) and not np.array_equal(other.v, scene.v)
    cold, _ = build(loads(FCC.replace("temperature = 1.25", "temperature = 0.0")))
    assert np.all(cold.v == [0.5, 0.0, -0.25])


@pytest.mark.parametrize("key, value, want", [
    ("temperature", "-1.0", ">= 0"), ("shape", "[0, 1, 1]", "shape"),
    ("spacing", "0", "> 0"), ("seed", "-3", ">= 0")])
def test_fcc_bad_keys(key, value, want):
    text = "\n".join(ln for ln in FCC.splitlines() if not ln.startswith(key)) + \
        f"\n{key} = {value}\n"
    found = problems(text)
    assert any(p.startswith(f"particles#1.{key}:") and want in p for p in found), found


# -- the memory estimate -------------------------------------------------------------
def test_neighbour_estimate_closed_forms():
    lj = {"cutoff": 2.1, "sigma": 0.9, "skin": 0.35}
    want = math.ceil(1.5 * 4 / 3 * math.pi * (2.45 / 0.9) ** 3)
    assert scenefile.neighbors_per_particle(lj, None, [0.0], 10 ** 6) == want
    contact = {"skin": None}  # default skin 0.12 of the range 2 r
    reach = 2 * 0.05 * 1.12
    want = math.ceil(math.pi / math.sqrt(18) * ((reach + 0.02) / 0.02) ** 3)
    assert scenefile.neighbors_per_particle(None, contact, [0.02, 0.05, 0.0], 10 ** 6) == want
    assert scenefile.neighbors_per_particle(lj, None, [], 5) == 4  # at most n - 1
    assert scenefile.neighbors_per_particle(None, contact, [0.0], 100) == 0  # no radii
    huge = {"cutoff": 1e308, "sigma": 1e-300, "skin": None}  # overflows: n - 1, no error
    assert scenefile.neighbors_per_particle(huge, None, [], 7) == 6
    assert scenefile.neighbors_per_particle(None, contact, [1e-320], 7) == 6


def test_memory_check_counts_the_neighbour_list(monkeypatch):
    grid = '[[particles]]\nkind = "grid"\nshape = [100, 100, 10]\nspacing = 1.2\n'
    n = 100 * 100 * 10
    plain = scenefile.memory_needed(n, 0, np.float64, 0)
    monkeypatch.setattr(scenefile, "memory_limit", lambda: plain + 1)
    loads(grid)  # fits without a pair force
    with pytest.raises(SceneFileError, match=r"particles#1.shape: the scene needs about .* "
                                             r"neighbours each"):
        loads("[lennard_jones]\nsigma = 0.95\n" + grid)


# -- radius in VTK outputs --------------------------------------------------------
def test_vtk_output_carries_radius(tmp_path):
    meshio = pytest.importorskip("meshio")
    p = tmp_path / "beads.toml"
    p.write_text('[run]\ndt = 1e-3\nsteps = 4\nrecord_every = 2\n[contact]\nstiffness = 400.0\n'
                 '[[particles]]\nkind = "grid"\nshape = [3, 2, 1]\nspacing = 0.5\nradius = 0.2\n'
                 'mass = 0.3\n'
                 '[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 0.5\n'
                 'origin = [0.0, 0.0, 2.0]\nradius = 0.125\n')
    out = tmp_path / "beads.pvd"
    r = subprocess.run([sys.executable, "-m", "fastparticles.cli", "run", str(p), "--out",
                        str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    frames = sorted((tmp_path / "beads").glob("*.vtu"))
    assert len(frames) == 3
    mesh = meshio.read(frames[-1])
    assert mesh.point_data["radius"].tolist() == [0.2] * 6 + [0.125] * 2
    assert mesh.point_data["mass"].tolist() == [0.3] * 6 + [1.0] * 2


def test_vtk_output_without_radii_has_none(tmp_path):
    meshio = pytest.importorskip("meshio")
    p = tmp_path / "points.toml"
    p.write_text('[run]\ndt = 1e-3\nsteps = 2\nrecord_every = 2\n'
                 '[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 0.5\n')
    out = tmp_path / "points.pvd"
    r = subprocess.run([sys.executable, "-m", "fastparticles.cli", "run", str(p), "--out",
                        str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    mesh = meshio.read(sorted((tmp_path / "points").glob("*.vtu"))[-1])
    assert "radius" not in mesh.point_data and "mass" in mesh.point_data


# -- every pair key, every kind of bad value: a SceneFileError naming it, or a scene ------
FUZZ = ['"x"', "0", "-1", "1.5", "true", "[]", "[1]", "[-1, 2, 3]", "{a = 1}", "1e308",
        "nan", "inf", "1e-320", "[0, 0, nan]", "[true, false, true]", "[1e39, 0, 0]"]
TABLES = {"box": {"lo": "[0.0, 0.0, 0.0]", "hi": "[8.0, 8.0, 8.0]"}, "lennard_jones": {},
          "contact": {"stiffness": "50.0"}}
GRID8 = '[[particles]]\nkind = "grid"\nshape = [2, 2, 2]\nspacing = 1.5\nradius = 0.2\n'


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("section, key", [(s, k) for s in TABLES for k in scenefile.SECTIONS[s]])
def test_every_pair_key_with_every_bad_value(section, key, dtype):
    for value in FUZZ:
        text = f'[scene]\ndtype = "{dtype}"\n'
        for name, table in TABLES.items():
            keys = {**table, key: value} if name == section else table
            text += f"[{name}]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items())
        try:
            scene, _ = build(loads(text + GRID8, "fuzz.toml"))
        except SceneFileError as e:
            assert all(p.startswith("fuzz.toml: ") and "not valid TOML" not in p
                       for p in str(e).splitlines()), str(e)
            continue
        assert np.isfinite(scene.x).all() and scene.n == 8 and scene.box is not None


@pytest.mark.parametrize("suffix", [".npz", ".h5", ".pvd"])
def test_every_output_format_carries_radius_back_to_load_and_render(tmp_path, suffix):
    # Only VTK carried radius: npz/h5 outputs dropped it, so render drew
    # beads as dots.  Every format now stores it and fp.load_trajectory / the
    # reader return it; render sizes its markers by it.
    pytest.importorskip({".h5": "h5py", ".pvd": "meshio"}.get(suffix, "numpy"))
    p = tmp_path / "beads.toml"
    p.write_text('[run]\ndt = 1e-3\nsteps = 4\nrecord_every = 2\n[contact]\nstiffness = 400.0\n'
                 '[[particles]]\nkind = "grid"\nshape = [3, 2, 1]\nspacing = 0.5\nradius = 0.2\n'
                 '[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 0.5\n'
                 'origin = [0.0, 0.0, 2.0]\nradius = 0.125\n')
    out = tmp_path / f"beads{suffix}"
    r = subprocess.run([sys.executable, "-m", "fastparticles.cli", "run", str(p), "--out",
                        str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    from fastparticles.outputs.read import load
    assert load(out).radius.tolist() == [0.2] * 6 + [0.125] * 2
    from fastparticles import render as rnd
    pytest.importorskip("matplotlib")
    sizes = rnd._marker_sizes(np.array([0.2, 0.125]), [(0.0, 1.0)] * 3, 5.0)
    assert sizes[0] / sizes[1] == pytest.approx((0.2 / 0.125) ** 2)
    png = tmp_path / "beads.png"
    rnd.render(out, png)
    assert png.stat().st_size > 0


def test_a_bad_radius_in_an_output_is_refused(tmp_path):
    from fastparticles.outputs.read import load
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.zeros(1), x=np.zeros((1, 2, 3)), radius=np.array([0.1, -1.0]))
    with pytest.raises(ValueError, match="'radius' must be"):
        load(bad)


def test_validate_names_the_box_and_the_pair_forces():
    # It said "0 planes" and nothing else for an LJ liquid in a periodic box.
    import pathlib
    ex = pathlib.Path(__file__).resolve().parent.parent / "examples"
    r = subprocess.run([sys.executable, "-m", "fastparticles.cli", "validate",
                        str(ex / "lj_liquid.toml"), str(ex / "granular.toml")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lj, gran = r.stdout.splitlines()
    assert "a periodic box, Lennard-Jones pairs;" in lj and "contact" not in lj
    assert "sphere contact;" in gran and "box" not in gran
