"""Run a scene for the command line: record frames, show progress, report.

Only the public Scene API is used (``run``, ``energy``, ``x``, ``v``, ``t``).
The run goes one record interval at a time, each a ``scene.run`` to the
interval's end, so fixed-step methods take exactly ``steps`` steps and an
adaptive method lands on every record time.  The intervals depend only on
the settings, never on whether a progress bar is shown.
"""

import contextlib
import dataclasses
import math
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from .errors import InstabilityError
from .methods import step_time

__all__ = ["RunFailed", "Report", "execute", "progress_bar"]


class RunFailed(RuntimeError):
    """A run could not finish (blow-up, non-finite state); the message says why."""


@dataclass
class Report:
    """What a run did: particles, steps, simulated and wall time [s], energies."""

    particles: int
    steps: int
    t: float
    wall: float
    first_wall: float
    rate: float
    energy_start: tuple
    energy_end: tuple
    frames: int

    def lines(self):
        from .threads import report_line

        e0, e1 = self.energy_start, self.energy_end
        return [
            f"particles          {self.particles}",
            f"steps              {self.steps}",
            f"simulated time     {self.t:.6g} s",
            f"wall time          {self.wall:.3f} s (first record interval {self.first_wall:.3f} s:"
            " includes kernel load/compile)",
            f"particle-steps/s   {_rate(self.rate)}",
            f"frames recorded    {self.frames}",
            f"energy start       kinetic {e0[0]:.6g} J, potential {e0[1]:.6g} J, "
            f"total {e0[2]:.6g} J",
            f"energy end         kinetic {e1[0]:.6g} J, potential {e1[1]:.6g} J, "
            f"total {e1[2]:.6g} J",
            report_line(),
        ]


def _rate(rate):
    # A run of one record interval (or none) has no steady-state rate to show.
    if not (rate > 0 and math.isfinite(rate)):
        return "n/a (the run is too short to measure it)"
    return f"{rate:.4g} (after the first record interval)"


def _for_the_run(message):
    """An integrator's message, said of the whole run rather than of one call."""
    message = re.sub(r"between step \d+ and step \d+ of this call \(t = (\S+) \.\. (\S+) s\)",
                     r"between t = \1 s and t = \2 s", message)
    message = re.sub(r"The scene is left at the last good state: step \d+, t = \S+ s\. ?", "",
                     message)
    message = re.sub(r'method="(\w+)"', r"--method \1", message)
    # The fix's dt is the --dt option (or the file's run.dt).
    message = re.sub(r"(Fix: a smaller|e\.g\.|with) dt\b", r"\1 --dt", message)
    message = message.replace("--dt = ", "--dt ")
    return message.replace("this call", "the run")


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def progress_bar(total, show, desc="run"):
    """A tqdm bar on stderr when ``show`` (True: required, "auto": on a terminal)."""
    if show == "auto":
        show = sys.stderr.isatty()
        if show:
            try:
                import tqdm  # noqa: F401
            except ImportError:
                return _NoBar()
    if not show:
        return _NoBar()
    from .outputs import need
    tqdm = need("tqdm", "progress", "--progress")
    return tqdm.tqdm(total=total, desc=desc, unit="step", file=sys.stderr, dynamic_ncols=True)


#: Exit status a signal handler asked for (``request_stop``), or None.
STOP = None


def request_stop(status):
    """Ask the run in progress to stop at its next recorded frame with exit
    ``status``.  The CLI's signal handlers raise at once where they may, but
    not while Numba is compiling (:func:`in_numba`): this flag makes the run
    stop all the same."""
    global STOP
    STOP = status


def in_numba(frame):
    """Whether Numba or llvmlite code is on the stack below ``frame``.

    A signal handler runs between two bytecodes of whatever Python code is
    running, which includes Numba's compiler and llvmlite's ctypes callbacks
    (LLVM hands each compiled object, and each object loaded from the cache,
    to Python through them).  An exception raised there cannot propagate: it
    is swallowed, and Numba is left without its compiled object (the run
    failed with "no compiled object yet") or LLVM with a half-filled buffer.
    So the CLI's signal handlers and the Dask batch's stop watcher raise only
    outside that code; inside it they leave the stop to :data:`STOP`, which
    ends the run at its next frame.
    """
    while frame is not None:
        name = frame.f_globals.get("__name__") or ""
        if name.split(".", 1)[0] in ("numba", "llvmlite"):
            return True
        frame = frame.f_back
    return False


