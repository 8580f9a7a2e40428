"""kill -9 in the middle of a run, for every output format."""

import os
import signal

import pytest

from fastparticles import outputs

from faultkit import cli, kill, partials, scene, start, wait_for

pytestmark = pytest.mark.faults

FORMATS = [("npz", "r.npz"), ("hdf5", "r.h5"), ("vtk", "r.pvd")]


def progressed(fmt, directory, name):
    """True once the run has written frames into its partial (npz keeps its
    frames in memory: there the partial merely exists)."""
    ps = partials(directory, name)
    if len(ps) != 1:
        return False
    p = os.path.join(directory, ps[0])
    if fmt == "vtk":
        return len(os.listdir(p)) >= 3
    if fmt == "hdf5":
        return os.path.getsize(p) > 200_000
    return True


@pytest.mark.parametrize("fmt, name", FORMATS)
def test_kill_9_mid_run_leaves_nothing_under_the_final_name(tmp_path, reap, fmt, name):
    (tmp_path / "s.toml").write_text(scene(n=5000))
    user = tmp_path / "user.txt"
    user.write_text("the user's own file")
    out = tmp_path / name
    proc = start("run", tmp_path / "s.toml", "--out", out)
    reap.append(proc)
    wait_for(lambda: progressed(fmt, tmp_path, name), what="frames in the partial", proc=proc)
    kill(proc)
    assert proc.wait(timeout=30) == -signal.SIGKILL
    assert not os.path.lexists(out)
    assert user.read_text() == "the user's own file"
    # Left: the killed run's partial (its pid in the name, documented) and its
    # lock file, which holds no lock now that the process is gone.
    left = partials(tmp_path, name)
    assert len(left) == 1 and left[0].startswith(f"{name}.partial-{proc.pid}-")
    assert sorted(os.listdir(tmp_path)) == sorted(["s.toml", "user.txt", left[0],
                                                   f".{name}.lock"])
    if fmt != "hdf5":
        return  # the rest does not depend on the format: once is enough
    # The next run is not blocked by the dead one, and leaves its partial alone.
    (tmp_path / "short.toml").write_text(scene(n=50, steps=20, every=5))
    rc, _, err = cli("run", tmp_path / "short.toml", "--out", out)
    assert rc == 0, err
    assert len(outputs.load(out).t) == 5
    assert partials(tmp_path, name) == left
    assert sorted(os.listdir(tmp_path)) == sorted(["s.toml", "short.toml", "user.txt",
                                                   left[0], name])


@pytest.mark.parametrize("fmt, name", FORMATS)
def test_sigterm_mid_run_removes_the_partial_and_the_lock(tmp_path, reap, fmt, name):
    (tmp_path / "s.toml").write_text(scene(n=5000))
    user = tmp_path / "user.txt"
    user.write_text("the user's own file")
    proc = start("run", tmp_path / "s.toml", "--out", tmp_path / name)
    reap.append(proc)
    wait_for(lambda: progressed(fmt, tmp_path, name), what="frames in the partial", proc=proc)
    kill(proc, signal.SIGTERM)  # as timeout(1) does
    rc, _, err = proc.wait(timeout=60), None, proc.stderr.read()
    assert rc == 128 + signal.SIGTERM, (rc, err)
    assert "Traceback" not in err, err
    assert sorted(os.listdir(tmp_path)) == ["s.toml", "user.txt"]  # no output, partial, lock
    assert user.read_text() == "the user's own file"


def test_sigterm_inside_a_ctypes_callback_prints_no_traceback(tmp_path):
    # SIGTERM arriving while Numba compiles runs the CLI's handler inside a
    # ctypes callback, where its SystemExit cannot propagate: Python printed
    # "Exception ignored on calling ctypes callback ... Traceback" (the run
    # still stopped, through runner.STOP, with exit 143).  Made deterministic
    # here: a ctypes callback that signals the process itself, just before
    # the run starts.
    import subprocess
    import sys
    (tmp_path / "s.toml").write_text(scene(n=200, steps=100_000, every=10))
    out = tmp_path / "r.npz"
    code = f"""
import ctypes, os, signal, sys
import fastparticles.runner as runner
from fastparticles import cli
real = runner.execute
CB = ctypes.CFUNCTYPE(None)
def inside():
    os.kill(os.getpid(), signal.SIGTERM)
cb = CB(inside)
def execute(*a, **k):
    cb()  # the handler runs in here; its SystemExit is swallowed
    return real(*a, **k)
runner.execute = execute
sys.exit(cli.main(["run", {str(tmp_path / "s.toml")!r}, "--out", {str(out)!r}]))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 128 + signal.SIGTERM, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["s.toml"]  # no output, partial or lock
