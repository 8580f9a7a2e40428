"""The ``fastparticles`` command, run as a subprocess."""

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from fastparticles import methods as integrators

CHAIN = """
[run]
method = "symplectic_euler"
dt = 0.001
t_end = 0.05
record_every = 10
[gravity]
g = [0.0, 0.0, -9.81]
[[particles]]
kind = "grid"
shape = [6, 1, 1]
spacing = 0.1
origin = [0.0, 0.0, 1.0]
pin = [0]
[[springs]]
pairs = [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]]
ks = 100.0
kd = 0.1
[[planes]]
normal = [0.0, 0.0, 1.0]
"""


def cli(*args, cwd=None, timeout=300):
    env = dict(os.environ, COLUMNS="200")
    return subprocess.run([sys.executable, "-m", "fastparticles.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)


@pytest.fixture
def chain(tmp_path):
    p = tmp_path / "chain.toml"
    p.write_text(CHAIN)
    return p


def test_run_without_a_scene_runs_the_demo():
    r = cli("run", "--rain", 100, "--steps", 20)
    assert r.returncode == 0, r.stderr
    for label in ("particles          1700", "steps              20", "simulated time     0.02 s",
                  "wall time", "particle-steps/s", "energy start", "energy end"):
        assert label in r.stdout
    assert "gravity" in r.stdout  # the plan is shown


def test_demo_writes_an_output(tmp_path):
    r = cli("run", "--rain", 10, "--steps", 4, "--record-every", 2, "--out", tmp_path / "d.npz")
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "d.npz") as d:
        assert d["x"].shape == (3, 1610, 3)


def test_run_a_file_writes_its_frames(chain, tmp_path):
    out = tmp_path / "chain.npz"
    r = cli("run", chain, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "steps              50" in r.stdout and "output" in r.stdout
    with np.load(out) as d:
        np.testing.assert_allclose(d["t"], np.arange(6) * 0.01, atol=1e-15)
        assert d["x"].shape == (6, 6, 3) and "v" not in d


def test_options_override_the_file(chain, tmp_path):
    out = tmp_path / "o.h5"
    r = cli("run", chain, "--out", out, "--dt", 0.002, "--steps", 7, "--record-every", 3,
            "--method", "euler", "--record-v")
    assert r.returncode == 0, r.stderr
    import h5py
    with h5py.File(out, "r") as f:
        np.testing.assert_allclose(f["t"][()], [0.0, 0.006, 0.012, 0.014], atol=1e-15)
        assert f["v"].shape == (4, 6, 3)
        assert '"method": "euler"' in f.attrs["meta"]


def test_method_choices_come_from_the_registry(chain):
    r = cli("run", chain, "--method", "no_such_method")
    assert r.returncode == 2
    for name in integrators.names():
        assert name in r.stderr


def test_format_option_and_bad_suffix(chain, tmp_path):
    r = cli("run", chain, "--out", tmp_path / "x.pvd", "--format", "vtk")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "x.pvd").is_file() and (tmp_path / "x" / "x_00000.vtu").is_file()
    # a VTK output is named by its .pvd index
    for args in (("--out", tmp_path / "y.vtkdir", "--format", "vtk"),
                 ("--out", tmp_path / "y.vtk")):
        r = cli("run", chain, *args)
        assert r.returncode == 2 and "name its index" in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["chain.toml", "x", "x.pvd"]
    r = cli("run", chain, "--out", tmp_path / "x.bin")
    assert r.returncode == 2 and "cannot tell the format" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "x.bin").exists()


def test_validate(chain, tmp_path):
    r = cli("validate", chain)
    assert r.returncode == 0 and "ok (6 particles" in r.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(CHAIN.replace("spacing", "spacng"))
    r = cli("validate", chain, bad)
    assert r.returncode == 2
    assert f"{bad}: particles#1.spacng: unknown key (did you mean 'spacing'?)" in r.stderr
    assert f"{bad}: particles#1.spacing: missing; add e.g. spacing = 0.05" in r.stderr
    assert "Traceback" not in r.stderr


