"""Checkpoints are untrusted input: loading never imports or calls code named
in the file, reads only the known members (sizes checked first), and every
malformed file is a ValueError naming the file and the field."""

import io
import os
import struct
import sys
import threading
import uuid
import zipfile
from pathlib import Path

import numba
import numpy as np
import pytest

import fastparticles as fp


@numba.njit
def gust(x, v, t):
    return (0.0, 0.3 * x[0], -0.1)


@numba.njit
def lull(x, v, t):
    return (0.1, 0.0, 0.0)


def base_scene(dtype=np.float64, run=True):
    """Every kind of member non-empty, values away from the defaults, and a
    controller step size chosen by an adaptive run (``run``)."""
    rng = np.random.default_rng(11)
    s = fp.Scene(dtype=dtype)
    s.add_particles(rng.uniform(0.2, 1.0, (6, 3)), v=rng.normal(scale=0.2, size=(6, 3)),
                    mass=rng.uniform(0.5, 2.0, 6))
    s.add(fp.Gravity((0.0, 0.0, -3.5)))
    s.add(fp.Drag(0.07))
    s.add(fp.Springs([[0, 1], [1, 2]], ks=40.0, kd=0.3))
    s.add(fp.Springs([[3, 4], [4, 5], [3, 5]], ks=25.0, kd=0.1, rest=0.4))
    s.add(fp.Plane(point=(0, 0, 0.1), normal=(0, 0.3, 1), restitution=0.8, friction=0.4))
    s.pin([2])
    if run:
        s.run(0.02, dt=5e-3, method="rk45", rtol=1e-5, atol=1e-8)
    return s


def members(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def write(path, data):
    np.savez(path, **data)
    return path


def assert_names(excinfo, path, field):
    msg = str(excinfo.value)
    assert str(path) in msg, msg
    assert f"'{field}'" in msg, msg


@pytest.fixture
def good(tmp_path):
    return base_scene().save(tmp_path / "good.npz")


# -- item 13: never import or call what the file names ---------------------------

def test_load_never_imports_a_module_named_in_the_file(tmp_path, monkeypatch):
    name = "fp_ck_trap_" + uuid.uuid4().hex[:8]
    marker = tmp_path / "imported.txt"
    (tmp_path / f"{name}.py").write_text(
        f"with open({str(marker)!r}, 'w') as fh:\n"
        "    fh.write('ran')\n"
        "import numba\n"
        "@numba.njit\n"
        "def boom(x, v, t):\n"
        "    return (0.0, 0.0, 1.0)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 1.0]])
    s.add(fp.ForceField(gust))
    data = members(s.save(tmp_path / "src.npz"))
    data["fields"] = np.array([f"{name}:boom"])
    evil = write(tmp_path / "evil.npz", data)
    with pytest.raises(ValueError) as e:
        fp.Scene.load(evil)
    assert_names(e, evil, "fields")
    assert f"{name}:boom" in str(e.value) and "fields=" in str(e.value)
    assert name not in sys.modules
    assert not marker.exists()
    # The trap is real: importing the module does run its top-level code.
    __import__(name)
    try:
        assert marker.exists()
    finally:
        sys.modules.pop(name, None)


def test_field_not_given_is_a_clear_error(tmp_path):
    s = base_scene()
    s.add(fp.ForceField(gust))
    path = s.save(tmp_path / "f.npz")
    with pytest.raises(ValueError) as e:
        fp.Scene.load(path)
    assert_names(e, path, "fields")
    assert "gust" in str(e.value) and "fields={0:" in str(e.value)


@pytest.mark.parametrize("how", ["index", "name", "list"])
def test_fields_handed_back(how, tmp_path):
    a = base_scene()
    a.add(fp.ForceField(lull))
    a.add(fp.ForceField(gust))
    path = a.save(tmp_path / "f.npz")
    ref = {fn: f"{fn.__module__}:{fn.__qualname__}" for fn in (gust, lull)}
    given = {"index": {1: gust, 0: lull}, "name": {ref[gust]: gust, ref[lull]: lull},
             "list": [gust, lull]}[how]
    b = fp.Scene.load(path, fields=given)
    assert [f.fn for f in b.forces if isinstance(f, fp.ForceField)] == [lull, gust]
    a.step(2e-3, n=4, method="rk4")
    b.step(2e-3, n=4, method="rk4")
    assert a.x.tobytes() == b.x.tobytes() and a.v.tobytes() == b.v.tobytes()


def test_a_single_function_can_be_handed_back(tmp_path):
    a = base_scene()
    a.add(fp.ForceField(gust))
    path = a.save(tmp_path / "f.npz")
    fields = [f for f in fp.Scene.load(path, fields=gust).forces if isinstance(f, fp.ForceField)]
    assert fields[0].fn is gust
    with pytest.raises(ValueError) as e:
        fp.Scene.load(path, fields=[lull])  # an allow-list without gust
    assert_names(e, path, "fields")


def test_fields_keys_that_name_nothing_are_errors(tmp_path):
    a = base_scene()
    a.add(fp.ForceField(gust))
    path = a.save(tmp_path / "f.npz")
    with pytest.raises(ValueError, match="key 3"):
        fp.Scene.load(path, fields={0: gust, 3: lull})
    with pytest.raises(ValueError, match="no force field"):
        fp.Scene.load(path, fields={0: gust, "elsewhere:wind": lull})
    with pytest.raises(TypeError, match="njit"):
        fp.Scene.load(path, fields={0: lambda x, v, t: (0.0, 0.0, 0.0)})
    with pytest.raises(TypeError, match="fields"):
        fp.Scene.load(path, fields="gust")


def test_two_given_functions_of_one_name_are_ambiguous(tmp_path):
    def make(c):
        @numba.njit
        def wind(x, v, t):
            return (c, 0.0, 0.0)
        return wind

    w1, w2 = make(0.5), make(-0.5)
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0]])
    s.add(fp.ForceField(w2))
    path = s.save(tmp_path / "w.npz")
    with pytest.raises(ValueError, match="fields=\\{0: fn\\}"):
        fp.Scene.load(path, fields=[w1, w2])
    b = fp.Scene.load(path, fields={0: w2})
    b.step(0.1, method="euler")
    assert b.v[0, 0] == pytest.approx(-0.05)


