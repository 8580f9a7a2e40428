"""Batch runs: isolation, resume, thread budget, a crash, and a real Dask cluster."""

import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from fastparticles import batch

GOOD = """
[run]
dt = 0.001
steps = {steps}
record_every = 5
[gravity]
g = [0.0, 0.0, -9.81]
[[particles]]
kind = "box"
count = 50
low = [0.0, 0.0, 0.5]
high = [1.0, 1.0, 1.5]
seed = {seed}
[[planes]]
normal = [0.0, 0.0, 1.0]
restitution = 0.5
"""
BLOWUP = """
[run]
method = "euler"
dt = 0.1
steps = 400
[[particles]]
kind = "grid"
shape = [2, 1, 1]
spacing = 1.0
[[springs]]
pairs = [[0, 1]]
ks = 1e4
kd = 0.0
rest = 2.0
"""


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "fastparticles.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def scenes(tmp_path):
    d = tmp_path / "scenes"
    d.mkdir()
    (d / "a.toml").write_text(GOOD.format(steps=20, seed=1))
    (d / "b.toml").write_text(GOOD.format(steps=30, seed=2))
    (d / "boom.toml").write_text(BLOWUP)
    (d / "typo.toml").write_text(GOOD.format(steps=20, seed=3).replace("seed =", "sed ="))
    return d


def test_failures_are_isolated_and_named_then_resume(scenes, tmp_path):
    out = tmp_path / "out"
    files = [scenes / n for n in ("a.toml", "boom.toml", "typo.toml", "b.toml")]
    r = cli("batch", *files, "--out", out, "--workers", 2)
    assert r.returncode == 1, r.stdout + r.stderr
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines()[1:]}
    assert lines["a.toml"].split()[1] == "ok" and lines["b.toml"].split()[1] == "ok"
    assert "failed" in lines["boom.toml"] and "non-finite" in lines["boom.toml"]
    assert "invalid" in lines["typo.toml"] and "did you mean 'seed'" in lines["typo.toml"]
    assert "2 of 4 scenes failed" in r.stderr
    assert sorted(os.listdir(out)) == ["a.npz", "b.npz"]  # no partial files either
    with np.load(out / "b.npz") as d:
        assert d["x"].shape == (7, 50, 3)

    # fix the typo and rerun: finished scenes are skipped, the fixed one runs
    mtime = os.stat(out / "a.npz").st_mtime_ns
    (scenes / "typo.toml").write_text(GOOD.format(steps=20, seed=3))
    r = cli("batch", scenes / "a.toml", scenes / "typo.toml", scenes / "b.toml", "--out", out)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = {ln.split()[0]: ln.split()[1] for ln in r.stdout.splitlines()[1:]}
    assert lines == {"a.toml": "skipped", "typo.toml": "ok", "b.toml": "skipped"}
    assert os.stat(out / "a.npz").st_mtime_ns == mtime

    r = cli("batch", scenes / "a.toml", "--out", out, "--force", "--steps", 10)
    assert r.returncode == 0 and "ok" in r.stdout
    with np.load(out / "a.npz") as d:
        assert d["t"][-1] == pytest.approx(0.01)


