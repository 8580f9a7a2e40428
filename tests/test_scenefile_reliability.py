"""Scene files that are wrong in every way: each is a SceneFileError naming the key.

``validate`` (``scenefile.load``) must refuse everything ``run`` refuses, with
the same message, before anything of the scene's size is allocated.
"""

import os
import re
import threading

import numpy as np
import pytest

from fastparticles import batch, cli, scenefile
from fastparticles import methods as integrators
from fastparticles.scenefile import SceneFileError

GRID = '[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 1.0\n'


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def refused(path, key):
    """check refuses ``path`` naming ``key``, and so does load, or else the
    build of what it returned, with the same message; returns the message."""
    with pytest.raises(SceneFileError) as info:
        scenefile.check(path)
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert all(line.startswith(f"{path}: ") for line in msg.splitlines()), msg
    assert key in msg, msg
    with pytest.raises(SceneFileError) as again:
        scenefile.build(scenefile.load(path))
    assert str(again.value) == msg
    return msg


def cli_stderr(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    return rc, capsys.readouterr().err


# -- item 11: bad values are SceneFileErrors, never KeyError/TypeError/RecursionError --
@pytest.mark.parametrize("pin", ['"corner"', "3", "[-1]", "[1.5]", "true", "[[0]]", "{a = 1}",
                                 '"corners"', "[2]"])
def test_every_bad_pin_names_the_key(tmp_path, pin):
    path = write(tmp_path, GRID + f"pin = {pin}\n")
    refused(path, "particles#1.pin")


@pytest.mark.parametrize("pin", ['"corner"', "3", "[-1]", "[1.5]", "true"])
def test_bad_pin_on_a_cloth_block_names_the_key(tmp_path, pin):
    path = write(tmp_path, '[[particles]]\nkind = "cloth"\nshape = [3, 3]\nspacing = 0.1\n'
                           f"pin = {pin}\n")
    refused(path, "particles#1.pin")


@pytest.mark.parametrize("text, key", [
    ('[[particles]]\nkind = [1]\n', "particles#1.kind"),
    ('[[particles]]\nkind = {a = 1}\n', "particles#1.kind"),
    ('[[particles]]\nkind = "file"\npath = "a.npz"\nframe = "last"\n', "particles#1.frame"),
    ('[[particles]]\nkind = "file"\npath = 3\n', "particles#1.path"),
    ("[run]\nt_end = 1e300\ndt = 1e-300\n", "run.t_end"),
    (f"[run]\nsteps = {2 ** 60}\n", "run.steps"),
])
def test_other_bad_values_name_the_key(tmp_path, text, key):
    np.savez(tmp_path / "a.npz", x=np.zeros((2, 3)))
    refused(write(tmp_path, text), key)


def test_too_many_steps_from_overrides_is_a_value_error():
    settings = scenefile.RunSettings(t_end=1e300, dt=1e-300)
    with pytest.raises(ValueError, match="t_end / dt"):
        settings.n_steps()
    with pytest.raises(ValueError, match="steps: 1180591620717411303424 is more than"):
        scenefile.RunSettings(steps=2 ** 70).n_steps()
    assert scenefile.RunSettings(t_end=3.0, dt=0.25).n_steps() == 12


def test_one_step_cap_for_the_whole_run_in_validate_and_run(tmp_path, capsys):
    # 1e12 steps: validate said ok and run refused saying 1e10 (one record interval).
    cap = integrators.MAX_STEPS
    path = write(tmp_path, "[run]\ndt = 1e-12\nt_end = 1.0\n" + GRID)
    msg = refused(path, "run.dt/run.t_end: t_end / dt = 1 s / 1e-12 s = 1e+12 steps, more "
                        f"than the {cap} a run may take (fastparticles.methods.MAX_STEPS)")
    assert "max_steps" not in msg
    rc_v, err_v = cli_stderr(capsys, "validate", path)
    rc_r, err_r = cli_stderr(capsys, "run", path)
    rc_e, err_e = cli_stderr(capsys, "run", path, "--record-every", "100000000")
    assert rc_v == rc_r == rc_e == 2
    assert err_v == err_r == err_e == msg + "\n"
    refused(write(tmp_path, f"[run]\nsteps = {cap + 1}\n" + GRID),
            f"run.steps: {cap + 1} is more than the {cap} steps a run may take")
    # at the cap: accepted (t_end / dt rounds to it)
    at = write(tmp_path, f"[run]\ndt = 0.5\nt_end = {cap / 2}\n" + GRID, "at.toml")
    assert scenefile.load(at).run.n_steps() == cap


@pytest.mark.parametrize("over, where", [
    (dict(dt=1e-10), "--dt: t_end / dt = 2.5 s / 1e-10 s = 2.5e+10 steps"),
    (dict(t_end=5e6), "--t-end: t_end / dt = 5e+06 s / 0.004 s = 1.25e+09 steps"),
    (dict(dt=1e-9, t_end=3.0), "--dt and --t-end: t_end / dt = 3 s / 1e-09 s = 3e+09 steps"),
    (dict(steps=integrators.MAX_STEPS + 7), f"--steps: {integrators.MAX_STEPS + 7} is more"),
])
def test_overrides_are_checked_by_the_same_rule(over, where):
    from fastparticles import runner
    settings = scenefile.RunSettings(dt=0.004, t_end=2.5)
    with pytest.raises(ValueError) as info:
        runner.with_overrides(settings, **over)
    assert str(info.value).startswith(where), info.value
    assert "max_steps" not in str(info.value)
    assert runner.with_overrides(settings, dt=0.002).n_steps() == 1250


def test_batch_refuses_overrides_with_too_many_steps_before_running(tmp_path):
    path = write(tmp_path, "[run]\ndt = 0.004\nt_end = 2.5\n" + GRID)
    jobs, done = batch.plan([str(path)], str(tmp_path / "out"), overrides=dict(dt=1e-11))
    assert jobs == [] and [r["status"] for r in done] == ["invalid"]
    assert done[0]["detail"].startswith("--dt: t_end / dt = 2.5 s / 1e-11 s = 2.5e+11 steps")


@pytest.mark.parametrize("nest", [
    lambda d: "a = " + "[" * d + "]" * d,
    lambda d: "a = " + "{b = " * d + "1" + "}" * d,
    lambda d: GRID + "pin = " + "[" * d + "0" + "]" * d,
])
def test_deeply_nested_toml(tmp_path, nest):
    refused(write(tmp_path, nest(1000) + "\n"), "nested")


def test_bad_values_are_quoted_short(tmp_path):
    path = write(tmp_path, GRID + "pin = " + "[" * 200 + "0" + "]" * 200 + "\n")
    msg = refused(path, "particles#1.pin")
    assert len(msg) < 400


def test_scene_file_too_large(tmp_path, monkeypatch):
    monkeypatch.setattr(scenefile, "MAX_FILE_BYTES", 64)
    path = write(tmp_path, GRID + "# " + "x" * 100 + "\n")
    with pytest.raises(SceneFileError, match="larger than"):
        scenefile.load(path)


# -- the scene file itself: only a regular file is read ------------------------------
@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_scene_file_that_is_a_fifo_is_refused_without_blocking(tmp_path):
    path, out = tmp_path / "scene.fifo", []
    os.mkfifo(path)

    def go():
        try:
            scenefile.load(path)
        except SceneFileError as e:
            out.append(str(e))

    t = threading.Thread(target=go, daemon=True)
    t.start()
    t.join(20)
    if t.is_alive():  # let the blocked reader go (a writer opens and closes the FIFO)
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
    assert out and out[0].startswith(f"{path}: not a regular file"), out


@pytest.mark.parametrize("special, what", [("/dev/zero", "device"), ("/dev/null", "device")])
def test_a_device_is_refused_before_reading_it(special, what, monkeypatch):
    if not os.path.exists(special):
        pytest.skip(f"no {special} here")
    read = []
    monkeypatch.setattr(os, "read", lambda fd, n: read.append(n) or b"")
    with pytest.raises(SceneFileError, match=f"^{special}: not a regular file .*{what}"):
        scenefile.load(special)
    assert read == []  # refused from fstat, nothing read


def test_a_directory_is_refused_naming_the_path(tmp_path):
    with pytest.raises(SceneFileError, match=f"^{tmp_path}: not a regular file \\(a directory"):
        scenefile.load(tmp_path)


def test_a_scene_file_is_read_up_to_the_limit_only(tmp_path, monkeypatch):
    # A file that grows past the limit after its size was taken: at most limit + 1 read.
    monkeypatch.setattr(scenefile, "MAX_FILE_BYTES", 64)
    path = write(tmp_path, GRID + "# " + "x" * 1000 + "\n")
    real_fstat, real_read, asked = os.fstat, os.read, []
    monkeypatch.setattr(os, "fstat", lambda fd: os.stat_result(  # st_size says 10 bytes
        tuple(real_fstat(fd))[:6] + (10,) + tuple(real_fstat(fd))[7:]))
    monkeypatch.setattr(os, "read", lambda fd, n: asked.append(n) or real_read(fd, n))
    with pytest.raises(SceneFileError, match="larger than"):
        scenefile.load(path)
    assert sum(asked) <= 65


# -- referenced files ---------------------------------------------------------------
def file_scene(tmp_path, data="start.npz", more="", dtype="float64"):
    return write(tmp_path, f'[scene]\ndtype = "{dtype}"\n[[particles]]\nkind = "file"\n'
                           f'path = "{data}"\n{more}')


def test_npy_positions_are_read(tmp_path):
    x = np.random.default_rng(5).random((4, 3)) + 2.0
    np.save(tmp_path / "x.npy", x)
    scene, _ = scenefile.build(scenefile.load(file_scene(tmp_path, "x.npy", "mass = 0.25\n")))
    np.testing.assert_array_equal(scene.x, x)
    np.testing.assert_array_equal(scene.mass, np.full(4, 0.25))
    # frames in an .npy: only the chosen one
    np.save(tmp_path / "f.npy", np.stack([x, 2 * x, 3 * x]))
    scene, _ = scenefile.build(scenefile.load(file_scene(tmp_path, "f.npy", "frame = -2\n")))
    np.testing.assert_array_equal(scene.x, 2 * x)


def test_fortran_order_and_int_arrays(tmp_path):
    x = np.asfortranarray(np.arange(24, dtype=np.int32).reshape(2, 4, 3))
    np.savez(tmp_path / "start.npz", x=x, v=np.ones((4, 3), ">f4"), mass=np.int64(3))
    scene, _ = scenefile.build(scenefile.load(file_scene(tmp_path, more="frame = 1\n")))
    np.testing.assert_array_equal(scene.x, x[1].astype(float))
    np.testing.assert_array_equal(scene.v, np.ones((4, 3)))
    np.testing.assert_array_equal(scene.mass, np.full(4, 3.0))


def _nan_x():
    x = np.ones((3, 3))
    x[1, 2] = np.nan
    return x


@pytest.mark.parametrize("arrays, dtype, expect", [
    (dict(x=_nan_x()), "float64", r"'x' in 'start\.npz': must be finite .* \(1, 2\)"),
    (dict(x=np.full((3, 3), 1e39)), "float32", r"'x' in 'start\.npz': must be finite in float32"),
    (dict(x=np.ones((3, 3)), v=np.full((3, 3), np.inf)), "float64", r"'v' in 'start\.npz'"),
    (dict(x=np.ones((3, 3)), mass=np.array([1.0, 0.0, 1.0])), "float64",
     r"'mass' in 'start\.npz': must be > 0"),
    (dict(x=np.ones((3, 3)), mass=np.array([1.0, -2.0, 1.0])), "float64", r"must be > 0"),
    (dict(x=np.ones((3, 3)), mass=np.array([1.0, np.nan, 1.0])), "float64", r"must be finite"),
    (dict(x=np.ones((3, 3)), mass=np.array([1.0, 1e-40, 1.0])), "float32",
     r"1/mass must be finite in float32; item 1"),
    (dict(x=np.ones((3, 3)), mass=np.array([1.0, 1e-310, 1.0])), "float64",
     r"1/mass must be finite in float64"),
    (dict(x=np.ones((3, 3)), mass=np.ones(4)), "float64", r"'mass' .* has shape \(4,\)"),
    (dict(x=np.ones((3, 3)), v=np.ones((2, 3))), "float64", r"'v' .* has shape \(2, 3\)"),
    (dict(x=np.ones((3, 2))), "float64", r"'x' .* has shape \(3, 2\)"),
    (dict(x=np.ones((3, 3), complex)), "float64", r"'x' holds complex128"),
    (dict(y=np.ones((3, 3))), "float64", r"has no array 'x'"),
    (dict(x=np.ones((0, 3, 3))), "float64", r"has no frames"),
])
def test_bad_contents_of_a_referenced_file(tmp_path, arrays, dtype, expect):
    np.savez(tmp_path / "start.npz", **arrays)
    msg = refused(file_scene(tmp_path, dtype=dtype), "particles#1.path")
    assert re.search(expect, msg), msg


@pytest.mark.parametrize("save", ["npz", "npy"])
def test_pickles_are_never_loaded(tmp_path, save):
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    x = np.empty(1, object)
    x[0] = Evil()
    if save == "npz":
        np.savez(tmp_path / "start.npz", x=x)
    else:
        np.save(tmp_path / "start.npz", x)  # a .npy behind an .npz name: read by its bytes
        os.replace(tmp_path / "start.npz.npy", tmp_path / "start.npz")
    msg = refused(file_scene(tmp_path), "particles#1.path")
    assert "object" in msg and not marker.exists()


@pytest.mark.parametrize("chunk", [8, 40, 1 << 20])
@pytest.mark.parametrize("frame", [0, 3, -1, -5])
def test_fortran_ordered_frames_read_in_chunks_are_exact(tmp_path, monkeypatch, chunk, frame):
    monkeypatch.setattr(scenefile.files, "_CHUNK", chunk)
    x = np.asfortranarray(np.random.default_rng(7).random((7, 5, 3)))
    np.savez(tmp_path / "start.npz", x=x, v=np.asfortranarray(-x))
    np.save(tmp_path / "x.npy", x)
    for data in ("start.npz", "x.npy"):
        spec = scenefile.load(file_scene(tmp_path, data, f"frame = {frame}\n"))
        np.testing.assert_array_equal(spec.particles[0]["arrays"]["x"], x[frame])
    spec = scenefile.load(file_scene(tmp_path, "start.npz", f"frame = {frame}\n"))
    np.testing.assert_array_equal(spec.particles[0]["arrays"]["v"], -x[frame])


def test_a_fortran_ordered_frame_is_read_within_the_memory_counted(tmp_path, monkeypatch):
    # The memory check counts one frame; reading the whole array bypassed it.
    import tracemalloc

    monkeypatch.setattr(scenefile.files, "_CHUNK", 2 ** 16)
    x = np.asfortranarray(np.ones((400, 1000, 3)))  # 9.6 MB; a frame is 24 kB
    np.save(tmp_path / "x.npy", x)
    path = file_scene(tmp_path, "x.npy", "frame = 123\n")
    tracemalloc.start()
    try:
        spec = scenefile.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(spec.particles[0]["arrays"]["x"], x[123])
    assert peak < x.nbytes / 4, peak


@pytest.mark.parametrize("make, expect", [
    (lambda p: p.write_text("x = 1\n"), "neither an .npz nor an .npy"),
    (lambda p: p.mkdir(), "not a regular file"),
    (lambda p: p.write_bytes(b"PK\x03\x04 not really a zip"), "cannot read"),
    (lambda p: (np.save(p.with_suffix(".npy"), np.ones((100, 3))),
                p.write_bytes(p.with_suffix(".npy").read_bytes()[:-40])), "cut short"),
])
def test_unreadable_referenced_files(tmp_path, make, expect):
    make(tmp_path / "start.npz")
    assert expect in refused(file_scene(tmp_path), "particles#1.path")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "start.npz")
    path, out = file_scene(tmp_path), []

    def go():
        try:
            scenefile.load(path)
        except SceneFileError as e:
            out.append(str(e))

    t = threading.Thread(target=go, daemon=True)
    t.start()
    t.join(60)
    assert out and "not a regular file" in out[0]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_referenced_file_swapped_for_a_fifo_after_its_check_is_refused(tmp_path, monkeypatch):
    np.savez(tmp_path / "start.npz", x=np.ones((3, 3)))
    path, out, data = file_scene(tmp_path), [], tmp_path / "start.npz"
    init = scenefile.files.Arrays.__init__

    def swapped(self, p):  # checked and opened once, then a FIFO in its place
        init(self, p)
        os.replace(data, tmp_path / "moved.npz")
        os.mkfifo(data)

    monkeypatch.setattr(scenefile.files.Arrays, "__init__", swapped)

    def go():
        try:
            scenefile.load(path)
        except SceneFileError as e:
            out.append(str(e))

    t = threading.Thread(target=go, daemon=True)
    t.start()
    t.join(20)
    if t.is_alive():
        os.close(os.open(data, os.O_WRONLY | os.O_NONBLOCK))
    assert out and "is not a regular file" in out[0], out


