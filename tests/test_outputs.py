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


def write(fmt, path, record_v=True, k=4, force=False):
    t, x, v = frames(k)
    with outputs.open_writer(fmt, path, N, np.float64, record_v, SPRINGS, {"method": "m"},
                             force=force) as w:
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
        out = subprocess.run([sys.executable, "-c", READER, w.tmp],
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        k_t, k_x, last = out.stdout.split()
        assert (int(k_t), int(k_x)) == (2, 2) and float(last) == x[1, 0, 0]
        assert not p.exists()  # nothing under the final name until the run ends
        w.write(t[2], x[2])
        partial = w.tmp
    finally:
        w.commit()
    with h5py.File(p, "r") as f:
        np.testing.assert_array_equal(f["x"][()], x)
    assert not os.path.exists(partial) and os.listdir(tmp_path) == ["a.h5"]


def names(fmt, p):
    """What an output ``p`` is on disk: the file, and a vtk output's frames folder."""
    return sorted([p.name, p.stem] if fmt == "vtk" else [p.name])


def test_vtk_read_back_with_meshio(tmp_path):
    p = tmp_path / "a.pvd"
    t, x, v = write("vtk", p)
    # ParaView's layout: the index file, and the frames in a folder beside it
    assert p.is_file() and (tmp_path / "a").is_dir()
    assert sorted(os.listdir(tmp_path)) == ["a", "a.pvd"]
    root = ET.parse(p).getroot()
    assert root.get("type") == "Collection"
    sets = list(root.iter("DataSet"))
    assert [float(s.get("timestep")) for s in sets] == list(t)
    assert [s.get("file") for s in sets] == [f"a/a_{j:05d}.vtu" for j in range(len(t))]
    for j, s in enumerate(sets):
        mesh = meshio.read(tmp_path / s.get("file"))
        np.testing.assert_array_equal(mesh.points, x[j])
        np.testing.assert_array_equal(mesh.point_data["velocity"], v[j])
        np.testing.assert_array_equal(mesh.point_data["id"], np.arange(N))
        assert "mass" not in mesh.point_data and "radius" not in mesh.point_data
        cells = {c.type: c.data for c in mesh.cells}
        np.testing.assert_array_equal(cells["vertex"].ravel(), np.arange(N))
        np.testing.assert_array_equal(cells["line"], SPRINGS)
    r = outputs.load(p)
    np.testing.assert_array_equal(r.t, t)
    np.testing.assert_array_equal(r.x, x)
    np.testing.assert_array_equal(r.springs, SPRINGS)


def test_vtk_times_have_15_digits_in_the_index_and_load_exactly(tmp_path):
    p = tmp_path / "a.pvd"
    t = np.array([0.0, 0.1 + 0.02, 1 / 3])  # 0.12000000000000001, 0.3333333333333333
    x = np.random.default_rng(2).random((3, N, 3))
    with outputs.open_writer("vtk", p, N, np.float64) as w:
        for j in range(3):
            w.write(t[j], x[j])
    stamps = [s.get("timestep") for s in ET.parse(p).getroot().iter("DataSet")]
    assert stamps == ["0", "0.12", "0.333333333333333"]
    r = outputs.load(p)
    np.testing.assert_array_equal(r.t, t)  # the exact float64s, from meta.json
    assert "frame_times" not in r.meta


def test_vtk_point_data_mass_and_radius(tmp_path):
    p = tmp_path / "a.pvd"
    mass = np.linspace(0.5, 2.0, N)
    radius = np.full(N, 0.03)
    t, x, _ = frames(2)
    with outputs.open_writer("vtk", p, N, np.float64, mass=mass, radius=radius) as w:
        for j in range(2):
            w.write(t[j], x[j])
    for j in range(2):
        mesh = meshio.read(tmp_path / "a" / f"a_{j:05d}.vtu")
        np.testing.assert_array_equal(mesh.point_data["mass"], mass)
        np.testing.assert_array_equal(mesh.point_data["radius"], radius)
        assert mesh.point_data["id"].dtype == np.int64
    with pytest.raises(ValueError, match="radius: must be finite and >= 0"):
        outputs.open_writer("vtk", tmp_path / "b.pvd", N, np.float64, radius=-1.0)
    assert sorted(os.listdir(tmp_path)) == ["a", "a.pvd"]


def test_vtk_loads_the_directory_layout_of_earlier_versions(tmp_path):
    old = tmp_path / "r.vtk"  # a directory: r.pvd, frames and meta.json side by side
    old.mkdir()
    t, x, v = frames(2)
    for j in range(2):
        meshio.write(old / f"r_{j:05d}.vtu",
                     meshio.Mesh(x[j], [("vertex", np.arange(N).reshape(-1, 1))],
                                 point_data={"velocity": v[j]}), file_format="vtu")
    root = ET.Element("VTKFile", type="Collection", version="0.1")
    coll = ET.SubElement(root, "Collection")
    for j in range(2):
        ET.SubElement(coll, "DataSet", timestep=repr(float(t[j])), part="0",
                      file=f"r_{j:05d}.vtu")
    ET.ElementTree(root).write(old / "r.pvd")
    (old / "meta.json").write_text('{"steps": 9}')
    r = outputs.load(old)
    np.testing.assert_array_equal(r.x, x)
    np.testing.assert_array_equal(r.v, v)
    np.testing.assert_array_equal(r.t, t)
    assert r.meta == {"steps": 9}


def test_vtk_index_naming_a_frame_outside_its_folder_is_refused(tmp_path):
    p = tmp_path / "a.pvd"
    p.write_text('<VTKFile type="Collection"><Collection>'
                 '<DataSet timestep="0" file="../../etc/passwd"/></Collection></VTKFile>')
    with pytest.raises(ValueError, match="outside the output's folder"):
        outputs.load(p)


def test_vtk_suffix_and_format_need_a_pvd_index():
    with pytest.raises(ValueError, match=r"name its index x\.pvd"):
        outputs.format_for("x.vtk")
    with pytest.raises(ValueError, match=r"name its index x\.pvd"):
        outputs.format_for("x.vtkdir", "vtk")
    assert outputs.format_for("x.pvd") == "vtk" and outputs.FORMATS["vtk"] == ".pvd"


def test_vtk_replaces_an_existing_output_with_force(tmp_path):
    p = tmp_path / "a.pvd"
    write("vtk", p, k=4)
    write("vtk", p, k=2, force=True)
    assert len(outputs.load(p).t) == 2
    assert sorted(os.listdir(tmp_path)) == ["a", "a.pvd"]
    assert sorted(os.listdir(tmp_path / "a")) == ["a_00000.vtu", "a_00001.vtu", "meta.json"]


@pytest.mark.parametrize("fmt, suffix", [("npz", ".npz"), ("hdf5", ".h5"), ("vtk", ".pvd")])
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
        with outputs.open_writer(fmt, p, N, np.float64, force=True) as w:
            w.write(t[0], x[0])
            raise RuntimeError("boom")
    assert len(outputs.load(p).t) == 3  # the earlier output, untouched
    assert sorted(os.listdir(tmp_path)) == names(fmt, p)


def test_format_from_suffix():
    assert outputs.format_for("a.npz") == "npz"
    assert outputs.format_for("a.hdf5") == "hdf5" and outputs.format_for("a.H5") == "hdf5"
    assert outputs.format_for("a.pvd") == "vtk"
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


@pytest.mark.parametrize("suffix", [".npz", ".h5", ".pvd"])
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


# -- what an output path may and may not do ------------------------------------------
FORMAT_SUFFIX = [("npz", ".npz"), ("hdf5", ".h5"), ("vtk", ".pvd")]


def tree(root):
    """Every path under ``root`` with its bytes (directories as None)."""
    out = {}
    for d, dirs, files in os.walk(root):
        for name in dirs:
            out[os.path.relpath(os.path.join(d, name), root)] = None
        for name in files:
            with open(os.path.join(d, name), "rb") as fh:
                out[os.path.relpath(os.path.join(d, name), root)] = fh.read()
    return out


@pytest.mark.parametrize("fmt, suffix", FORMAT_SUFFIX)
def test_an_existing_output_is_refused_without_force(tmp_path, fmt, suffix):
    p = tmp_path / ("a" + suffix)
    write(fmt, p, k=3)
    before = tree(tmp_path)
    with pytest.raises(outputs.OutputRefused, match="exists; pass --force"):
        outputs.open_writer(fmt, p, N, np.float64)
    assert tree(tmp_path) == before
    write(fmt, p, k=2, force=True)
    assert len(outputs.load(p).t) == 2 and sorted(os.listdir(tmp_path)) == names(fmt, p)


@pytest.mark.parametrize("force", [False, True])
def test_vtk_never_deletes_a_directory_of_user_files(tmp_path, force):
    mine = tmp_path / "mine"  # where the frames of mine.pvd would go
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    (mine / "sub").mkdir()
    (mine / "sub" / "data.csv").write_text("1,2,3")
    before = tree(tmp_path)
    with pytest.raises(outputs.OutputRefused, match="thesis.tex"):
        write("vtk", tmp_path / "mine.pvd", force=force)
    assert tree(tmp_path) == before
    (tmp_path / "dir.pvd").mkdir()  # a directory where the index goes
    (tmp_path / "dir.pvd" / "keep").write_text("x")
    before = tree(tmp_path)
    with pytest.raises(outputs.OutputRefused, match="is a directory"):
        write("vtk", tmp_path / "dir.pvd", force=force)
    (tmp_path / "frames").write_text("a file where the frames folder goes")
    with pytest.raises(outputs.OutputRefused, match="is not a directory"):
        write("vtk", tmp_path / "frames.pvd", force=force)
    before["frames"] = b"a file where the frames folder goes"
    assert tree(tmp_path) == before


def test_vtk_with_force_keeps_a_user_file_added_to_an_old_output(tmp_path):
    p = tmp_path / "a.pvd"
    write("vtk", p, k=3)
    (tmp_path / "a" / "notes.txt").write_text("mine")
    with pytest.raises(outputs.OutputRefused, match="notes.txt"):
        write("vtk", p, k=2, force=True)
    assert (tmp_path / "a" / "notes.txt").read_text() == "mine"
    assert len(outputs.load(p).t) == 3


def test_vtk_frames_folder_alone_counts_as_an_existing_output(tmp_path):
    p = tmp_path / "a.pvd"
    write("vtk", p, k=3)
    p.unlink()  # e.g. a user removed the index but not the frames
    with pytest.raises(outputs.OutputRefused, match=r"exists \(its frames folder"):
        write("vtk", p, k=2)
    write("vtk", p, k=2, force=True)
    assert len(outputs.load(p).t) == 2 and sorted(os.listdir(tmp_path)) == ["a", "a.pvd"]


@pytest.mark.parametrize("fmt, suffix", [("npz", ".npz"), ("hdf5", ".h5")])
def test_a_file_output_naming_a_directory_is_refused_even_with_force(tmp_path, fmt, suffix):
    p = tmp_path / ("d" + suffix)
    p.mkdir()
    (p / "keep").write_text("x")
    with pytest.raises(outputs.OutputRefused, match="is a directory"):
        write(fmt, p, force=True)
    assert (p / "keep").read_text() == "x" and os.listdir(tmp_path) == [p.name]


@pytest.mark.parametrize("fmt, suffix", FORMAT_SUFFIX)
def test_a_missing_directory_is_refused_at_once(tmp_path, fmt, suffix):
    with pytest.raises(outputs.OutputRefused, match="does not exist; create it first"):
        outputs.open_writer(fmt, tmp_path / "no" / ("a" + suffix), N, np.float64)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("fmt, suffix", FORMAT_SUFFIX)
def test_an_unwritable_directory_is_refused_at_once(tmp_path, monkeypatch, fmt, suffix):
    # As root, chmod does not stop writes: inject the EACCES a read-only
    # directory gives (tests/faults has the real read-only mount).
    real_open, real_mkdir = os.open, os.mkdir

    def deny(real):
        def f(path, *a, **k):
            if str(path).startswith(str(tmp_path)):
                raise PermissionError(13, "Permission denied", str(path))
            return real(path, *a, **k)
        return f
    monkeypatch.setattr(os, "open", deny(real_open))
    monkeypatch.setattr(os, "mkdir", deny(real_mkdir))
    with pytest.raises(outputs.OutputRefused, match="Permission denied"):
        outputs.open_writer(fmt, tmp_path / ("a" + suffix), N, np.float64)
    monkeypatch.undo()
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("fmt, suffix", FORMAT_SUFFIX)
def test_a_second_writer_is_refused_and_partials_are_unique(tmp_path, fmt, suffix):
    p = tmp_path / ("a" + suffix)
    t, x, _ = frames()
    first = outputs.open_writer(fmt, p, N, np.float64)
    first.write(t[0], x[0])
    with pytest.raises(outputs.OutputRefused, match="another fastparticles process is writing"):
        outputs.open_writer(fmt, p, N, np.float64, force=True)
    assert os.path.exists(first.tmp)  # the refused writer touched nothing of the first's
    assert str(os.getpid()) in os.path.basename(first.tmp)
    first.write(t[1], x[1])
    first.commit()
    assert len(outputs.load(p).t) == 2 and sorted(os.listdir(tmp_path)) == names(fmt, p)
    # the lock went with the writer: the next one may start
    write(fmt, p, k=3, force=True)
    assert len(outputs.load(p).t) == 3


@pytest.mark.parametrize("fmt, suffix, appears", [("npz", ".npz", "a.npz"),
                                                   ("hdf5", ".h5", "a.h5"),
                                                   ("vtk", ".pvd", "a.pvd"),
                                                   ("vtk", ".pvd", "a/other.txt")])
def test_an_output_that_appears_meanwhile_is_not_replaced(tmp_path, fmt, suffix, appears):
    p = tmp_path / ("a" + suffix)
    t, x, _ = frames()
    w = outputs.open_writer(fmt, p, N, np.float64)
    w.write(t[0], x[0])
    mine = tmp_path / appears
    mine.parent.mkdir(exist_ok=True)
    mine.write_text("someone else's")
    with pytest.raises(outputs.OutputError, match="appeared while the run wrote it") as e:
        w.commit()
    assert mine.read_text() == "someone else's"
    kept = str(e.value).rsplit(" at ", 1)[1]  # the run's frames, named in the message
    assert kept.startswith(str(p) + ".partial-") and os.path.exists(kept)
    top = appears.split("/")[0]
    assert sorted(os.listdir(tmp_path)) == sorted([top, os.path.basename(kept)])


def test_vtk_an_index_that_appears_after_the_frames_moved_is_kept(tmp_path, monkeypatch):
    # The index appears in the instant between the frames folder and the
    # index being moved into place: the frames go back into the partial.
    p = tmp_path / "a.pvd"
    t, x, _ = frames()
    w = outputs.open_writer("vtk", p, N, np.float64)
    w.write(t[0], x[0])
    real_link = os.link

    def link(src, dst, *a, **k):
        if str(dst) == str(p):
            p.write_text("someone else's")
        return real_link(src, dst, *a, **k)
    monkeypatch.setattr(os, "link", link)
    with pytest.raises(outputs.OutputError, match="appeared while the run wrote it") as e:
        w.commit()
    monkeypatch.undo()
    assert p.read_text() == "someone else's"
    kept = str(e.value).rsplit(" at ", 1)[1]
    assert sorted(os.listdir(kept)) == ["a.pvd", "a_00000.vtu", "meta.json"]
    assert sorted(os.listdir(tmp_path)) == sorted(["a.pvd", os.path.basename(kept)])


def enospc(*a, **k):
    raise OSError(28, "No space left on device")


@pytest.mark.parametrize("fmt, suffix", FORMAT_SUFFIX)
def test_a_full_disk_is_an_output_error_and_leaves_nothing(tmp_path, monkeypatch, fmt, suffix):
    p = tmp_path / ("a" + suffix)
    t, x, _ = frames()
    if fmt == "npz":
        monkeypatch.setattr(np, "savez", enospc)
    elif fmt == "vtk":
        monkeypatch.setattr(meshio, "write", enospc)
    with pytest.raises(outputs.OutputError, match="No space left on device"):
        with outputs.open_writer(fmt, p, N, np.float64) as w:
            if fmt == "hdf5":
                monkeypatch.setattr(w.file, "flush", enospc)
            for j in range(3):
                w.write(t[j], x[j])
    assert os.listdir(tmp_path) == []


def test_output_problems_are_found_before_the_run(tmp_path, monkeypatch):
    path = tmp_path / "c.toml"
    path.write_text(SCENE)

    def no_run(*a, **k):
        raise AssertionError("the run started")
    monkeypatch.setattr(runner, "execute", no_run)
    (tmp_path / "c.npz").write_text("old")
    (tmp_path / "d.h5").mkdir()
    for out, match in [(tmp_path / "missing" / "c.npz", "does not exist"),
                       (tmp_path / "c.npz", "exists; pass --force"),
                       (tmp_path / "d.h5", "is a directory")]:
        with pytest.raises(outputs.OutputRefused, match=match):
            runner.run_file(path, out)
    assert (tmp_path / "c.npz").read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["c.npz", "c.toml", "d.h5"]


def test_t_end_override_is_used():
    # t_end different from the file's (steps = 5) and from the default (1 s)
    s = runner.with_overrides(scenefile.RunSettings(dt=0.01, steps=5), t_end=0.37)
    assert (s.t_end, s.steps, s.n_steps()) == (0.37, None, 37)
    s = runner.with_overrides(scenefile.RunSettings(dt=0.01, t_end=2.5), steps=9)
    assert (s.t_end, s.steps, s.n_steps()) == (None, 9, 9)
    with pytest.raises(ValueError, match="not both"):
        runner.with_overrides(scenefile.RunSettings(), t_end=0.5, steps=3)


def test_with_force_a_directory_that_appears_meanwhile_is_not_replaced(tmp_path):
    p = tmp_path / "a.npz"
    t, x, _ = frames()
    w = outputs.open_writer("npz", p, N, np.float64, force=True)
    w.write(t[0], x[0])
    p.mkdir()
    (p / "keep").write_text("x")
    with pytest.raises(outputs.OutputError, match="cannot move the output into place") as e:
        w.commit()
    assert (p / "keep").read_text() == "x"
    kept = str(e.value).rsplit(" at ", 1)[1]  # the run's frames, named in the message
    with np.load(kept) as d:
        np.testing.assert_array_equal(d["x"], x[:1])


def test_remove_abandoned_removes_only_the_named_writers_partials(tmp_path):
    p = tmp_path / "a.pvd"
    dead = tmp_path / "a.pvd.partial-4242-abc_12"
    dead.mkdir()
    (dead / "a_00000.vtu").write_text("frame")
    (tmp_path / "a.pvd.partial-4343-xyz").mkdir()  # another writer's
    (tmp_path / "b.pvd.partial-4242-abc").mkdir()  # another output's
    (tmp_path / "a.pvd.partial-4242-abc.txt").write_text("not our pattern")
    with outputs.lock(p, "busy"):  # a writer is active: nothing is touched
        assert outputs.remove_abandoned(p, {4242}) == []
    assert outputs.remove_abandoned(p, {4242}) == [dead.name]
    assert sorted(os.listdir(tmp_path)) == ["a.pvd.partial-4242-abc.txt",
                                            "a.pvd.partial-4343-xyz", "b.pvd.partial-4242-abc"]
    user = tmp_path / "a.pvd.partial-4343-xyz" / "mine.txt"
    user.write_text("x")
    assert outputs.remove_abandoned(p, {4343}) == []  # a file we did not write: kept
    assert user.read_text() == "x"


def test_vtk_force_keeps_the_old_output_when_the_new_one_cannot_move_in(tmp_path, monkeypatch):
    p = tmp_path / "a.pvd"
    write("vtk", p, k=3)
    t, x, _ = frames()
    w = outputs.open_writer("vtk", p, N, np.float64, force=True)
    w.write(t[0], x[0])
    real_rename, partial = os.rename, w.tmp

    def rename(src, dst, *a, **k):
        if str(src) == partial:
            raise OSError(5, "Input/output error")
        return real_rename(src, dst, *a, **k)
    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(outputs.OutputError, match="cannot move the output into place") as e:
        w.commit()
    monkeypatch.undo()
    assert len(outputs.load(p).t) == 3  # the old output, whole, where it was
    assert str(e.value).endswith(partial) and os.path.isdir(partial)
    assert sorted(os.listdir(tmp_path)) == sorted(["a", "a.pvd", os.path.basename(partial)])


# -- the lock file beside an output --------------------------------------------------
@pytest.mark.parametrize("fmt, suffix", FORMAT_SUFFIX)
def test_a_symlink_under_the_lock_name_is_refused_and_its_target_kept(tmp_path, fmt, suffix):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    lockname = tmp_path / f".a{suffix}.lock"
    lockname.symlink_to(victim)
    with pytest.raises(outputs.OutputRefused, match="is a symbolic link"):
        write(fmt, tmp_path / ("a" + suffix))
    assert victim.read_text() == "precious" and os.path.islink(lockname)
    assert sorted(os.listdir(tmp_path)) == sorted(["victim.txt", lockname.name])
    dangling = tmp_path / ".b.npz.lock"  # a link to nothing is not created through either
    dangling.symlink_to(tmp_path / "made.txt")
    with pytest.raises(outputs.OutputRefused, match="is a symbolic link"):
        write("npz", tmp_path / "b.npz")
    assert not (tmp_path / "made.txt").exists()


def test_a_users_file_under_the_lock_name_is_neither_truncated_nor_removed(tmp_path):
    user = tmp_path / ".a.npz.lock"
    user.write_text("precious\n")
    with pytest.raises(outputs.OutputRefused, match="is not a fastparticles lock file"):
        write("npz", tmp_path / "a.npz")
    assert user.read_text() == "precious\n"
    # a hard link to a user's file, even one that reads like a pid, is not ours either
    (tmp_path / "digits.txt").write_text("123\n")
    os.link(tmp_path / "digits.txt", tmp_path / ".b.npz.lock")
    with pytest.raises(outputs.OutputRefused, match="has other links"):
        write("npz", tmp_path / "b.npz")
    assert (tmp_path / "digits.txt").read_text() == "123\n"
    os.mkfifo(tmp_path / ".c.npz.lock")
    with pytest.raises(outputs.OutputRefused, match="is not a regular file"):
        write("npz", tmp_path / "c.npz")
    assert sorted(os.listdir(tmp_path)) == [".a.npz.lock", ".b.npz.lock", ".c.npz.lock",
                                            "digits.txt"]


def test_a_lock_file_left_by_a_killed_run_is_reused_and_removed(tmp_path):
    for text in ("", "4242\n", "fastparticles lock, pid 4242\n"):
        (tmp_path / ".a.npz.lock").write_text(text)
        write("npz", tmp_path / "a.npz", force=bool(text))
        assert sorted(os.listdir(tmp_path)) == ["a.npz"]


def test_the_lock_file_names_its_holder(tmp_path):
    p = tmp_path / "a.npz"
    with outputs.lock(p, "busy"):
        assert (tmp_path / ".a.npz.lock").read_text() == f"fastparticles lock, pid {os.getpid()}\n"
    assert os.listdir(tmp_path) == []


def test_a_batch_lock_that_is_a_users_file_is_refused(tmp_path):
    from fastparticles import batch
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / ".fastparticles-batch.lock").symlink_to(victim)
    (tmp_path / "s.toml").write_text(SCENE)
    with pytest.raises(outputs.OutputRefused, match="is a symbolic link"):
        batch.batch([str(tmp_path / "s.toml")], str(out), "npz", 1, None, False, {})
    assert victim.read_text() == "precious"
    assert os.listdir(out) == [".fastparticles-batch.lock"]


