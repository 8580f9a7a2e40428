"""Every scene file in examples/ is valid, runs and renders.

The default tier runs each for a few steps (one batch on the local pool); the
full-length runs, with the physical checks that need them, are ``slow``.
"""

import pathlib
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from fastparticles import outputs, scenefile
from fastparticles.render import render

EXAMPLES = sorted((pathlib.Path(__file__).parent.parent / "examples").glob("*.toml"))
NAMES = [p.stem for p in EXAMPLES]


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "fastparticles.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def test_the_promised_examples_exist():
    assert {"rain", "cloth", "fountain", "chain", "granular", "lj_liquid"} <= set(NAMES)


@pytest.mark.parametrize("path", EXAMPLES, ids=NAMES)
def test_example_is_valid(path):
    spec = scenefile.load(path)
    assert spec.scene["description"]  # says what it shows
    assert spec.particles and (spec.planes or spec.box)  # walls, or a periodic box


def test_examples_run_briefly_and_render(tmp_path):
    r = cli("batch", *EXAMPLES, "--out", tmp_path, "--steps", 12, "--record-every", 4)
    assert r.returncode == 0, r.stdout + r.stderr
    for path in EXAMPLES:
        res = outputs.load(tmp_path / f"{path.stem}.npz")
        n = sum(b["size"] for b in scenefile.load(path).particles)
        assert res.x.shape == (4, n, 3) and np.all(np.isfinite(res.x))
        png = render(tmp_path / f"{path.stem}.npz", tmp_path / f"{path.stem}.png")
        with Image.open(png) as im:
            assert im.format == "PNG"


def inside_planes(x, spec, tol=1e-9):
    for p in spec.planes:
        n = np.asarray(p["normal"]) / np.linalg.norm(p["normal"])
        if np.min((x - np.asarray(p["point"])) @ n) < -tol:
            return False
    return True


@pytest.mark.slow
@pytest.mark.parametrize("path", EXAMPLES, ids=NAMES)
def test_example_full_length(path, tmp_path):
    out = tmp_path / f"{path.stem}.h5"
    r = cli("run", path, "--out", out)
    assert r.returncode == 0, r.stdout + r.stderr
    print(r.stdout)  # wall time, for the record (pytest -s)
    spec = scenefile.load(path)
    res = outputs.load(out)
    assert res.t[-1] == pytest.approx(spec.run.n_steps() * spec.run.dt)
    # nothing ends up behind a plane (the ground, the fountain's walls)
    assert inside_planes(res.x[-1], spec, tol=1e-6)
    gif = render(out, tmp_path / f"{path.stem}.gif", max_frames=24)
    with Image.open(gif) as im:
        assert im.n_frames > 10