# -- item 14: read only the known members, sizes first ---------------------------

def test_unknown_members_are_never_read(good, tmp_path, monkeypatch):
    with zipfile.ZipFile(good, "a") as zf:
        zf.writestr("junk.npy", b"\0" * (1 << 20))
    opened = []
    real_open = zipfile.ZipFile.open

    def spy(self, name, *args, **kwargs):
        opened.append(getattr(name, "filename", name))
        return real_open(self, name, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "open", spy)
    b = fp.Scene.load(good)
    assert b.n == 6
    assert "junk.npy" not in opened and "xs.npy" in opened


def _replace_member(path, name, payload, out):
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            body = payload if info.filename == name else src.read(info)
            dst.writestr(info.filename, body)
    return out


def _npy_header(shape, descr="<f8"):
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def test_header_checked_against_the_other_members_before_reading(good, tmp_path):
    # xs claims 10**7 particles (240 MB); mass, v, ... say 6.
    bomb = _replace_member(good, "xs.npy", _npy_header((3, 10**7)) + b"\0" * 64,
                           tmp_path / "bomb.npz")
    with pytest.raises(ValueError) as e:
        fp.Scene.load(bomb)
    assert_names(e, bomb, "xs")
    # Consistent shapes, but the member holds more bytes than its header says.
    n = fp.Scene.load(good).n
    extra = _replace_member(good, "mass.npy", _npy_header((n,)) + b"\0" * (8 * n + 4096),
                            tmp_path / "extra.npz")
    with pytest.raises(ValueError) as e:
        fp.Scene.load(extra)
    assert_names(e, extra, "mass")


def test_pickled_member_refused_without_unpickling(good, tmp_path, monkeypatch):
    data = members(good)
    data["drag"] = np.array([0.07, object()], dtype=object)
    path = tmp_path / "obj.npz"
    np.savez(path, **data)  # writes the object array as a pickle
    import pickle

    def no(*args, **kwargs):
        raise AssertionError("unpickled a checkpoint member")

    monkeypatch.setattr(pickle, "load", no)
    monkeypatch.setattr(pickle, "loads", no)
    with pytest.raises(ValueError) as e:
        fp.Scene.load(path)
    assert_names(e, path, "drag")


def test_unsupported_compression_flag_is_a_value_error(good, tmp_path):
    raw = bytearray(Path(good).read_bytes())
    at = raw.index(b"PK\x01\x02")  # first central directory entry
    raw[at + 10: at + 12] = struct.pack("<H", 99)  # compression method 99
    bad = tmp_path / "method.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError) as e:
        fp.Scene.load(bad)
    assert str(bad) in str(e.value)