def test_a_full_disk_when_the_lock_is_taken_is_refused_and_leaves_no_lock(tmp_path,
                                                                          monkeypatch):
    def full(fd, data):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "write", full)
    with pytest.raises(outputs.OutputRefused, match="No space left on device"):
        write("npz", tmp_path / "a.npz")
    monkeypatch.undo()
    assert os.listdir(tmp_path) == []


# -- --force replaces only what fastparticles wrote ----------------------------------------
@pytest.mark.parametrize("fmt, suffix", FORMAT_SUFFIX)
def test_force_does_not_replace_a_users_file(tmp_path, fmt, suffix):
    p = tmp_path / ("user" + suffix)
    p.write_text("precious")
    with pytest.raises(outputs.OutputRefused, match="--force replaces only an output that "
                                                    "fastparticles wrote"):
        write(fmt, p, force=True)
    assert p.read_text() == "precious" and os.listdir(tmp_path) == [p.name]


def test_force_does_not_replace_other_npz_or_hdf5_files(tmp_path):
    other = tmp_path / "other.npz"
    np.savez(other, t=np.zeros(2), x=np.zeros((2, N, 3)), weights=np.ones(3))  # not ours
    np.savez(tmp_path / "nometa.npz", t=np.zeros(2), x=np.zeros((2, N, 3)))
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["t"], f["x"] = np.zeros(2), np.zeros((2, N, 3))  # no meta attribute
    before = tree(tmp_path)
    for name in ("other.npz", "nometa.npz", "other.h5"):
        with pytest.raises(outputs.OutputRefused, match="is not an? (npz|HDF5) output of "
                                                        "fastparticles"):
            write(outputs.format_for(name), tmp_path / name, force=True)
    assert tree(tmp_path) == before


