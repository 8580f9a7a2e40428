"""``fastparticles batch``: many scene files on a local process pool or a Dask cluster.

Each scene runs in a worker as ``fastparticles run FILE --out DIR/<stem>.<ext>``
would, and reports back a small dict; an exception in one scene is that
scene's failure only.  Workers share the Numba disk cache (the same
``NUMBA_CACHE_DIR``, or the package's ``__pycache__``), so a kernel compiled
by one is loaded by the others, and each worker's Numba thread count is set
so that workers x threads does not exceed the cores of its machine.
"""

import collections
import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
import uuid
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field

from . import outputs, runner, scenefile

__all__ = ["Job", "cores", "plan", "run_job", "run_local", "run_dask", "table", "batch"]


@dataclass(frozen=True)
class Job:
    """One scene to run: its file, its output, the format, run overrides, and
    whether an existing output (one that fastparticles wrote) is replaced."""

    scene: str
    out: str
    fmt: str
    overrides: dict = field(default_factory=dict, hash=False)
    force: bool = False

    @property
    def name(self):
        return os.path.basename(self.scene)


def cores():
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _result(job, status, detail, **more):
    r = dict(scene=job.name, status=status, detail=detail, particles=None, steps=None,
             wall=None)
    r.update(more)
    return r


def _set_threads(threads):
    import numba
    if threads is not None:
        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    return numba.get_num_threads(), numba.config.CACHE_DIR or "(next to the kernels)"


def run_job(job, threads=None):
    """Run one job in this process; never raises for the scene's own errors."""
    used, cache = _set_threads(threads)
    where = dict(pid=os.getpid(), threads=used, cache_dir=cache)
    start = time.perf_counter()
    try:
        _, _, rep = runner.run_file(job.scene, job.out, job.fmt, False, job.force,
                                    **job.overrides)
    except (scenefile.SceneFileError, runner.RunFailed, outputs.MissingExtra,
            outputs.OutputError) as e:
        return _result(job, "failed", str(e).splitlines()[0], wall=time.perf_counter() - start,
                       **where)
    except Exception as e:  # any other error is still this scene's alone
        return _result(job, "failed", f"{type(e).__name__}: {e}",
                       wall=time.perf_counter() - start, **where)
    return dict(_result(job, "ok", job.out, **where), particles=rep.particles, steps=rep.steps,
                wall=time.perf_counter() - start)


def plan(paths, out_dir, fmt="npz", force=False, overrides=None):
    """Check every scene file; returns ``(jobs, done)``: jobs to run, and results
    already known (invalid files, outputs that exist and are kept).

    Two scene files with the same stem would write the same output: that is a
    ``ValueError`` before anything runs.
    """
    stems = collections.defaultdict(list)
    for p in paths:
        stems[os.path.splitext(os.path.basename(p))[0]].append(p)
    dup = {s: ps for s, ps in stems.items() if len(ps) > 1}
    for ps in dup.values():  # one file named twice (even by two spellings of its path)
        seen = {}
        for p in ps:
            real = os.path.realpath(p)
            if real in seen:
                raise ValueError(f"scene file {p} is listed twice"
                                 + (f" (also as {seen[real]})" if seen[real] != p else "")
                                 + "; give each scene file once")
            seen[real] = p
    if dup:
        s, ps = next(iter(dup.items()))
        raise ValueError(f"scene files {', '.join(ps)} would all write {s}{outputs.FORMATS[fmt]}"
                         "; rename one or run them in separate batches")
    jobs, done, specs = [], [], []
    for p in paths:
        job = Job(os.path.abspath(p), os.path.abspath(
            outputs.output_path(out_dir, os.path.splitext(os.path.basename(p))[0], fmt)),
            fmt, dict(overrides or {}), force)
        try:
            spec = scenefile.load(p)
        except scenefile.SceneFileError as e:
            more = len(e.problems) - 1
            done.append(_result(job, "invalid", e.problems[0] + (
                f" (and {more} more: fastparticles validate {p})" if more else "")))
            continue
        try:  # the overrides' step count, by the rule the file's own [run] passed
            runner.with_overrides(spec.run, **job.overrides)
        except ValueError as e:
            done.append(_result(job, "invalid", str(e)))
            continue
        specs.append((job, spec))
    read = [(path, spec.path) for _, spec in specs for path in runner.inputs(spec)]
    for job, spec in specs:
        try:  # something in the way that even --force does not replace
            runner.check_not_input(job.out, spec)
            runner.check_not_read_by_others(job.out, read)
            outputs.check_target(job.out, fmt, force=True)
        except outputs.OutputRefused as e:
            done.append(_result(job, "failed", str(e)))
            continue
        if os.path.exists(job.out) and not force:
            done.append(_result(job, "skipped", "output exists (use --force to rerun)"))
            continue
        jobs.append(job)
    return jobs, done