def test_bad_file_on_run_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\ndt = -0.1\n")
    r = cli("run", bad, "--out", tmp_path / "bad.npz")
    assert r.returncode == 2
    assert r.stderr.strip() == f"{bad}: run.dt: must be > 0, got -0.1; e.g. dt = 1e-3"
    assert not (tmp_path / "bad.npz").exists()
    r = cli("run", tmp_path / "missing.toml")
    assert r.returncode == 2 and "cannot read the file" in r.stderr


def test_blow_up_exits_1_and_leaves_no_output(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text(CHAIN.replace("ks = 100.0", "ks = 1e6").replace("dt = 0.001", "dt = 0.05")
                 .replace("t_end = 0.05", "t_end = 20.0"))
    r = cli("run", p, "--out", tmp_path / "b.npz")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "run failed" in r.stderr and "smaller --dt" in r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(os.listdir(tmp_path)) == ["b.toml"]


def test_progress_bar_on_stderr_when_asked(chain):
    r = cli("run", chain, "--progress")
    assert r.returncode == 0
    assert "50/50" in r.stderr and "step" in r.stderr
    r = cli("run", chain)  # not a terminal: no bar
    assert "50/50" not in r.stderr


def test_render_png_and_gif(chain, tmp_path):
    out = tmp_path / "chain.npz"
    assert cli("run", chain, "--out", out).returncode == 0
    r = cli("render", out, "--out", tmp_path / "c.png")
    assert r.returncode == 0, r.stderr
    with Image.open(tmp_path / "c.png") as im:
        assert im.format == "PNG" and im.size == (500, 500)
        assert len(im.getcolors(1 << 20)) > 10  # something was drawn
    r = cli("render", out, "--out", tmp_path / "c.gif")
    assert r.returncode == 0, r.stderr
    with Image.open(tmp_path / "c.gif") as im:
        assert im.format == "GIF" and im.n_frames == 6
    r = cli("render", out, "--out", tmp_path / "c.jpg")
    assert r.returncode == 2 and ".png or .gif" in r.stderr
    r = cli("render", out, "--out", tmp_path / "c.png", "--frame", 6)
    assert r.returncode == 2 and "has 6 frames" in r.stderr


def test_info():
    r = cli("info")
    assert r.returncode == 0, r.stderr
    for word in ("fastparticles", "numba", "threads", "threading layer", "cache dir", "h5py"):
        assert word in r.stdout


# -- new-user basics ----------------------------------------------------------------
def test_version_and_python_dash_m():
    from fastparticles import __version__

    r = cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"fastparticles {__version__}"
    r = subprocess.run([sys.executable, "-m", "fastparticles", "--version"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"fastparticles {__version__}"
    r = subprocess.run([sys.executable, "-m", "fastparticles", "validate", "nothing.toml"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "cannot read the file" in r.stderr


# -- every override, with values that differ from the file's and the defaults --------
def test_every_run_override_is_used(chain, tmp_path):
    # file: symplectic_euler, dt 0.001, t_end 0.05, record_every 10, npz by suffix;
    # defaults: symplectic_euler, dt 0.001, t_end 1 s
    out = tmp_path / "o.data"
    r = cli("run", chain, "--out", out, "--format", "hdf5", "--method", "midpoint",
            "--dt", 0.004, "--t-end", 0.036, "--record-every", 4)
    assert r.returncode == 0, r.stderr
    assert "steps              9" in r.stdout and "(hdf5, 4 frames)" in r.stdout
    import h5py
    with h5py.File(out, "r") as f:
        np.testing.assert_allclose(f["t"][()], [0.0, 0.016, 0.032, 0.036], rtol=1e-12)
        meta = f.attrs["meta"]
        assert '"method": "midpoint"' in meta and '"dt": 0.004' in meta
        assert '"steps": 9' in meta and '"record_every": 4' in meta


def test_t_end_and_steps_override_in_either_direction(chain, tmp_path):
    r = cli("run", chain, "--t-end", 0.023)  # file t_end 0.05, default 1 s
    assert r.returncode == 0 and "steps              23" in r.stdout, r.stdout + r.stderr
    stepped = tmp_path / "s.toml"
    stepped.write_text(CHAIN.replace("t_end = 0.05", "steps = 40"))
    r = cli("run", stepped, "--t-end", 0.017)
    assert r.returncode == 0 and "steps              17" in r.stdout, r.stdout + r.stderr
    r = cli("run", chain, "--t-end", 0.02, "--steps", 3)
    assert r.returncode == 2 and "not allowed with" in r.stderr


def test_every_batch_override_is_used(chain, tmp_path):
    out = tmp_path / "out"
    r = cli("batch", chain, "--out", out, "--format", "vtk", "--method", "rk4",
            "--dt", 0.002, "--t-end", 0.03, "--record-every", 5, "--record-v")
    assert r.returncode == 0, r.stdout + r.stderr
    from fastparticles import outputs
    got = outputs.load(out / "chain.pvd")
    assert got.v is not None and got.v.shape == (4, 6, 3)
    np.testing.assert_allclose(got.t, [0.0, 0.01, 0.02, 0.03], rtol=1e-12)
    assert (got.meta["method"], got.meta["dt"], got.meta["steps"]) == ("rk4", 0.002, 15)
    r = cli("batch", chain, "--out", out, "--format", "hdf5", "--steps", 6)
    assert r.returncode == 0, r.stdout + r.stderr
    assert outputs.load(out / "chain.h5").meta["steps"] == 6


# -- outputs: never delete or replace what the run did not create -------------------
def test_vtk_out_on_a_users_directory_deletes_nothing(chain, tmp_path):
    mine = tmp_path / "results"
    mine.mkdir()
    (mine / "paper.tex").write_text("do not delete")
    for extra in ((), ("--force",)):
        r = cli("run", chain, "--out", mine, "--format", "vtk", *extra)
        assert r.returncode == 2, r.stdout + r.stderr
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
        assert (mine / "paper.tex").read_text() == "do not delete"
        assert os.listdir(mine) == ["paper.tex"]
        assert sorted(os.listdir(tmp_path)) == ["chain.toml", "results"]


def test_run_refuses_an_existing_output_unless_force(chain, tmp_path):
    out = tmp_path / "c.npz"
    out.write_bytes(b"precious")
    r = cli("run", chain, "--out", out)
    assert r.returncode == 2 and "exists; pass --force" in r.stderr
    assert "steps" not in r.stdout  # refused before the run
    assert out.read_bytes() == b"precious"
    r = cli("run", chain, "--out", out, "--force")  # not an output of fastparticles: kept
    assert r.returncode == 2 and "--force replaces only an output that fastparticles" in r.stderr
    assert out.read_bytes() == b"precious"
    out.unlink()
    assert cli("run", chain, "--out", out).returncode == 0
    first = os.stat(out).st_ino
    r = cli("run", chain, "--out", out, "--force")  # an output of ours: replaced
    assert r.returncode == 0, r.stderr
    with np.load(out) as d:
        assert d["x"].shape == (6, 6, 3)
    assert os.stat(out).st_ino != first
    assert sorted(os.listdir(tmp_path)) == ["c.npz", "chain.toml"]


@pytest.mark.parametrize("out, message", [("missing/c.npz", "does not exist; create it first"),
                                          ("adir.h5", "is a directory"),
                                          ("adir/x/c.h5", "does not exist")])
def test_output_problems_are_one_line_before_the_run(chain, tmp_path, out, message):
    (tmp_path / "adir.h5").mkdir()
    (tmp_path / "adir").mkdir()
    r = cli("run", chain, "--out", tmp_path / out)
    assert r.returncode == 2, r.stdout + r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr and "steps" not in r.stdout
    assert sorted(os.listdir(tmp_path)) == ["adir", "adir.h5", "chain.toml"]
    assert os.listdir(tmp_path / "adir") == [] and os.listdir(tmp_path / "adir.h5") == []


# -- messages speak of the scene file and options --------------------------------------
def test_stability_warning_is_one_line_about_options(chain, tmp_path):
    p = tmp_path / "stiff.toml"
    p.write_text(CHAIN.replace("ks = 100.0", "ks = 1e7").replace("t_end = 0.05", "steps = 4"))
    r = cli("run", p)
    warn = [ln for ln in r.stderr.splitlines() if "stable" in ln]
    assert len(warn) == 1 and warn[0].startswith("warning: "), r.stderr
    assert "--dt" in warn[0]
    for internal in ("runner.py", "scene.run", "scene.stable_dt", "StabilityWarning",
                     'method="'):
        assert internal not in r.stderr


def test_a_failed_run_names_the_scene_file_not_the_call(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text(CHAIN.replace("ks = 100.0", "ks = 1e6").replace("dt = 0.001", "dt = 0.05")
                 .replace("t_end = 0.05", "t_end = 20.0"))
    r = cli("run", p)
    assert r.returncode == 1
    assert str(p) in r.stderr and "this call" not in r.stderr
    assert "of the call" not in r.stderr and "Traceback" not in r.stderr


def test_a_very_short_run_prints_no_nan_rate(chain):
    r = cli("run", chain, "--steps", 5)  # one record interval (file: every 10 steps)
    assert r.returncode == 0, r.stderr
    rate = [ln for ln in r.stdout.splitlines() if ln.startswith("particle-steps/s")]
    assert len(rate) == 1 and "n/a" in rate[0] and "nan" not in r.stdout
    r = cli("run", chain, "--steps", 0)
    assert r.returncode == 0 and "nan" not in r.stdout, r.stdout + r.stderr


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_scene_file_that_is_a_fifo_ends_every_command(tmp_path):
    fifo = tmp_path / "scene.fifo"
    os.mkfifo(fifo)
    for args in (["run", fifo, "--out", tmp_path / "f.npz"], ["validate", fifo]):
        r = cli(*args, timeout=120)
        assert r.returncode == 2, r.stderr
        assert f"{fifo}: not a regular file (a FIFO)" in r.stderr
    r = cli("batch", fifo, "--out", tmp_path / "out", timeout=120)
    assert r.returncode == 1 and "invalid" in r.stdout and "not a regular file" in r.stdout
    assert not (tmp_path / "f.npz").exists()


def test_out_that_is_an_input_of_the_scene_is_refused(chain, tmp_path):
    # --force replaces a previous output, never the scene's own inputs.
    scene = tmp_path / "s2.toml"
    scene.write_text(chain.read_text())
    before = scene.read_bytes()
    (tmp_path / "link.npz").symlink_to(scene)
    for out in (scene, tmp_path / "link.npz"):
        r = cli("run", scene, "--out", out, "--format", "npz", "--force")
        assert r.returncode == 2, r.stderr
        assert f"--out {out}: is the scene file; writing it would destroy" in r.stderr
        assert scene.read_bytes() == before
    x = np.random.default_rng(11).random((5, 3)) + 1.0
    np.savez(tmp_path / "start.npz", x=x)
    data = (tmp_path / "start.npz").read_bytes()
    reads = tmp_path / "reads.toml"
    reads.write_text('[run]\nsteps = 3\n[[particles]]\nkind = "file"\npath = "start.npz"\n')
    r = cli("run", reads, "--out", tmp_path / "start.npz", "--force")
    assert r.returncode == 2 and "is a file the scene reads" in r.stderr, r.stderr
    # batch: a scene whose input is where its output would go fails, the file kept
    (tmp_path / "start.toml").write_text(reads.read_text())
    r = cli("batch", tmp_path / "start.toml", "--out", tmp_path, "--force")
    assert r.returncode == 1 and "is a file the scene reads" in r.stdout, r.stdout + r.stderr
    assert (tmp_path / "start.npz").read_bytes() == data