MALFORMED = [
    ("version", lambda d: d.update(version=np.array("x"))),
    ("version", lambda d: d.update(version=np.array(0))),
    ("dtype", lambda d: d.update(dtype=np.array("int8"))),
    ("xs", lambda d: d["xs"].__setitem__((1, 2), np.nan)),
    ("xs", lambda d: d.update(xs=d["xs"].astype(np.float32))),
    ("vs", lambda d: d["vs"].__setitem__((0, 1), np.inf)),
    ("vs", lambda d: d.update(vs=d["vs"][:, :4])),
    ("mass", lambda d: d["mass"].__setitem__(3, 0.0)),
    ("mass", lambda d: d["mass"].__setitem__(0, -1.5)),
    ("inv_mass", lambda d: d["inv_mass"].__setitem__(1, 0.25)),
    ("inv_mass", lambda d: d["inv_mass"].__setitem__(2, 1.0)),  # pinned: must be 0
    ("pinned", lambda d: d.update(pinned=np.zeros((2, 3), bool))),
    ("pinned", lambda d: d.update(pinned=d["pinned"].astype(np.int64))),
    ("gravity", lambda d: d["gravity"].__setitem__((0, 1), np.nan)),
    ("gravity", lambda d: d.update(gravity=np.zeros((1, 2)))),
    ("drag", lambda d: d.update(drag=np.array([-0.2]))),
    ("spring_sizes", lambda d: d.update(spring_sizes=np.array([-1, 6]))),
    ("spring_sizes", lambda d: d.update(spring_sizes=np.array([2, 2]))),
    ("spring_sizes", lambda d: d.update(spring_sizes=np.array([2.0, 3.0]))),
    ("spring_pairs", lambda d: d["spring_pairs"].__setitem__((4, 1), 6)),
    ("spring_pairs", lambda d: d["spring_pairs"].__setitem__((0, 0), -1)),
    ("spring_pairs", lambda d: d["spring_pairs"].__setitem__((1, 0), 2)),  # self-spring
    ("spring_ks", lambda d: d["spring_ks"].__setitem__(2, -40.0)),
    ("spring_kd", lambda d: d["spring_kd"].__setitem__(0, np.nan)),
    ("spring_rest", lambda d: d["spring_rest"].__setitem__(3, -0.4)),
    ("spring_rest", lambda d: d.update(spring_rest=d["spring_rest"][:4])),
    ("plane_point", lambda d: d["plane_point"].__setitem__((0, 2), np.inf)),
    ("plane_normal", lambda d: d.update(plane_normal=np.zeros((1, 3)))),
    ("plane_normal", lambda d: d.update(plane_normal=np.array([[0.0, 0.0, 2.0]]))),
    ("plane_kr", lambda d: d.update(plane_kr=np.array([1.5]))),
    ("plane_mu", lambda d: d.update(plane_mu=np.array([-0.1]))),
    ("fields", lambda d: d.update(fields=np.array([1, 2]))),
    ("t", lambda d: d.update(t=np.array(np.inf))),
    ("t", lambda d: d.update(t=np.array([0.5, 0.6]))),
    ("controller_h", lambda d: d.update(controller_h=np.float64(-1.0))),
    ("controller_h", lambda d: d.update(controller_h=np.float64(np.inf))),
    ("controller_h", lambda d: d.update(controller_h=np.float64(0.0))),
    ("spring_ks", lambda d: d.pop("spring_ks")),
]


@pytest.mark.parametrize("field,spoil", MALFORMED,
                         ids=[f"{f}-{i}" for i, (f, _) in enumerate(MALFORMED)])
def test_malformed_value_names_file_and_field(field, spoil, good, tmp_path):
    data = members(good)
    spoil(data)
    path = write(tmp_path / "bad.npz", data)
    with pytest.raises(ValueError) as e:
        fp.Scene.load(path)
    assert_names(e, path, field)


def test_newer_version_says_so(good, tmp_path):
    data = members(good)
    data["version"] = np.array(fp.checkpoint.VERSION + 1)
    path = write(tmp_path / "new.npz", data)
    with pytest.raises(ValueError, match="newer fastparticles") as e:
        fp.Scene.load(path)
    assert_names(e, path, "version")


def test_float32_overflow_of_a_parameter_names_it(tmp_path):
    # Not stepped: the check is the loader's, and stepping would compile the
    # float32 kernels for nothing.
    good = base_scene(np.float32, run=False).save(tmp_path / "f32.npz")
    data = members(good)
    data["spring_ks"][1] = 1e300  # finite in float64, not in the float32 scene
    path = write(tmp_path / "big.npz", data)
    with pytest.raises(ValueError) as e:
        fp.Scene.load(path)
    assert_names(e, path, "spring_ks")


