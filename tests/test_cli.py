"""The ``fastparticles`` command, run as a subprocess."""

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from fastparticles import integrators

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
    r = cli("run", chain, "--out", tmp_path / "x.vtkdir", "--format", "vtk")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "x.vtkdir" / "x.pvd").exists()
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
