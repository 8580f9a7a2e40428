"""Parallel kernels give the same bits for 1 and 2 threads.

Numba fixes its thread count when it starts, so each count runs in a fresh
process (``NUMBA_NUM_THREADS``), with the parallel kernels forced for the
small scenes, and prints a digest of the final state.
"""

import os
import subprocess
import sys

import pytest

import fastparticles as fp

SCRIPT = r"""
import hashlib, sys
import numpy as np
import numba
import fastparticles as fp
from fastparticles import _jit, builders
_jit.FORCE = "parallel"            # parallel kernels even for these small scenes
assert numba.get_num_threads() == int(sys.argv[1])
from fastparticles.kernels import forces as kf, fused as kfu
assert kf.derivative_springs.pick(1) is kf.derivative_springs.parallel
assert kfu.explicit_free.pick(1) is kfu.explicit_free.parallel

def digest(s):
    h = hashlib.sha256()
    for a in (s.x, s.v):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()

out = []
for dtype in (np.float64, np.float32):
    # cloth: springs through the CSR gather, planes, pins, drag
    s = fp.Scene(dtype=dtype)
    x, st, sh, corners = builders.cloth((40, 50), spacing=0.02, origin=(0, 0, 0.05))
    s.add_particles(x, v=np.tile([0.1, 0.0, -0.5], (x.shape[0], 1)), mass=0.01)
    s.add(fp.Springs(st, ks=300.0, kd=0.05)); s.add(fp.Springs(sh, ks=80.0, kd=0.02))
    s.pin(corners[:2]); s.add(fp.Gravity((0, 0, -9.81))); s.add(fp.Drag(k=0.001))
    s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.3, friction=0.4))
    for m in fp.methods():          # every registered method, in turn
        try:
            s.step(2e-4, n=20, method=m)
        except Exception as exc:    # a method without fixed steps: same in both runs
            out.append(f"{m}:{type(exc).__name__}")
        out.append(digest(s))
    # rain: the time-fused kernel, several cache blocks
    r = fp.Scene(dtype=dtype)
    rng = np.random.default_rng(0)
    r.add_particles(rng.random((5000, 3)) * [1, 1, 0.2], v=rng.normal(size=(5000, 3)))
    r.add(fp.Gravity((0, 0, -9.81))); r.add(fp.Drag(k=0.1))
    r.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.5, friction=0.2))
    r.step(1e-3, n=200, method="euler")
    out.append(digest(r))
print(" ".join(out))
"""