@contextlib.contextmanager
def stop_on_signals():
    """SIGTERM and Ctrl-C end a run cleanly: the writers remove their
    partial and lock on the way out (exit 143 for SIGTERM, as ``timeout``
    expects; 130 for Ctrl-C).  In the main thread only (batch workers keep
    SIG_DFL); Ctrl-C only where SIGINT has Python's default handler (not
    where the caller ignores or handles it).  The previous handlers come
    back on exit."""
    global STOP
    STOP = None  # a stop asked of an earlier in-process call does not carry over
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminated(signum, frame):
        request_stop(128 + signum)  # the run stops at its next frame ...
        if not in_numba(frame):  # ... or now, where an exception can propagate
            raise SystemExit(128 + signum)

    def interrupted(signum, frame):
        request_stop(130)
        if not in_numba(frame):
            raise KeyboardInterrupt

    unraisable = sys.unraisablehook

    def quiet_stop(info):
        # A SystemExit raised inside some other library's ctypes callback
        # cannot propagate; STOP carries it to the next frame, so Python's
        # "Exception ignored ... Traceback" report of it is noise to the user.
        if not isinstance(info.exc_value, SystemExit):
            unraisable(info)
    term = signal.signal(signal.SIGTERM, terminated)
    intr = (signal.signal(signal.SIGINT, interrupted)
            if signal.getsignal(signal.SIGINT) is signal.default_int_handler else None)
    sys.unraisablehook = quiet_stop
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, term)
        if intr is not None:
            signal.signal(signal.SIGINT, intr)
        sys.unraisablehook = unraisable


def execute(scene, settings, writer=None, progress=False, desc="run"):
    """Run ``scene`` as ``settings`` say, writing frames to ``writer``.

    Returns a :class:`Report`; raises :class:`RunFailed` when the state
    blows up (the writer, used as a context manager, then discards its file).
    """
    tol = {k: getattr(settings, k) for k in ("rtol", "atol") if getattr(settings, k) is not None}
    steps, every, dt = settings.n_steps(), settings.every(), settings.dt
    t0, n = scene.t, scene.n
    t_stop = t0 + (settings.t_end if settings.t_end is not None else steps * dt)
    e0 = tuple(scene.energy())
    bar = progress_bar(steps, progress, desc)
    frames = 0

    def record():
        nonlocal frames
        if STOP is not None:
            raise SystemExit(STOP)  # the writers' cleanup runs on the way out
        x = scene.x
        if not np.all(np.isfinite(x)) or not np.all(np.isfinite(scene.v)):
            raise RunFailed(f"the state became non-finite by t = {scene.t:.6g} s: the scene is "
                            f"unstable with {settings.method} at dt = {dt:g}; use a smaller "
                            "--dt or a more stable --method")
        if writer is not None:
            writer.write(scene.t, x, scene.v if settings.record_v else None)
        frames += 1

    done = taken = 0
    start = time.perf_counter()
    first = None
    try:
        record()
        while done < steps:
            c = min(every, steps - done)
            # Interval ends t0 + k dt (no drift); the last is t_end itself.
            end = step_time(t0, t_stop, dt, done + c, steps)
            traj = scene.run(end, dt=dt, method=settings.method, **tol)
            done += c
            taken += traj.steps
            record()
            bar.update(c)
            if first is None:
                first = time.perf_counter()
    except InstabilityError as e:
        # The message's fix names the methods and --dt that would work.
        raise RunFailed(f"unstable at t = {scene.t:.6g} s: {_for_the_run(str(e))}") from None
    finally:
        bar.close()
    end = time.perf_counter()
    first = end if first is None else first
    rest = taken - min(every, steps)
    rate = n * rest / (end - first) if rest > 0 and end > first else math.nan
    return Report(particles=n, steps=taken, t=scene.t, wall=end - start, first_wall=first - start,
                  rate=rate, energy_start=e0, energy_end=tuple(scene.energy()), frames=frames)


