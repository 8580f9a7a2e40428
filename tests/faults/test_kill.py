"""kill -9 in the middle of a run, for every output format."""

import os
import signal

import pytest

from fastparticles import outputs

from faultkit import cli, kill, partials, scene, start, wait_for

pytestmark = pytest.mark.faults


def _sigint_default():
    # A child started from a shell's background job inherits SIGINT ignored;
    # the Ctrl-C case needs Python's default handler in the child.
    signal.signal(signal.SIGINT, signal.SIG_DFL)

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


@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_while_numba_compiles_stops_the_run_cleanly(tmp_path, signum, status):
    # The signal arrives inside the ctypes callback through which LLVM hands
    # a freshly compiled object to Numba (to be cached).  Raising there was
    # swallowed and left Numba without the object: the run died with
    # "RuntimeError: no compiled object yet" (exit 1 and a traceback; seen
    # when a SIGTERM test ran under load).  Now the handler only asks for the
    # stop, and the run ends at its first frame with the signal's exit
    # status, leaving no output, partial or lock.
    import subprocess
    import sys
    run = tmp_path / "run"
    run.mkdir()
    (run / "s.toml").write_text(scene(n=200, steps=100_000, every=10))
    out = run / "r.npz"
    code = tmp_path / "code"
    code.mkdir()
    (code / "child.py").write_text(f"""
import os, signal, sys
import numba
from numba.core import codegen

real_hook = codegen.JITCodeLibrary._object_compiled_hook.__func__
fired = []
def hook(cls, ll_module, buf):
    if not fired and "inner" in ll_module.name:  # a cached library's object
        fired.append(1)
        os.kill(os.getpid(), {int(signum)})  # the handler runs before the next line
    return real_hook(cls, ll_module, buf)
codegen.JITCodeLibrary._object_compiled_hook = classmethod(hook)  # before Numba's codegen
import fastparticles.runner as runner
from fastparticles import cli

@numba.njit(cache=True)
def inner(v):  # compiled (and its object handed over) while fresh is typed
    return v + 1.5

@numba.njit(cache=True)
def fresh(v):
    return inner(v)

real = runner.execute
def execute(*a, **k):
    assert fresh(2.0) == 3.5  # compiled here, inside the run command
    assert fired, "the compile did not go through the object-compiled callback"
    return real(*a, **k)
runner.execute = execute
sys.exit(cli.main(["run", {str(run / "s.toml")!r}, "--out", {str(out)!r}]))
""")
    r = subprocess.run([sys.executable, str(code / "child.py")], capture_output=True,
                       text=True, timeout=300, preexec_fn=_sigint_default)
    assert r.returncode == status, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
    assert sorted(os.listdir(run)) == ["s.toml"]  # no output, partial or lock


def test_in_numba_sees_numba_and_llvmlite_frames_below_the_handler():
    import sys

    from fastparticles import runner
    seen = []

    def handler():  # stands for a signal handler: it looks at the frame below it
        seen.append(runner.in_numba(sys._getframe().f_back))
    for module, inside in [("numba.core.codegen", True), ("llvmlite.binding.x", True),
                           ("numbat", False), ("fastparticles.runner", False)]:
        space = {"__name__": module, "handler": handler}
        exec("def caller():\n    handler()\n", space)  # a function of that module
        seen.clear()
        space["caller"]()
        assert seen == [inside], module
    assert runner.in_numba(sys._getframe()) is False
    assert runner.in_numba(None) is False