def _exit_when_orphaned(parent):
    while True:
        time.sleep(0.25)
        if os.getppid() != parent:
            os._exit(1)


def _worker_init(threads, parent):
    """A worker's start: its thread budget, and dying with the batch process.

    A worker whose batch process is gone must not go on running scenes and
    committing outputs.  On Linux the kernel sends it SIGKILL when the parent
    dies (PR_SET_PDEATHSIG); everywhere a watchdog thread exits the process
    when its parent changes.  SIGTERM and SIGINT keep (or get back) their
    default action, so the worker can be stopped.
    """
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the death signal was set
        os._exit(1)
    threading.Thread(target=_exit_when_orphaned, args=(parent,), daemon=True,
                     name="fastparticles-orphan-watch").start()
    _set_threads(threads)


def _pool(workers, threads):
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(threads, os.getpid()))


def run_local(jobs, workers, fn=run_job):
    """Run ``jobs`` on ``workers`` local processes; returns their results.

    A scene that kills its worker process (a crash, the out-of-memory killer)
    breaks the pool for the scenes running beside it: those are rerun each in
    a fresh process of its own, so the failure is pinned on the right scene.
    The partial outputs of the dead workers are removed (this process started
    and joined them, so it knows they are abandoned).
    """
    if not jobs:
        return []
    workers = max(1, min(workers, len(jobs)))
    threads = max(1, cores() // workers)
    results, broken = [], []
    with _pool(workers, threads) as ex, _stopped_on_interrupt(ex, jobs):
        futures = {ex.submit(fn, job, threads): job for job in jobs}
        pids = _pids(ex)
        for fut in as_completed(futures):
            try:
                results.append(fut.result())
            except BrokenProcessPool:
                broken.append(futures[fut])
            except Exception as e:  # e.g. a result that cannot be sent back
                results.append(_result(futures[fut], "failed", f"{type(e).__name__}: {e}"))
    for job in broken:
        outputs.remove_abandoned(job.out, pids)
        with _pool(1, threads) as ex, _stopped_on_interrupt(ex, [job]):
            try:
                fut = ex.submit(fn, job, threads)
                pids = _pids(ex)
                results.append(fut.result())
            except BrokenProcessPool:
                results.append(_result(job, "failed", "the worker process died (crash or out "
                                                      "of memory)"))
            else:
                pids = set()
        outputs.remove_abandoned(job.out, pids)
    return results


@contextlib.contextmanager
def _stopped_on_interrupt(ex, jobs):
    """On KeyboardInterrupt (SIGINT to this process alone, or Ctrl-C) or any
    other exit by exception: stop the pool ``ex`` now instead of waiting for
    its running scenes (the pool's own exit would wait for them), then remove
    the partial outputs of its workers, which this process has killed and
    joined, and re-raise."""
    try:
        yield
    except BaseException:
        procs = dict(getattr(ex, "_processes", None) or {})
        ex.shutdown(wait=False, cancel_futures=True)
        for p in procs.values():
            p.terminate()  # SIGTERM: the workers keep its default action (they die)
        for p in procs.values():
            p.join(10)
            if p.is_alive():
                p.kill()
                p.join()
        for job in jobs:
            outputs.remove_abandoned(job.out, set(procs))
        raise


def _pids(ex):
    """The worker processes of the pool ``ex`` (all started once jobs are in)."""
    return set(getattr(ex, "_processes", None) or ())


def _dask_task(fn, job, dask_threads_per_host, stop=None):
    from distributed import get_worker
    from distributed.comm import get_address_host

    worker = get_worker()
    busy = dask_threads_per_host.get(get_address_host(worker.address), worker.state.nthreads)
    if stop is None:
        return fn(job, max(1, cores() // max(1, busy)))
    # The batch was interrupted when the file ``stop`` appears (beside the
    # outputs, which the workers see at the same path).  A running task cannot
    # be cancelled from outside, so a watcher raises SystemExit in the task's
    # thread, as a signal does in the CLI (between bytecodes: within one chunk
    # of steps), but not while the task is inside Numba's compiler, where the
    # exception would be swallowed and break the compile: runner.STOP then
    # stops the run at its next frame.  The writer removes its partial.
    done = threading.Event()
    lock = threading.Lock()
    task = threading.get_ident()

    def raise_in_task(exc):
        # exc None clears a pending one.
        ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(task),
                                                   None if exc is None else ctypes.py_object(exc))

    def watch():
        while not done.wait(STOP_POLL):
            if os.path.exists(stop):
                runner.request_stop(130)
                with lock:  # not inside Numba's compiler (runner.in_numba): next poll
                    if not done.is_set() and not runner.in_numba(
                            sys._current_frames().get(task)):
                        raise_in_task(SystemExit)
                        return
    threading.Thread(target=watch, daemon=True, name="fastparticles-dask-stop").start()
    try:
        try:
            return fn(job, max(1, cores() // max(1, busy)))
        finally:
            with lock:  # from here on no SystemExit can arrive from the watcher
                done.set()
                raise_in_task(None)
    except SystemExit:
        return _result(job, "interrupted", "the batch was interrupted")
    finally:
        runner.STOP = None  # the worker's next task starts afresh


#: Seconds between a Dask task's looks for the batch's stop file.
STOP_POLL = 0.5
#: Seconds an interrupted Dask batch waits for its running scenes to stop.
STOP_WAIT = 30.0


def run_dask(jobs, address, fn=run_job, timeout=60):
    """Run ``jobs`` on the Dask distributed scheduler at ``address``.

    The workers must see the scene files and ``--out`` at the same paths (a
    shared file system) and have fastparticles installed.  Start them with
    ``--nthreads 1`` (and ``--nworkers`` per machine): the Numba threads of a
    scene then use the cores, ``cores // (Dask threads on that machine)`` each.
    Interrupted (Ctrl-C), the batch writes a stop file beside the outputs;
    every scene, running or yet to start, stops at its next chunk of steps
    and removes its partial output; the batch waits for them (up to
    ``STOP_WAIT`` seconds), then removes the stop file.
    """
    distributed = outputs.need("distributed", "dask", "--scheduler")
    if not jobs:
        return []
    results = []
    stop = os.path.join(os.path.dirname(jobs[0].out),
                        f".fastparticles-stop-{os.getpid()}-{uuid.uuid4().hex[:12]}")
    with distributed.Client(address, timeout=timeout) as client:
        client.wait_for_workers(1, timeout=timeout)
        per_host = collections.Counter()
        for w in client.scheduler_info()["workers"].values():
            per_host[w["host"]] += w["nthreads"]
        futures = {client.submit(_dask_task, fn, job, dict(per_host), stop, pure=False): job
                   for job in jobs}
        try:
            for fut in distributed.as_completed(futures):
                try:
                    results.append(fut.result())
                except Exception as e:  # the worker died (KilledWorker) or the task was lost
                    results.append(_result(futures[fut], "failed", f"{type(e).__name__}: {e}"))
        except BaseException:
            _stop_dask(distributed, client, list(futures), stop)
            raise
    return results


def _stop_dask(distributed, client, futures, stop):
    """Stop an interrupted Dask batch's scenes (see :func:`run_dask`)."""
    try:
        os.close(os.open(stop, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
    except OSError as e:  # a full disk, say: the interrupt still goes through
        print(f"batch: could not write the stop file {stop} ({e.strerror}); scenes already "
              "running on the workers may run on and commit their outputs", file=sys.stderr)
        client.cancel(futures)
        return
    try:
        distributed.wait(futures, timeout=STOP_WAIT)
    except Exception:  # timed out: the cancel below is all that is left
        pass
    finally:
        client.cancel(futures)
        os.unlink(stop)  # this process made it just now (O_EXCL)


def table(results):
    """The summary table, one line per scene, failures with their reason."""
    rows = [("scene", "status", "particles", "steps", "wall [s]", "output / reason")]
    for r in results:
        rows.append((r["scene"], r["status"], "" if r["particles"] is None else str(r["particles"]),
                     "" if r["steps"] is None else str(r["steps"]),
                     "" if r["wall"] is None else f"{r['wall']:.2f}", r["detail"]))
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row[:5], widths)) + "  " + row[5]
                     for row in rows)


def batch(paths, out_dir, fmt="npz", workers=None, scheduler=None, force=False, overrides=None):
    """Run scene files; returns ``(results, failed)`` in the order of ``paths``.

    Raises ``outputs.OutputRefused`` before anything runs when ``out_dir``
    cannot be created or written, or another batch is writing into it.
    """
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        raise outputs.OutputRefused(f"--out {out_dir}: cannot create the directory: "
                                    f"{e.strerror or e}") from None
    if not os.path.isdir(out_dir):
        raise outputs.OutputRefused(f"--out {out_dir}: is not a directory")
    # One batch per directory: a second one is refused here, before it runs
    # anything (each output also has its own lock, against a run beside it).
    with outputs.lock(os.path.join(out_dir, "fastparticles-batch"),
                      f"--out {out_dir}: another fastparticles batch is writing into this "
                      "directory; wait for it to end or choose another --out"):
        jobs, done = plan(paths, out_dir, fmt, force, overrides)
        if scheduler:
            ran = run_dask(jobs, scheduler)
        else:
            ran = run_local(jobs, workers or cores())
    order = {os.path.basename(p): i for i, p in enumerate(paths)}
    results = sorted(done + ran, key=lambda r: order[r["scene"]])
    return results, sum(r["status"] in ("failed", "invalid") for r in results)