# -- item 12: sizes and memory before anything is allocated ------------------------
@pytest.mark.parametrize("block, key, n", [
    ('kind = "box"\ncount = 1000000000000\nlow = [0, 0, 0]\nhigh = [1, 1, 1]\n', "count",
     10 ** 12),
    ('kind = "grid"\nshape = [4294967296, 4294967296, 1]\nspacing = 1.0\n', "shape", 2 ** 64),
    ('kind = "grid"\nshape = [4294967296, 4294967296, 4294967296]\nspacing = 1.0\n', "shape",
     2 ** 96),
    ('kind = "cloth"\nshape = [4294967296, 4294967296]\nspacing = 1.0\n', "shape", 2 ** 64),
])
def test_huge_scenes_are_refused_before_allocating(tmp_path, block, key, n):
    msg = refused(write(tmp_path, f"[[particles]]\n{block}"), f"particles#1.{key}")
    assert "memory" in msg and f"{n} particles" in msg


def test_huge_referenced_file_is_refused_from_its_header(tmp_path, monkeypatch):
    np.save(tmp_path / "x.npy", np.zeros((2000, 3)))
    path = file_scene(tmp_path, "x.npy")
    monkeypatch.setattr(scenefile, "memory_limit", lambda: 2000 * 100)

    def never(*args):
        raise AssertionError("the data was read before the size was checked")

    monkeypatch.setattr(scenefile.files.Arrays, "read", never)
    assert "2000 particles" in refused(path, "particles#1.path")


