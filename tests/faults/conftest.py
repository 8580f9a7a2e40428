"""Fault injection: real ``fastparticles`` processes killed, starved and raced.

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

import pytest

sys.path.insert(0, os.path.dirname(__file__))  # faultkit

from faultkit import kill  # noqa: E402


def pytest_collection_modifyitems(items):
    here = os.path.dirname(__file__)
    for item in items:
        if str(item.fspath).startswith(here):
            item.add_marker(pytest.mark.faults)


@pytest.fixture
def reap():
    """Processes to kill at the end of the test, whatever happened."""
    procs = []
    yield procs
    for p in procs:
        if p.poll() is None:
            kill(p, signal.SIGCONT)
            kill(p)
        with contextlib.suppress(Exception):
            p.communicate(timeout=30)


@pytest.fixture
def mount_tmpfs(tmp_path):
    """``mount_tmpfs(size)``: a fresh tmpfs of ``size`` (e.g. "1m") under
    tmp_path, unmounted after; skips where mounting is not permitted."""
    if not sys.platform.startswith("linux"):
        pytest.skip("tmpfs mounts are a Linux test")
    mounted = []

    def mount(size, name="disk"):
        d = tmp_path / name
        d.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
        mounted.append(d)
        return d
    yield mount
    for d in reversed(mounted):
        subprocess.run(["umount", "-l", str(d)], capture_output=True)
