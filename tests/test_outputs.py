"""Outputs: npz, HDF5 (read back with h5py), VTK (read back with meshio); atomic writes;
the run loop's frames against Scene.run's own recording."""

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import meshio
import numpy as np
import pytest

from fastparticles import outputs, runner, scenefile

N = 7
SPRINGS = np.array([[0, 1], [2, 3]])


def frames(k=4, n=N):
    rng = np.random.default_rng(1)
    return np.arange(k) * 0.25, rng.random((k, n, 3)), rng.random((k, n, 3))


def write(fmt, path, record_v=True, k=4):
    t, x, v = frames(k)
    with outputs.open_writer(fmt, path, N, np.float64, record_v, SPRINGS, {"method": "m"}) as w:
        for j in range(k):
            w.write(t[j], x[j], v[j])
    return t, x, v


def test_npz_round_trip(tmp_path):
    p = tmp_path / "a.npz"
    t, x, v = write("npz", p)
    with np.load(p) as d:  # plain numpy, no pickle needed
        np.testing.assert_array_equal(d["t"], t)
        np.testing.assert_array_equal(d["x"], x)
        np.testing.assert_array_equal(d["v"], v)
        np.testing.assert_array_equal(d["springs"], SPRINGS)
        assert json.loads(str(d["meta"])) == {"method": "m"}
    r = outputs.load(p)
    np.testing.assert_array_equal(r.x, x)


def test_npz_without_velocities_has_no_v(tmp_path):
    p = tmp_path / "a.npz"
    write("npz", p, record_v=False)
    with np.load(p) as d:
        assert "v" not in d and d["x"].shape == (4, N, 3)


def test_hdf5_read_back_with_h5py(tmp_path):
    p = tmp_path / "a.h5"
    t, x, v = write("hdf5", p)
    with h5py.File(p, "r") as f:
        np.testing.assert_array_equal(f["t"][()], t)
        np.testing.assert_array_equal(f["x"][()], x)
        np.testing.assert_array_equal(f["v"][()], v)
        np.testing.assert_array_equal(f["springs"][()], SPRINGS)
        assert f["x"].chunks == (1, N, 3) and f["x"].maxshape == (None, N, 3)
        assert json.loads(f.attrs["meta"]) == {"method": "m"}


READER = """
import sys, h5py
with h5py.File(sys.argv[1], "r", swmr=True) as f:
    print(f["t"].shape[0], f["x"].shape[0], float(f["x"][-1, 0, 0]))
"""


