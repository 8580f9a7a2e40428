"""A full disk and read-only targets, on real (tmpfs) file systems."""

import os
import subprocess

import pytest

from faultkit import cli, scene

FORMATS = [("npz", "r.npz"), ("hdf5", "r.h5"), ("vtk", "r.pvd")]


@pytest.mark.parametrize("fmt, name", FORMATS)
def test_a_full_disk_is_a_clean_error(tmp_path, mount_tmpfs, fmt, name):
    disk = mount_tmpfs("1m")
    (disk / "user.txt").write_text("the user's own file")
    # 2000 particles x 24 B x 41 frames: about 2 MB, twice the disk
    (tmp_path / "s.toml").write_text(scene(n=2000, steps=400, every=10))
    rc, out, err = cli("run", tmp_path / "s.toml", "--out", disk / name)
    # exit 1 with one line, not a traceback or a crash (h5py: SIGSEGV, 139)
    assert rc == 1, (rc, out, err)
    assert "No space left on device" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert sorted(os.listdir(disk)) == ["user.txt"]  # no output, no partial, no lock
    assert (disk / "user.txt").read_text() == "the user's own file"


def test_a_read_only_directory_is_refused_before_the_run(tmp_path, mount_tmpfs):
    disk = mount_tmpfs("1m")
    (disk / "user.txt").write_text("the user's own file")
    r = subprocess.run(["mount", "-o", "remount,ro", str(disk)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot remount read-only: {r.stderr.strip()}")
    try:
        with open(disk / "probe", "w"):
            pass
    except OSError:
        pass
    else:
        pytest.skip("the read-only mount can still be written")
    (tmp_path / "s.toml").write_text(scene(n=50, steps=20, every=5))
    # (one format: the lock beside the output is the first file every writer makes)
    rc, out, err = cli("run", tmp_path / "s.toml", "--out", disk / "r.h5")
    assert rc == 2, (rc, out, err)
    assert "Read-only file system" in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err and "steps" not in out  # before the run
    rc, out, err = cli("batch", tmp_path / "s.toml", "--out", disk / "sub")
    assert rc == 2 and "Read-only file system" in err and "Traceback" not in err, err
    rc, out, err = cli("batch", tmp_path / "s.toml", "--out", disk)
    assert rc == 2 and "Read-only file system" in err and "Traceback" not in err, err
    assert os.listdir(disk) == ["user.txt"]