def test_fifo_is_refused_not_waited_on(tmp_path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    got = []
    th = threading.Thread(target=lambda: got.append(_catch(fp.Scene.load, fifo)), daemon=True)
    th.start()
    th.join(60)
    if th.is_alive():  # blocked in open(): release it, then fail
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
        th.join(10)
        pytest.fail("Scene.load blocked on a FIFO")
    assert isinstance(got[0], ValueError) and str(fifo) in str(got[0])


@pytest.mark.parametrize("special, what", [("dir", "a directory"), ("/dev/null", "a FIFO, device")])
def test_a_directory_or_device_is_refused_naming_the_path(tmp_path, special, what):
    path = tmp_path if special == "dir" else Path(special)
    if not path.exists():
        pytest.skip(f"no {special} here")
    with pytest.raises(ValueError) as e:
        fp.Scene.load(path)
    assert str(e.value).startswith(f"{path}: not a regular file ({what}")


def _catch(fn, *args):
    try:
        fn(*args)
    except Exception as exc:
        return exc
    return None


def test_missing_file_stays_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        fp.Scene.load(tmp_path / "absent.npz")


# -- fuzz: flips and truncations give ValueError or a valid scene -----------------

def _valid(scene, ref):
    assert scene.n == ref.n and scene.dtype == ref.dtype
    assert np.all(np.isfinite(scene.x)) and np.all(np.isfinite(scene.v))
    assert np.all(scene.mass > 0)
    expect = np.where(np.isin(np.arange(scene.n), scene.pinned), 0, 1 / scene.mass)
    np.testing.assert_array_equal(scene.inv_mass, expect.astype(scene.dtype))
    try:  # a usable scene: it steps, or refuses a blow-up the documented way
        scene.step(1e-3, n=2, method="symplectic_euler")
    except fp.InstabilityError:
        pass  # e.g. a spoilt x of 1e300: finite, valid, and overflowing
    assert np.all(np.isfinite(scene.x)) and np.all(np.isfinite(scene.v))


def test_byte_flips_and_truncations_fuzz(good, tmp_path):
    ref = fp.Scene.load(good)
    raw = Path(good).read_bytes()
    rng = np.random.default_rng(2024)
    path = tmp_path / "fuzz.npz"
    outcomes = {"error": 0, "loaded": 0}
    cases = []
    for _ in range(300):
        spoilt = bytearray(raw)
        for at in rng.integers(0, len(raw), size=rng.integers(1, 4)):
            spoilt[at] ^= int(rng.integers(1, 256))
        cases.append(bytes(spoilt))
    # Flips concentrated on the zip structure (local headers, central
    # directory), where a random flip rarely lands.
    starts = [i for i in range(len(raw) - 4) if raw[i:i + 2] == b"PK"]
    for _ in range(200):
        spoilt = bytearray(raw)
        at = int(rng.choice(starts)) + int(rng.integers(0, 46))
        spoilt[min(at, len(raw) - 1)] ^= int(rng.integers(1, 256))
        cases.append(bytes(spoilt))
    for cut in rng.integers(0, len(raw), size=60):
        cases.append(raw[:cut])
    for body in cases:
        path.write_bytes(body)
        try:
            scene = fp.Scene.load(path)
        except ValueError as exc:
            msg = str(exc)
            assert str(path) in msg, msg
            assert ("checkpoint field '" in msg or "zip directory" in msg
                    or "not a fastparticles checkpoint" in msg), msg
            outcomes["error"] += 1
        else:
            _valid(scene, ref)
            outcomes["loaded"] += 1
    assert outcomes["error"] > 0 and outcomes["loaded"] > 0, outcomes


def test_spoilt_members_with_valid_crc_fuzz(good, tmp_path):
    # Random bytes written into one member and the archive rebuilt, so the
    # CRC is right and the .npy header and values reach the checks.
    ref = fp.Scene.load(good)
    with zipfile.ZipFile(good) as zf:
        body = {info.filename: zf.read(info) for info in zf.infolist()}
    names = sorted(body)
    rng = np.random.default_rng(77)
    path = tmp_path / "spoilt.npz"
    loaded = errors = 0
    for _ in range(300):
        spoilt = dict(body)
        name = names[int(rng.integers(len(names)))]
        b = bytearray(spoilt[name])
        for at in rng.integers(0, len(b), size=rng.integers(1, 4)):
            b[at] = int(rng.integers(0, 256))
        spoilt[name] = bytes(b)
        with zipfile.ZipFile(path, "w") as zf:
            for member, data in spoilt.items():
                zf.writestr(member, data)
        try:
            scene = fp.Scene.load(path)
        except ValueError as exc:
            msg = str(exc)
            assert str(path) in msg and ("checkpoint field '" in msg
                                         or "not a fastparticles checkpoint" in msg), msg
            errors += 1
        else:
            _valid(scene, ref)
            loaded += 1
    assert errors > 0 and loaded > 0