def test_the_memory_limit_is_what_decides(tmp_path, monkeypatch):
    # 1000 particles fit 10 MiB, 100000 do not (the estimate is a few hundred bytes each)
    monkeypatch.setattr(scenefile, "memory_limit", lambda: 10 * 2 ** 20)
    small = '[[particles]]\nkind = "grid"\nshape = [10, 10, 10]\nspacing = 1.0\n'
    assert sum(b["size"] for b in scenefile.load(write(tmp_path, small)).particles) == 1000
    big = small.replace("[10, 10, 10]", "[100, 100, 10]")
    refused(write(tmp_path, big), "particles#1.shape")
    assert scenefile.memory_needed(100_000) > 10 * 2 ** 20 > scenefile.memory_needed(1000)
    # springs count too: a cloth needs more than a grid of as many particles
    assert scenefile.memory_needed(100, 400) > scenefile.memory_needed(100)


@pytest.mark.skipif(not hasattr(os, "sysconf"), reason="no sysconf here")
def test_memory_limit_is_the_physical_memory():
    want = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert scenefile.memory_limit() == want


# -- item 12: what run (the Scene API) refuses, validate refuses, with the same message --
F32 = '[scene]\ndtype = "float32"\n'
CLOTH = '[[particles]]\nkind = "cloth"\nshape = [3, 3]\nspacing = 0.1\n'
BOX = '[[particles]]\nkind = "box"\ncount = 5\nlow = [0, 0, 0]\nhigh = [1, 1, 1]\n'
RUN_REFUSES = [
    (F32 + GRID.replace("1.0", "1e39"), "particles#1.spacing"),
    (F32 + GRID.replace("spacing = 1.0", "spacing = 1e37\norigin = [3.4e38, 0, 0]"),
     "particles#1.spacing"),
    (F32 + GRID.replace("spacing = 1.0", "spacing = 1.0\norigin = [1e39, 0, 0]"),
     "particles#1.origin"),
    (F32 + GRID.replace("[2, 1, 1]", "[101, 1, 1]").replace("1.0", "4e36"), "particles#1.spacing"),
    (F32 + BOX.replace("high = [1, 1, 1]", "high = [1, 1, 1e39]"), "particles#1.high"),
    (BOX.replace("low = [0, 0, 0]", "low = [-1e308, 0, 0]").replace("high = [1,", "high = [1e308,"),
     "particles#1.high"),
    (GRID.replace("[2, 1, 1]", "[3, 1, 1]").replace("1.0", "1e308"), "particles#1.spacing"),
    (F32 + GRID + "velocity = [0, 0, 1e39]\n", "particles#1.velocity"),
    (F32 + BOX + "velocity = [0, 0, 3e38]\nvelocity_jitter = 1e38\n",
     "particles#1.velocity_jitter"),
    (F32 + GRID + "mass = 1e-40\n", "particles#1.mass"),
    (F32 + GRID + "mass = 1e-50\n", "particles#1.mass"),
    (F32 + GRID + "mass = 1e39\n", "particles#1.mass"),
    (GRID + "mass = 1e-310\n", "particles#1.mass"),
    (F32 + CLOTH + "ks = 1e39\n", "particles#1.ks"),
    (F32 + CLOTH + "shear_kd = 1e39\n", "particles#1.shear_kd"),
    (F32 + GRID + "[[springs]]\npairs = [[0, 1]]\nrest = 1e39\n", "springs#1.rest"),
    (F32 + GRID + "[[springs]]\npairs = [[0, 1]]\nks = 1e39\n", "springs#1.ks"),
    (F32 + "[gravity]\ng = [0, 0, -1e39]\n", "gravity.g"),
    (F32 + "[drag]\nk = 1e39\n", "drag.k"),
    (F32 + "[[planes]]\npoint = [0, 0, 1e39]\nnormal = [0, 0, 1]\n", "planes#1.point"),
    (F32 + "[[planes]]\nnormal = [0, 0, 1]\nfriction = 1e39\n", "planes#1.friction"),
]


