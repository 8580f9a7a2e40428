"""Scene.save: the user's path in every error, .npz only, atomic on any
failure (full disk injected), and nothing deleted that save did not create."""

import errno
import os

import numpy as np
import pytest

import fastparticles as fp


def scene(seed=5):
    rng = np.random.default_rng(seed)
    s = fp.Scene()
    s.add_particles(rng.uniform(0, 1, (8, 3)), v=rng.normal(size=(8, 3)), mass=1.7)
    s.add(fp.Gravity((0.0, -2.0, -4.0)))
    s.add(fp.Springs([[0, 1], [2, 3]], ks=30.0, kd=0.2))
    return s


def test_missing_directory_names_the_users_path(tmp_path):
    target = tmp_path / "no" / "such" / "ck.npz"
    with pytest.raises(FileNotFoundError) as e:
        scene().save(target)
    msg = str(e.value)
    assert str(target) in msg and "does not exist" in msg
    assert ".tmp" not in msg
    assert list(tmp_path.iterdir()) == []


def test_directory_that_is_a_file(tmp_path):
    (tmp_path / "plain").write_text("not a directory")
    target = tmp_path / "plain" / "ck.npz"
    with pytest.raises(OSError) as e:
        scene().save(target)
    assert str(target) in str(e.value)
    assert (tmp_path / "plain").read_text() == "not a directory"


@pytest.mark.parametrize("name", ["ck.h5", "ck.npy", "ck.npz.bak", "ck.json"])
def test_other_suffixes_are_refused(name, tmp_path):
    with pytest.raises(ValueError, match=r"\.npz") as e:
        scene().save(tmp_path / name)
    assert name in str(e.value)
    assert list(tmp_path.iterdir()) == []


def test_no_suffix_appends_npz_and_returns_it(tmp_path):
    a = scene()
    got = a.save(tmp_path / "ck")
    assert got == str(tmp_path / "ck.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz"]
    b = fp.Scene.load(got)
    assert a.x.tobytes() == b.x.tobytes()


def test_existing_directory_at_the_path_is_left_alone(tmp_path):
    (tmp_path / "ck.npz").mkdir()
    (tmp_path / "ck.npz" / "keep.txt").write_text("mine")
    with pytest.raises((ValueError, OSError)) as e:
        scene().save(tmp_path / "ck.npz")
    assert str(tmp_path / "ck.npz") in str(e.value)
    assert (tmp_path / "ck.npz" / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz"]


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _partial_then_enospc(fh, **kwargs):
    fh.write(b"PK\x03\x04 half a checkpoint")
    _enospc()


@pytest.mark.parametrize("where", ["savez", "fsync", "replace"])
def test_full_disk_keeps_the_old_checkpoint(where, tmp_path, monkeypatch):
    a = scene()
    path = tmp_path / "ck.npz"
    a.save(path)
    good = path.read_bytes()
    # Someone else's file that looks like a temporary: never touched.
    (tmp_path / ".ck.npz-other.tmp").write_text("theirs")
    a.step(1e-3, n=7, method="euler")
    if where == "savez":
        monkeypatch.setattr(np, "savez", _partial_then_enospc)
    elif where == "fsync":
        monkeypatch.setattr(os, "fsync", _enospc)
    else:
        monkeypatch.setattr(os, "replace", _enospc)
    with pytest.raises(OSError) as e:
        a.save(path)
    assert e.value.errno == errno.ENOSPC
    assert str(path) in str(e.value) and "-other" not in str(e.value)
    monkeypatch.undo()
    assert path.read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == [".ck.npz-other.tmp", "ck.npz"]
    assert (tmp_path / ".ck.npz-other.tmp").read_text() == "theirs"
    b = fp.Scene.load(path)
    assert b.t == 0.0  # the checkpoint from before the failed save


def test_interrupt_mid_write_removes_the_temporary(tmp_path, monkeypatch):
    path = tmp_path / "ck.npz"

    def interrupted(fh, **kwargs):
        fh.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", interrupted)
    with pytest.raises(KeyboardInterrupt):
        scene().save(path)
    assert list(tmp_path.iterdir()) == []


def test_read_only_directory_names_the_path(tmp_path):
    if os.name != "posix" or os.geteuid() == 0:
        pytest.skip("needs a non-root POSIX user for a read-only directory")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(PermissionError) as e:
            scene().save(ro / "ck.npz")
        assert str(ro / "ck.npz") in str(e.value)
    finally:
        ro.chmod(0o700)
    assert list(ro.iterdir()) == []


def test_save_overwrites_its_own_checkpoint(tmp_path):
    a = scene()
    path = a.save(tmp_path / "ck.npz")
    a.step(2e-3, n=9, method="euler")
    a.save(path)
    b = fp.Scene.load(path)
    assert b.t == a.t and b.x.tobytes() == a.x.tobytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz"]


def test_unwritable_directory_names_the_users_path(tmp_path, monkeypatch):
    # As root a chmod'ed directory is still writable: inject the refusal.
    import tempfile

    def refuse(*args, dir=None, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES),
                              os.path.join(dir, ".tmp-abcdefgh.npz"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    target = tmp_path / "ck.npz"
    with pytest.raises(PermissionError) as e:
        scene().save(target)
    assert str(target) in str(e.value) and ".tmp-" not in str(e.value)
    assert list(tmp_path.iterdir()) == []