def run(threads):
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    res = subprocess.run([sys.executable, "-c", SCRIPT, str(threads)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return res.stdout.split()


@pytest.mark.slow
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs 2 CPUs for 2 threads")
def test_one_and_two_threads_same_bits():
    one = run(1)
    two = run(2)
    assert len(one) >= 2 * (len(__import__('fastparticles').methods()) + 1)
    assert one == two


# -- what is reported, and where each setting comes from ---------------------------
# Each case runs in a fresh process: the variables only act before Numba and
# the OpenMP runtime load.  Every value used differs from the default (2 cores
# here: 1 thread; the default wait policy is PASSIVE: ACTIVE is set).

PROBE = r"""
import json, os, sys
pre = sys.argv[1]
if pre == "numba-first":           # the user loaded numba and launched threads first
    import numba, numpy as np
    @numba.njit(parallel=True)
    def f(a):
        for i in numba.prange(a.size):
            a[i] += 1.0
    f(np.zeros(4))
import numba
import fastparticles as fp
from fastparticles import cli, threads
info = threads.thread_info()
info["numba_threads"] = numba.get_num_threads()
info["env_wait"] = os.environ.get("OMP_WAIT_POLICY")
print(json.dumps(info))
cli.main(["info"])
"""

CLEAN = ("NUMBA_NUM_THREADS", "FASTPARTICLES_THREADS", "OMP_WAIT_POLICY", "GOMP_SPINCOUNT",
         "KMP_BLOCKTIME", "NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY")


def probe(pre="", **env):
    e = {k: v for k, v in os.environ.items() if k not in CLEAN}
    e.update(env)
    res = subprocess.run([sys.executable, "-c", PROBE, pre], env=e, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    first, rest = res.stdout.split("\n", 1)
    return __import__("json").loads(first), rest


def info_value(text, key):
    line = next(line for line in text.splitlines() if line.startswith(key + " "))
    return line[len(key) + 1:]


def test_info_shows_this_process_thread_count(capsys):
    import numba

    from fastparticles import cli

    assert cli.main(["info"]) == 0
    out = capsys.readouterr().out
    assert info_value(out, "threads").split()[0] == str(numba.get_num_threads())
    for word in ("NUMBA_NUM_THREADS", "FASTPARTICLES_THREADS", "OMP_WAIT_POLICY",
                 "NUMBA_THREADING_LAYER"):
        assert word in out  # how to change each setting


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="1 is the default on 1 core")
@pytest.mark.parametrize("var", ["NUMBA_NUM_THREADS", "FASTPARTICLES_THREADS"])
def test_thread_count_from_the_environment(var):
    info, out = probe(**{var: "1"})
    assert info["threads"] == info["numba_threads"] == 1
    assert info_value(out, "threads").split()[0] == "1"
    default, out = probe()
    assert default["threads"] == len(os.sched_getaffinity(0))
    assert info_value(out, "threads").split()[0] == str(default["threads"])


@pytest.mark.parametrize("bad", ["0", "-1", "two", "1.5"])
def test_bad_fastparticles_threads_is_a_clear_error(bad):
    e = {k: v for k, v in os.environ.items() if k not in CLEAN}
    e["FASTPARTICLES_THREADS"] = bad
    res = subprocess.run([sys.executable, "-c", "import fastparticles"], env=e,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    assert "ValueError: FASTPARTICLES_THREADS" in res.stderr


@pytest.mark.parametrize("how", ["-m", "script"])
def test_bad_fastparticles_threads_on_the_command_line_is_one_line(how):
    e = {k: v for k, v in os.environ.items() if k not in CLEAN}
    e["FASTPARTICLES_THREADS"] = "abc"
    if how == "-m":
        cmd = [sys.executable, "-m", "fastparticles", "info"]
    else:  # what the console script runs: argv[0] named fastparticles
        cmd = [sys.executable, "-c", "import sys; sys.argv[0] = '/usr/bin/fastparticles'; "
               "import fastparticles.cli; fastparticles.cli.main()", "info"]
    res = subprocess.run(cmd, env=e, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [
        "fastparticles: FASTPARTICLES_THREADS='abc': must be a whole number of threads, at "
        "least 1 (unset it for the default: the cores available to the process)"]


def test_wait_policy_filled_in_only_when_unset():
    info, out = probe()
    assert info["env_wait"] == "PASSIVE" == info["wait_policy"]
    assert info["set_by_fastparticles"] == {"OMP_WAIT_POLICY": "PASSIVE"}
    assert "PASSIVE (set by fastparticles" in info_value(out, "wait policy")
    user, out = probe(OMP_WAIT_POLICY="ACTIVE")
    assert user["env_wait"] == "ACTIVE" == user["wait_policy"]
    assert user["set_by_fastparticles"] == {}
    assert "ACTIVE (from the environment" in info_value(out, "wait policy")
    spin, _ = probe(GOMP_SPINCOUNT="1000")  # a libgomp setting the user chose
    assert spin["env_wait"] is None and spin["set_by_fastparticles"] == {}


def test_numba_loaded_first_is_reported_not_fatal():
    info, out = probe("numba-first")
    assert info["threads"] == info["numba_threads"]
    assert info["set_by_fastparticles"] == {}
    assert info["notes"] and "before fastparticles" in info["notes"][0]
    assert "before fastparticles" in out


def test_set_threads_validates_and_returns_the_old_count():
    import numba

    pool = numba.config.NUMBA_NUM_THREADS
    old = numba.get_num_threads()
    for bad, err in ((0, ValueError), (pool + 1, ValueError), (1.0, TypeError),
                     (True, TypeError), ("1", TypeError)):
        with pytest.raises(err, match="set_threads"):
            fp.set_threads(bad)
        assert numba.get_num_threads() == old
    try:
        assert fp.set_threads(1) == old
        assert numba.get_num_threads() == fp.get_threads() == 1
    finally:
        numba.set_num_threads(old)


def test_run_report_names_the_threads():
    import numba

    from fastparticles import runner

    rep = runner.Report(particles=1, steps=1, t=0.1, wall=0.1, first_wall=0.1, rate=1.0,
                        energy_start=(0.0, 0.0, 0.0), energy_end=(0.0, 0.0, 0.0), frames=1)
    line = next(l for l in rep.lines() if l.startswith("threads"))
    assert line.split()[1] == str(numba.get_num_threads())
    assert "NUMBA_NUM_THREADS" in line and "layer" in line


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="1 is the default on 1 core")
def test_run_report_in_a_one_thread_process():
    e = {k: v for k, v in os.environ.items() if k not in CLEAN}
    e["NUMBA_NUM_THREADS"] = "1"
    res = subprocess.run([sys.executable, "-m", "fastparticles.cli", "run", "--rain", "0",
                          "--steps", "3"], env=e, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    line = next(l for l in res.stdout.splitlines() if l.startswith("threads"))
    assert line.split()[1] == "1"


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="1 is the default on 1 core")
def test_fastparticles_threads_within_a_set_pool():
    info, out = probe(NUMBA_NUM_THREADS="2", FASTPARTICLES_THREADS="1")
    assert (info["threads"], info["pool"]) == (1, 2)
    assert info["set_by_fastparticles"] == {"OMP_WAIT_POLICY": "PASSIVE"}
    assert info_value(out, "threads").split()[0] == "1"
    e = {k: v for k, v in os.environ.items() if k not in CLEAN}
    e.update(NUMBA_NUM_THREADS="2", FASTPARTICLES_THREADS="3")
    res = subprocess.run([sys.executable, "-c", "import fastparticles"], env=e,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    assert "FASTPARTICLES_THREADS=3 is more than Numba's pool of 2" in res.stderr