@pytest.mark.parametrize("text, key", RUN_REFUSES)
def test_validate_refuses_what_run_refuses(tmp_path, capsys, text, key):
    path = write(tmp_path, text)
    msg = refused(path, key)
    rc_v, err_v = cli_stderr(capsys, "validate", path)
    rc_r, err_r = cli_stderr(capsys, "run", path, "--steps", "3")
    assert rc_v == rc_r == 2
    assert err_v == err_r == msg + "\n"


@pytest.mark.parametrize("text, key", RUN_REFUSES)
def test_the_scene_api_decides_and_build_names_the_key(tmp_path, text, key):
    # The dtype checks are the Scene API's own (not written again for files):
    # what load passes, build refuses, naming the key that set the value.
    try:
        spec = scenefile.load(write(tmp_path, text))
    except SceneFileError as e:  # refused before building (float64 overflow of high - low)
        assert key in str(e) and "cannot build" not in str(e)
        return
    with pytest.raises(SceneFileError) as info:
        scenefile.build(spec)
    assert f": {key}: cannot build: " in str(info.value), str(info.value)


def test_values_just_inside_float32_build(tmp_path):
    text = (F32 + GRID.replace("[2, 1, 1]", "[101, 1, 1]").replace("1.0", "3e36")
            + "mass = 1e-37\nvelocity = [0, 0, 3e38]\n")
    scene, _ = scenefile.build(scenefile.check(write(tmp_path, text)))
    assert scene.dtype == np.float32 and np.isfinite(scene.x).all()
    assert scene.x[-1, 0] == np.float32(3e38)