def with_overrides(settings, **overrides):
    """``settings`` with the given (non-None) command-line values in place.

    ``t_end`` and ``steps`` replace each other: giving one drops the file's other.
    The result's step count is checked by the rule the scene file's own
    [run] is checked by (:meth:`RunSettings.n_steps`): a ``ValueError``
    naming the options given, before anything is built.
    """
    values = {k: v for k, v in overrides.items() if v is not None}
    if "t_end" in values and "steps" in values:
        raise ValueError("--t-end and --steps: give one of them, not both")
    if "t_end" in values:
        values["steps"] = None
    elif "steps" in values:
        values["t_end"] = None
    out = dataclasses.replace(settings, **values)
    try:
        out.n_steps()
    except ValueError as e:
        given = [f"--{k.replace('_', '-')}" for k in ("steps", "dt", "t_end")
                 if overrides.get(k) is not None]
        if out.steps is not None:  # "steps: ..." from --steps or the file's steps
            where = "--steps" if "--steps" in given else "run.steps"
            raise ValueError(f"{where}: {str(e).split(': ', 1)[1]}") from None
        where = " and ".join(given) or "run.dt/run.t_end"
        raise ValueError(f"{where}: {e}") from None
    return out


def inputs(spec):
    """The files a scene reads: the scene file and its ``kind = "file"`` files."""
    import os

    base = os.path.dirname(os.path.abspath(spec.path))
    return [spec.path, *(os.path.join(base, b["path"]) for b in spec.particles
                         if b.get("kind") == "file")]


def check_not_input(out, spec):
    """Refuse an output ``out`` that is one of the scene's own inputs.

    The same file (inode), symlinks resolved, as the scene file or a file it
    references: writing it would destroy the input (with ``--force``, or a
    file written by fastparticles that a scene reads back).  Raises
    ``outputs.OutputRefused`` before anything is built or written.
    """
    import os

    from .outputs import OutputRefused

    for i, path in enumerate(inputs(spec)):
        try:
            same = os.path.samefile(out, path)
        except (OSError, ValueError):  # out does not exist yet: it is no input
            same = False
        if same:
            what = "the scene file" if i == 0 else f"a file the scene reads ({path})"
            raise OutputRefused(f"--out {out}: is {what}; writing it would destroy the "
                                "input: choose another --out")


def check_not_read_by_others(out, read):
    """Refuse an output ``out`` that another scene of a batch reads: ``read``
    lists ``(path, scene file)`` for every file of every scene (:func:`inputs`);
    the scenes run at once, so one would replace the file while another reads
    it, or read a half-run result.  Raises ``outputs.OutputRefused``."""
    import os

    from .outputs import OutputRefused

    real = os.path.realpath(out)
    for path, scene in read:
        try:
            same = os.path.samefile(out, path)
        except (OSError, ValueError):
            same = real == os.path.realpath(path)
        if same:
            raise OutputRefused(
                f"{out}: {scene} reads this file ({path}); the batch would replace it while "
                "that scene runs: use another output directory, or copy the file first")


def run_file(path, out=None, fmt=None, progress=False, force=False, **overrides):
    """Load, check, build and run the scene file ``path``; write ``out`` if given.

    Returns ``(spec, settings, report)``.  Raises ``SceneFileError`` for a
    bad file and ``outputs.OutputRefused`` for an ``out`` that cannot be
    written or exists (unless ``force``): nothing has run then.  Raises
    ``RunFailed`` when the run fails and ``outputs.OutputError`` when writing
    fails (nothing is left under ``out``).
    """
    from . import outputs, scenefile

    spec = scenefile.load(path)
    settings = with_overrides(spec.run, **overrides)
    if out is not None:
        fmt = outputs.format_for(out, fmt)
        check_not_input(out, spec)
        outputs.check_target(out, fmt, force)  # before building: the writer checks again
    scene, springs = scenefile.build(spec)  # a SceneFileError names the file and the key
    if out is None:
        try:
            return spec, settings, execute(scene, settings, None, progress, spec.stem)
        except RunFailed as e:
            raise RunFailed(f"{path}: {e}") from None
    meta = {"scene": str(path), "method": settings.method, "dt": settings.dt,
            "steps": settings.n_steps(), "record_every": settings.every(),
            "dtype": spec.scene["dtype"]}
    try:
        with outputs.open_writer(fmt, out, scene.n, scene.dtype, settings.record_v,
                                 springs, meta, force, mass=scene.mass,
                                 radius=scene.radius if scene.radius.any() else None) as writer:
            report = execute(scene, settings, writer, progress, spec.stem)
    except RunFailed as e:
        raise RunFailed(f"{path}: {e}") from None
    return spec, settings, report