def test_hdf5_is_readable_while_the_run_writes(tmp_path):
    p = tmp_path / "a.h5"
    t, x, _ = frames(3)
    w = outputs.open_writer("hdf5", p, N, np.float64)
    try:
        for j in range(2):
            w.write(t[j], x[j])
        # another process reads the file in progress, up to its last record
        out = subprocess.run([sys.executable, "-c", READER, outputs.partial_path(p)],
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        k_t, k_x, last = out.stdout.split()
        assert (int(k_t), int(k_x)) == (2, 2) and float(last) == x[1, 0, 0]
        assert not p.exists()  # nothing under the final name until the run ends
        w.write(t[2], x[2])
    finally:
        w.commit()
    with h5py.File(p, "r") as f:
        np.testing.assert_array_equal(f["x"][()], x)
    assert not os.path.exists(outputs.partial_path(p))


def test_vtk_read_back_with_meshio(tmp_path):
    p = tmp_path / "a.vtk"
    t, x, v = write("vtk", p)
    assert p.is_dir()
    root = ET.parse(p / "a.pvd").getroot()
    assert root.get("type") == "Collection"
    sets = list(root.iter("DataSet"))
    assert [float(s.get("timestep")) for s in sets] == list(t)
    for j, s in enumerate(sets):
        mesh = meshio.read(p / s.get("file"))
        np.testing.assert_array_equal(mesh.points, x[j])
        np.testing.assert_array_equal(mesh.point_data["velocity"], v[j])
        cells = {c.type: c.data for c in mesh.cells}
        np.testing.assert_array_equal(cells["vertex"].ravel(), np.arange(N))
        np.testing.assert_array_equal(cells["line"], SPRINGS)
    r = outputs.load(p)
    np.testing.assert_array_equal(r.t, t)
    np.testing.assert_array_equal(r.x, x)
    np.testing.assert_array_equal(r.springs, SPRINGS)


def test_vtk_replaces_an_existing_output(tmp_path):
    p = tmp_path / "a.vtk"
    write("vtk", p, k=4)
    write("vtk", p, k=2)
    assert len(outputs.load(p).t) == 2
    assert sorted(os.listdir(tmp_path)) == ["a.vtk"]


@pytest.mark.parametrize("fmt, suffix", [("npz", ".npz"), ("hdf5", ".h5"), ("vtk", ".vtk")])
def test_failed_run_leaves_nothing_and_keeps_an_old_output(tmp_path, fmt, suffix):
    p = tmp_path / ("a" + suffix)
    t, x, _ = frames()
    with pytest.raises(RuntimeError, match="boom"):
        with outputs.open_writer(fmt, p, N, np.float64) as w:
            w.write(t[0], x[0])
            raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []
    write(fmt, p, record_v=False, k=3)
    with pytest.raises(RuntimeError, match="boom"):
        with outputs.open_writer(fmt, p, N, np.float64) as w:
            w.write(t[0], x[0])
            raise RuntimeError("boom")
    assert len(outputs.load(p).t) == 3  # the earlier output, untouched
    assert os.listdir(tmp_path) == [p.name]


def test_format_from_suffix():
    assert outputs.format_for("a.npz") == "npz"
    assert outputs.format_for("a.hdf5") == "hdf5" and outputs.format_for("a.H5") == "hdf5"
    assert outputs.format_for("a.vtk") == "vtk"
    assert outputs.format_for("a.bin", "npz") == "npz"
    with pytest.raises(ValueError, match="cannot tell the format"):
        outputs.format_for("a.bin")


SCENE = """
[run]
method = "symplectic_euler"
dt = 0.002
steps = 23
record_every = 5
record_v = true
[gravity]
g = [0.0, 0.0, -9.81]
[drag]
k = 0.05
[[particles]]
kind = "cloth"
shape = [4, 5]
spacing = 0.1
origin = [0.0, 0.0, 0.3]
pin = "two_corners"
[[planes]]
normal = [0.0, 0.0, 1.0]
restitution = 0.2
"""


@pytest.mark.parametrize("suffix", [".npz", ".h5", ".vtk"])
def test_run_frames_equal_scene_run_recording(tmp_path, suffix):
    path = tmp_path / "c.toml"
    path.write_text(SCENE)
    out = tmp_path / ("c" + suffix)
    _, settings, report = runner.run_file(path, out)
    assert report.steps == 23 and report.frames == 6  # start, 4 x 5 steps, the last 3
    ref_scene, springs = scenefile.build(scenefile.load(path))
    ref = ref_scene.run(23 * 0.002, dt=0.002, method="symplectic_euler", record_every=5,
                        record_v=True)
    got = outputs.load(out)
    np.testing.assert_allclose(got.t, ref.t, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got.x, ref.x)
    np.testing.assert_array_equal(got.v, ref.v)
    np.testing.assert_array_equal(got.springs, springs)
    assert got.meta["method"] == "symplectic_euler" and got.meta["steps"] == 23


def test_blow_up_fails_the_run_and_leaves_no_output(tmp_path):
    path = tmp_path / "b.toml"
    path.write_text('[run]\nmethod = "euler"\ndt = 0.1\nsteps = 400\n'
                    '[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 1.0\n'
                    '[[springs]]\npairs = [[0, 1]]\nks = 1e4\nkd = 0.0\nrest = 2.0\n')
    with pytest.raises(runner.RunFailed, match="non-finite|unstable"):
        runner.run_file(path, tmp_path / "b.h5")
    assert sorted(os.listdir(tmp_path)) == ["b.toml"]


def test_overrides_replace_file_values():
    s = scenefile.RunSettings(method="euler", dt=0.1, t_end=2.0)
    o = runner.with_overrides(s, steps=7, dt=None)
    assert (o.steps, o.t_end, o.dt, o.method) == (7, None, 0.1, "euler")
    o = runner.with_overrides(scenefile.RunSettings(steps=5), t_end=1.0, dt=0.5)
    assert o.n_steps() == 2