@pytest.mark.parametrize("pin", ['"corner"', "[1.5]"])
def test_validate_and_run_give_the_same_message(tmp_path, capsys, pin):
    path = write(tmp_path, GRID + f"pin = {pin}\n")
    rc_v, err_v = cli_stderr(capsys, "validate", path)
    rc_r, err_r = cli_stderr(capsys, "run", path)
    assert rc_v == rc_r == 2 and err_v == err_r and "particles#1.pin" in err_v


# -- a batch of one bad and one good file fails the bad one only ----------------------
def test_batch_with_a_bad_pin_fails_only_that_scene(tmp_path):
    good = write(tmp_path, "[run]\ndt = 0.01\nsteps = 4\n[gravity]\ng = [0.0, 0.0, -2.0]\n"
                 + GRID + "pin = [1]\n", "good.toml")
    bad = write(tmp_path, GRID + 'pin = "corner"\n', "bad.toml")
    results, failed = batch.batch([str(bad), str(good)], str(tmp_path / "out"), workers=1)
    assert failed == 1
    assert [r["status"] for r in results] == ["invalid", "ok"]
    assert "particles#1.pin" in results[0]["detail"]
    with np.load(tmp_path / "out" / "good.npz") as d:
        # particle 1 is pinned; particle 0 falls: symplectic Euler under constant g
        # gives z_n = g dt^2 n (n + 1) / 2
        n, dt = 4, 0.01
        np.testing.assert_allclose(d["x"][-1], [[0.0, 0.0, -2.0 * dt ** 2 * n * (n + 1) / 2],
                                                [1.0, 0.0, 0.0]], rtol=1e-12, atol=1e-15)


