"""Helpers of the fault-injection tier: real ``fastparticles`` processes
killed, starved and raced.

Each test starts the command as a user would (``python -m fastparticles.cli``)
and checks what is left on disk: nothing under an output's final name unless
the run finished, no file of the user's touched.  Where the platform does not
allow a fault (mounting a tmpfs needs root on Linux) the test is skipped.
"""

import contextlib
import os
import signal
import subprocess
import sys
import time


def scene(n=2000, steps=200_000, every=10, seed=1):
    """A box of ``n`` falling particles; long by default (the tests kill it)."""
    return f"""
[run]
method = "symplectic_euler"
dt = 0.0005
steps = {steps}
record_every = {every}
[gravity]
g = [0.0, 0.0, -9.81]
[[particles]]
kind = "box"
count = {n}
low = [0.0, 0.0, 0.5]
high = [1.0, 1.0, 1.5]
seed = {seed}
[[planes]]
normal = [0.0, 0.0, 1.0]
restitution = 0.5
"""


def start(*args, **kw):
    """Start the command; its output goes to pipes read by :func:`finish`."""
    return subprocess.Popen([sys.executable, "-m", "fastparticles.cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def finish(proc, timeout=240):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def cli(*args, timeout=240):
    return finish(start(*args), timeout)


def wait_for(predicate, seconds=120, what="it", proc=None):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process ended ({proc.returncode}) before {what}: "
                                 + proc.stderr.read())
        time.sleep(0.05)
    raise TimeoutError(f"{what} did not happen within {seconds} s")


def partials(directory, name):
    """This package's partial outputs of ``name`` in ``directory``."""
    return sorted(p for p in os.listdir(directory) if p.startswith(name + ".partial-"))


def tree(root):
    """Every path under ``root`` with its bytes (directories as None)."""
    out = {}
    for d, dirs, files in os.walk(root):
        for n in dirs:
            out[os.path.relpath(os.path.join(d, n), root)] = None
        for n in files:
            with open(os.path.join(d, n), "rb") as fh:
                out[os.path.relpath(os.path.join(d, n), root)] = fh.read()
    return out


def kill(proc, sig=signal.SIGKILL):
    with contextlib.suppress(ProcessLookupError):
        os.kill(proc.pid, sig)