def test_duplicate_stems_are_refused(scenes, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    (other / "a.toml").write_text(GOOD.format(steps=5, seed=0))
    r = cli("batch", scenes / "a.toml", other / "a.toml", "--out", tmp_path / "out")
    assert r.returncode == 2 and "would all write a.npz" in r.stderr
    assert not (tmp_path / "out" / "a.npz").exists()


def test_a_scene_listed_twice_is_named_so(scenes, tmp_path):
    a = str(scenes / "a.toml")
    with pytest.raises(ValueError, match=f"^scene file {a} is listed twice; give each"):
        batch.plan([a, str(scenes / "b.toml"), a], str(tmp_path / "out"))
    other = os.path.join(str(scenes), ".", "a.toml")
    with pytest.raises(ValueError, match=f"listed twice \\(also as {a}\\)"):
        batch.plan([a, other], str(tmp_path / "out"))


def jobs_for(scenes, out, names):
    todo, done = batch.plan([scenes / n for n in names], out, "npz")
    assert done == []
    return todo


def test_workers_share_the_cache_and_split_the_cores(scenes, tmp_path):
    jobs = jobs_for(scenes, tmp_path, ["a.toml", "b.toml"])
    results = batch.run_local(jobs, workers=2)
    assert [r["status"] for r in results] == ["ok", "ok"]
    import numba
    assert {r["cache_dir"] for r in results} == {numba.config.CACHE_DIR or "(next to the kernels)"}
    workers = len({r["pid"] for r in results})
    assert all(r["threads"] * workers <= max(batch.cores(), workers) for r in results)
    assert all(r["pid"] != os.getpid() for r in results)


def crash_on_boom(job, threads=None):
    """A job function whose worker process dies on one scene (as the OOM killer would)."""
    if job.name == "boom.toml":
        os._exit(9)
    return batch.run_job(job, threads)


def test_a_crashing_worker_fails_only_its_own_scene(scenes, tmp_path):
    jobs = jobs_for(scenes, tmp_path, ["a.toml", "boom.toml", "b.toml"])
    results = {r["scene"]: r for r in batch.run_local(jobs, workers=2, fn=crash_on_boom)}
    assert results["a.toml"]["status"] == "ok" and results["b.toml"]["status"] == "ok"
    assert results["boom.toml"]["status"] == "failed"
    assert "worker process died" in results["boom.toml"]["detail"]
    assert sorted(os.listdir(tmp_path)) == ["a.npz", "b.npz", "scenes"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, seconds, what):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.2)
    raise TimeoutError(f"{what} did not happen within {seconds} s")


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A Dask scheduler and two one-thread workers on 127.0.0.1, torn down after."""
    pytest.importorskip("distributed")
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    common = ["--no-dashboard"]
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port), *common],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "2",
             "--nthreads", "1", "--local-directory", str(tmp_path_factory.mktemp("worker-space")), *common],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))

        def two_workers():
            try:
                with Client(address, timeout=2) as c:
                    return len(c.scheduler_info()["workers"]) == 2
            except OSError:
                return False
        wait_for(two_workers, 90, "the Dask cluster starting")
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=20)


@pytest.mark.slow
def test_dask_cluster_outputs_equal_the_local_pool(scenes, tmp_path, dask_cluster):
    files = [scenes / n for n in ("a.toml", "b.toml", "boom.toml")]
    r = cli("batch", *files, "--out", tmp_path / "local", "--workers", 2)
    assert r.returncode == 1
    r = cli("batch", *files, "--out", tmp_path / "dask", "--scheduler", dask_cluster,
            timeout=240)
    assert r.returncode == 1, r.stdout + r.stderr
    lines = {ln.split()[0]: ln.split()[1] for ln in r.stdout.splitlines()[1:]}
    assert lines == {"a.toml": "ok", "b.toml": "ok", "boom.toml": "failed"}
    assert sorted(os.listdir(tmp_path / "dask")) == ["a.npz", "b.npz"]
    for name in ("a.npz", "b.npz"):
        with np.load(tmp_path / "local" / name) as x, np.load(tmp_path / "dask" / name) as y:
            for key in ("t", "x", "springs"):
                np.testing.assert_array_equal(x[key], y[key])


@pytest.mark.slow
def test_dask_workers_split_the_cores_and_share_the_cache(scenes, tmp_path, dask_cluster):
    jobs = jobs_for(scenes, tmp_path, ["a.toml", "b.toml"])
    results = batch.run_dask(jobs, dask_cluster)
    assert sorted(r["status"] for r in results) == ["ok", "ok"]
    import numba
    assert {r["cache_dir"] for r in results} == {numba.config.CACHE_DIR or "(next to the kernels)"}
    # two one-thread Dask workers on this machine: each scene gets cores // 2 threads
    assert all(r["threads"] == max(1, batch.cores() // 2) for r in results)


def worker_signals(job, threads=None):
    """A job function that reports how its worker process is set up."""
    import ctypes
    import signal
    import threading

    sig = ctypes.c_int(-1)
    ctypes.CDLL(None, use_errno=True).prctl(2, ctypes.byref(sig))  # PR_GET_PDEATHSIG
    return dict(batch._result(job, "ok", ""), pdeathsig=sig.value,
                sigterm=signal.getsignal(signal.SIGTERM) == signal.SIG_DFL,
                watch=any(t.name == "fastparticles-orphan-watch" for t in threading.enumerate()))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux's")
def test_workers_are_set_to_die_with_the_batch(scenes, tmp_path):
    import signal
    results = batch.run_local(jobs_for(scenes, tmp_path, ["a.toml"]), workers=1,
                              fn=worker_signals)
    assert results[0]["pdeathsig"] == signal.SIGKILL
    assert results[0]["sigterm"] and results[0]["watch"]


def test_outputs_in_the_way_fail_their_scene_and_are_kept(scenes, tmp_path):
    out = tmp_path / "out"
    (out / "a.npz").mkdir(parents=True)  # a directory where a's file goes
    (out / "a.npz" / "keep.txt").write_text("mine")
    r = cli("batch", scenes / "a.toml", scenes / "b.toml", "--out", out, "--force")
    assert r.returncode == 1, r.stdout + r.stderr
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines()[1:]}
    assert "failed" in lines["a.toml"] and "is a directory" in lines["a.toml"]
    assert lines["b.toml"].split()[1] == "ok"
    assert (out / "a.npz" / "keep.txt").read_text() == "mine"
    assert sorted(os.listdir(out)) == ["a.npz", "b.npz"]
    vtk = tmp_path / "vtk"
    (vtk / "b").mkdir(parents=True)  # the frames folder of b.pvd
    (vtk / "b" / "keep.txt").write_text("mine")
    r = cli("batch", scenes / "b.toml", "--out", vtk, "--format", "vtk", "--force")
    assert r.returncode == 1 and "keep.txt" in r.stdout, r.stdout + r.stderr
    assert os.listdir(vtk / "b") == ["keep.txt"]


def test_an_out_that_is_a_file_is_refused(scenes, tmp_path):
    f = tmp_path / "out"
    f.write_text("not a directory")
    r = cli("batch", scenes / "a.toml", "--out", f)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and f.read_text() == "not a directory"


LONG = GOOD.replace("steps = {steps}\nrecord_every = 5", "steps = 500000000\nrecord_every = 100000000")


def _gone(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1].startswith("Z")  # a zombie has ended
    except FileNotFoundError:
        return True


def _sigint_default():
    # A test run started in the background by a shell (``cmd &``) inherits
    # SIGINT ignored, and Python then installs no KeyboardInterrupt handler
    # in the batch process: give the child the default, as a terminal does.
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigint_to_the_batch_process_alone_stops_its_workers(tmp_path):
    import signal
    d, out = tmp_path / "scenes", tmp_path / "out"
    d.mkdir()
    for i, name in enumerate(("p.toml", "q.toml")):
        (d / name).write_text(LONG.format(seed=i + 4))
    proc = subprocess.Popen([sys.executable, "-m", "fastparticles.cli", "batch", d / "p.toml",
                             d / "q.toml", "--out", out, "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,  # its own group: the signal is to it only
                            preexec_fn=_sigint_default)
    try:
        # each worker's partial output names its pid: both scenes are running
        wait_for(lambda: out.is_dir() and len([n for n in os.listdir(out)
                                                if ".partial-" in n]) == 2, 240,
                 "both scenes to start writing")
        workers = {int(n.split(".partial-")[1].split("-")[0]) for n in os.listdir(out)
                   if ".partial-" in n}
        os.kill(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["interrupted"], stderr
    wait_for(lambda: all(_gone(p) for p in workers), 20, "the workers to end")
    left = os.listdir(out)  # no partial, no output, no lock of a scene
    assert not [n for n in left if ".partial-" in n or n.startswith(("p.", "q.", ".p.", ".q."))], \
        left


def test_force_never_replaces_a_file_another_scene_of_the_batch_reads(scenes, tmp_path):
    # reader.toml starts from a.npz, an output of an earlier batch: a --force
    # rerun of a.toml into the same place would replace it while reader.toml
    # reads it.  a.toml is refused with a message naming the reader; the
    # reader runs; a.npz keeps its bytes.
    out = tmp_path / "out"
    r = cli("batch", scenes / "a.toml", "--out", out)
    assert r.returncode == 0, r.stdout + r.stderr
    before = (out / "a.npz").read_bytes()
    reader = scenes / "reader.toml"
    reader.write_text(f'[run]\nsteps = 4\ndt = 0.002\n[[particles]]\nkind = "file"\n'
                      f'path = "{out / "a.npz"}"\nframe = 2\n')
    r = cli("batch", scenes / "a.toml", reader, "--out", out, "--force")
    assert r.returncode == 1, r.stdout + r.stderr
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines()[1:]}
    assert "failed" in lines["a.toml"] and "reader.toml reads this file" in lines["a.toml"]
    assert lines["reader.toml"].split()[1] == "ok"
    assert (out / "a.npz").read_bytes() == before


@pytest.mark.slow
def test_interrupting_a_dask_batch_stops_its_running_scenes(tmp_path, dask_cluster):
    # Ctrl-C in a Dask batch used to close the client only: the running
    # scenes went on on the workers and committed their outputs later.  Now
    # they stop within a chunk of steps, leave no partial, lock or output,
    # and the workers are free for the next batch.
    import signal
    d, out = tmp_path / "scenes", tmp_path / "out"
    d.mkdir()
    for i, name in enumerate(("p.toml", "q.toml")):
        (d / name).write_text(LONG.format(seed=i + 4))
    proc = subprocess.Popen([sys.executable, "-m", "fastparticles.cli", "batch", d / "p.toml",
                             d / "q.toml", "--out", out, "--scheduler", dask_cluster],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_sigint_default)
    try:
        wait_for(lambda: out.is_dir() and len([n for n in os.listdir(out)
                                                if ".partial-" in n]) == 2, 240,
                 "both scenes to start writing on the workers")
        os.kill(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    left = os.listdir(out)
    assert not [n for n in left if ".partial-" in n or n.startswith(("p.", "q.", ".p.", ".q."))], \
        left
    # The workers took the next batch (a stopped scene does not hold one).
    r = cli("batch", d / "p.toml", "--out", tmp_path / "again", "--scheduler", dask_cluster,
            "--steps", 20, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr


def test_a_stop_file_that_cannot_be_written_still_cancels(tmp_path, capsys):
    # Ctrl-C on a Dask batch whose output directory is full (or gone): the
    # stop file cannot be made; the queued scenes are cancelled anyway and the
    # interrupt is not replaced by an OSError.
    class Client:
        cancelled = None

        def cancel(self, futures):
            self.cancelled = futures

    class Distributed:
        @staticmethod
        def wait(futures, timeout):
            raise AssertionError("nothing to wait for without a stop file")

    client = Client()
    batch._stop_dask(Distributed, client, ["f1", "f2"], str(tmp_path / "missing" / ".stop"))
    assert client.cancelled == ["f1", "f2"]
    assert "could not write the stop file" in capsys.readouterr().err