# -- every key, every kind of bad value: a SceneFileError naming it, or a scene ------
VALUES = ['"x"', '""', "0", "-1", "1.5", "true", "[]", "[1]", "[[1]]", "[-1, 2]", "{a = 1}",
          "1e308", "-1e308", "nan", "inf", "1e-320", f"{2 ** 63 - 1}", "[1e39, 0, 0]",
          "[0, 0, nan]", "[1, 2, 3]", "[2, 2]", "[0, 1e308, 0]", '"corners"']
BASES = {
    "box": BOX, "grid": GRID, "cloth": CLOTH,
    "file": '[[particles]]\nkind = "file"\npath = "start.npz"\n',
    "springs": GRID + "[[springs]]\npairs = [[0, 1]]\n",
    "planes": "[[planes]]\nnormal = [0, 0, 1]\n",
    "run": "[run]\n", "gravity": "[gravity]\ng = [0, 0, -1]\n", "drag": "[drag]\nk = 0.5\n",
    "scene": "[scene]\n",
}
KEYS = [(base, key) for base, keys in {
    "box": scenefile.COMMON.keys() | scenefile.KINDS["box"].schema.keys(),
    "grid": scenefile.COMMON.keys() | scenefile.KINDS["grid"].schema.keys(),
    "cloth": scenefile.COMMON.keys() | scenefile.KINDS["cloth"].schema.keys(),
    "file": scenefile.COMMON.keys() | scenefile.KINDS["file"].schema.keys(),
    "springs": scenefile.BLOCKS["springs"].keys(), "planes": scenefile.BLOCKS["planes"].keys(),
    "run": scenefile.SECTIONS["run"].keys(), "gravity": ["g"], "drag": ["k"],
    "scene": ["dtype"],
}.items() for key in sorted(keys)]


def _with(text, key, value):
    lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key} =")]
    return "\n".join(lines) + f"\n{key} = {value}\n"


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("base, key", KEYS)
def test_every_key_with_every_bad_value(tmp_path, base, key, dtype):
    np.savez(tmp_path / "start.npz", x=np.ones((4, 3)), mass=np.full(4, 2.0))
    for value in VALUES:
        text = f'[scene]\ndtype = "{dtype}"\n' + _with(BASES[base], key, value)
        if base == "scene":
            text = _with("[scene]\n", key, value)
        path = write(tmp_path, text)
        try:
            spec = scenefile.check(path)
        except SceneFileError as e:
            assert str(e).startswith(f"{path}: "), str(e)
            continue
        scene, _ = scenefile.build(spec)
        assert np.isfinite(scene.x).all() and np.isfinite(scene.inv_mass).all()
