"""Two writers into one place, and a batch whose parent process is killed."""

import os
import signal
import sys
import time

import numpy as np
import pytest

from faultkit import finish, kill, partials, scene, start, wait_for

from fastparticles import outputs


def test_a_second_run_to_the_same_output_is_refused(tmp_path, reap):
    (tmp_path / "a.toml").write_text(scene(n=300, steps=400, every=100, seed=1))
    (tmp_path / "b.toml").write_text(scene(n=200, steps=300, every=50, seed=2))
    out = tmp_path / "r.h5"
    first = start("run", tmp_path / "a.toml", "--out", out)
    reap.append(first)
    wait_for(lambda: partials(tmp_path, "r.h5"), what="the first run's partial", proc=first)
    os.kill(first.pid, signal.SIGSTOP)  # hold it mid-run, whatever the machine's speed
    try:
        rc, _, err = finish(start("run", tmp_path / "b.toml", "--out", out, "--force"))
        assert rc == 2, err
        assert "another fastparticles process is writing it" in err
        assert f"pid {first.pid}" in err and len(err.strip().splitlines()) == 1
    finally:
        os.kill(first.pid, signal.SIGCONT)
    rc, stdout, err = finish(first)
    assert rc == 0, err
    got = outputs.load(out)  # the first run's frames, intact
    assert got.x.shape == (5, 300, 3) and got.meta["scene"] == str(tmp_path / "a.toml")
    np.testing.assert_allclose(got.t, np.arange(5) * 0.05, rtol=1e-12)
    assert sorted(os.listdir(tmp_path)) == ["a.toml", "b.toml", "r.h5"]


def test_a_second_batch_into_the_same_directory_is_refused(tmp_path, reap):
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    (scenes / "a.toml").write_text(scene(n=300, steps=400, every=100, seed=1))
    (scenes / "b.toml").write_text(scene(n=200, steps=300, every=50, seed=2))
    out = tmp_path / "out"
    first = start("batch", scenes / "a.toml", "--out", out, "--workers", 1)
    reap.append(first)
    wait_for(lambda: out.is_dir() and partials(out, "a.npz"), what="the first batch's partial",
             proc=first)
    os.kill(first.pid, signal.SIGSTOP)  # its worker goes on; its directory lock stays held
    try:
        rc, _, err = finish(start("batch", scenes / "a.toml", scenes / "b.toml",
                                  "--out", out, "--force"))
        assert rc == 2, err
        assert "another fastparticles batch is writing into this directory" in err
    finally:
        os.kill(first.pid, signal.SIGCONT)
    rc, stdout, err = finish(first)
    assert rc == 0, stdout + err
    assert sorted(os.listdir(out)) == ["a.npz"]
    assert outputs.load(out / "a.npz").x.shape == (5, 300, 3)


def children(pid):
    """The pids whose parent is ``pid`` (Linux /proc)."""
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(entry))
    return kids


def alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_a_killed_batch(tmp_path, reap):
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    for name, seed in (("a", 1), ("b", 2)):
        (scenes / f"{name}.toml").write_text(scene(n=2000, seed=seed))  # long: never ends
    out = tmp_path / "out"
    batch = start("batch", scenes / "a.toml", scenes / "b.toml", "--out", out, "--workers", 2)
    reap.append(batch)
    wait_for(lambda: out.is_dir() and partials(out, "a.npz") and partials(out, "b.npz"),
             what="both workers running", proc=batch)
    workers = [p for p in children(batch.pid) if alive(p)]
    running = {int(n.split("-")[1]) for n in partials(out, "a.npz") + partials(out, "b.npz")}
    assert running <= set(workers), (running, workers)
    kill(batch)
    assert batch.wait(timeout=30) == -signal.SIGKILL
    deadline = time.monotonic() + 5
    while any(alive(p) for p in running) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(p) for p in running), "workers outlived their batch"
    time.sleep(1.0)  # and nothing is committed afterwards
    assert not (out / "a.npz").exists() and not (out / "b.npz").exists()
    left = set(os.listdir(out)) - {".a.npz.lock", ".b.npz.lock", ".fastparticles-batch.lock"}
    assert all(".partial-" in n for n in left), left


def test_workers_keep_sigterm(tmp_path, reap):
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    (scenes / "a.toml").write_text(scene(n=2000, seed=1))
    out = tmp_path / "out"
    batch = start("batch", scenes / "a.toml", "--out", out, "--workers", 1)
    reap.append(batch)
    wait_for(lambda: out.is_dir() and partials(out, "a.npz"), what="the worker running",
             proc=batch)
    worker = int(partials(out, "a.npz")[0].split("-")[1])
    os.kill(worker, signal.SIGTERM)
    deadline = time.monotonic() + 5
    while alive(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(worker), "the worker ignored SIGTERM"
    # The batch reruns the scene in a fresh worker, as after a crash, and
    # removes the dead worker's partial; SIGTERM ends the batch, and its new
    # worker with it.
    def rerun_pids():
        return [int(n.split("-")[1]) for n in partials(out, "a.npz")
                if n.split("-")[1] != str(worker)]
    wait_for(rerun_pids, what="the rerun", proc=batch)
    assert all(n.split("-")[1] != str(worker) for n in partials(out, "a.npz"))
    rerun = rerun_pids()[0]
    kill(batch, signal.SIGTERM)
    assert batch.wait(timeout=30) == -signal.SIGTERM
    deadline = time.monotonic() + 5
    while alive(rerun) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(rerun) and not (out / "a.npz").exists()