@pytest.mark.parametrize("fmt, suffix", FORMAT_SUFFIX)
def test_force_does_not_replace_a_fifo_or_a_symlink(tmp_path, fmt, suffix):
    fifo = tmp_path / ("fifo" + suffix)
    os.mkfifo(fifo)
    with pytest.raises(outputs.OutputRefused, match="is not a regular file"):
        write(fmt, fifo, force=True)
    ours = tmp_path / "ours"
    ours.mkdir()
    write(fmt, ours / ("a" + suffix), k=3)  # an output of ours, behind a link
    link = tmp_path / ("link" + suffix)
    link.symlink_to(ours / ("a" + suffix))
    with pytest.raises(outputs.OutputRefused, match="is a symbolic link"):
        write(fmt, link, force=True)
    assert os.path.islink(link) and len(outputs.load(ours / ("a" + suffix)).t) == 3
    import stat
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert sorted(os.listdir(tmp_path)) == sorted([fifo.name, "ours", link.name])


def test_force_checks_again_before_the_output_moves_in(tmp_path):
    p = tmp_path / "a.npz"
    write("npz", p, k=3)
    t, x, _ = frames()
    w = outputs.open_writer("npz", p, N, np.float64, force=True)
    w.write(t[0], x[0])
    p.unlink()
    p.write_text("the user's, meanwhile")
    with pytest.raises(outputs.OutputError, match="appeared while the run wrote it") as e:
        w.commit()
    assert p.read_text() == "the user's, meanwhile"
    kept = str(e.value).rsplit(" at ", 1)[1]
    with np.load(kept) as d:
        np.testing.assert_array_equal(d["x"], x[:1])


def test_vtk_force_keeps_a_users_meta_json_index_and_empty_folder(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "meta.json").write_text('{"mine": 1}')  # not a vtk output's meta.json
    (tmp_path / "b").mkdir()  # an empty folder of the user's
    (tmp_path / "c.pvd").write_text("my notes")  # a user's file where an index goes
    before = tree(tmp_path)
    with pytest.raises(outputs.OutputRefused, match="meta.json"):
        write("vtk", tmp_path / "a.pvd", force=True)
    with pytest.raises(outputs.OutputRefused, match="holds no output of fastparticles"):
        write("vtk", tmp_path / "b.pvd", force=True)
    with pytest.raises(outputs.OutputRefused, match="is not a ParaView collection"):
        write("vtk", tmp_path / "c.pvd", force=True)
    assert tree(tmp_path) == before
    write("vtk", tmp_path / "d.pvd", k=3)  # our own output is still replaced
    write("vtk", tmp_path / "d.pvd", k=2, force=True)
    assert len(outputs.load(tmp_path / "d.pvd").t) == 2


def test_vtk_frames_outside_the_frames_folder_are_not_read(tmp_path):
    p = tmp_path / "a.pvd"
    write("vtk", p, k=2)
    secret = tmp_path / "secret"
    secret.mkdir()
    os.replace(tmp_path / "a" / "a_00001.vtu", secret / "s.vtu")
    os.symlink(secret / "s.vtu", tmp_path / "a" / "a_00001.vtu")  # a link out of the folder
    with pytest.raises(ValueError, match=r"a_00001\.vtu'? is outside the output's folder"):
        outputs.load(p)
    # an entry beside the frames folder, not in it (no '..' needed)
    os.replace(secret / "s.vtu", tmp_path / "beside.vtu")
    os.remove(tmp_path / "a" / "a_00001.vtu")
    p.write_text(p.read_text().replace("a/a_00001.vtu", "beside.vtu"))
    with pytest.raises(ValueError, match="'beside.vtu' is outside the output's folder"):
        outputs.load(p)
    from fastparticles.render import render
    with pytest.raises(ValueError, match="beside.vtu"):
        render(p, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_vtk_loads_through_a_linked_index_and_frames_folder(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    t, _, _ = write("vtk", real / "a.pvd", k=3)
    (tmp_path / "l.pvd").symlink_to(real / "a.pvd")
    np.testing.assert_array_equal(outputs.load(tmp_path / "l.pvd").t, t)
