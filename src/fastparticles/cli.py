"""The ``fastparticles`` command.

Each subcommand is one ``@subcommand`` function (its handler) with an
``arguments`` function that adds its options; ``main`` builds the parser from
that table.  Bad input (a scene file, an option) prints what is wrong and how
to fix it, without a traceback (set FASTPARTICLES_TRACEBACK=1 to see one),
and exits with status 2; a run that fails exits with status 1.
"""

import argparse
import contextlib
import os
import re
import sys
import warnings

__all__ = ["main"]

#: name -> (help, arguments(parser), handler(args)), in the order shown by --help.
COMMANDS: dict[str, tuple] = {}


def subcommand(name, help, arguments):
    """Register ``handler(args) -> exit status`` as ``fastparticles NAME``."""
    def register(handler):
        COMMANDS[name] = (help, arguments, handler)
        return handler
    return register


class UsageError(Exception):
    """Bad command-line input: printed, exit status 2."""


# -- option types: argparse adapters over the checks of the API and scene files --
def _checked(check, value, **bounds):
    from . import _checks

    try:
        return getattr(_checks, check)(value, "value", **bounds)
    except (TypeError, ValueError) as e:
        raise argparse.ArgumentTypeError(str(e).partition(": ")[2]) from None


def _positive_float(text):
    """A finite number > 0, as ``_checks.scalar`` checks it."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    return _checked("scalar", v, low=0.0, low_open=True)


def _count(low):
    """An integer >= ``low``, as ``_checks.count`` checks it."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        return _checked("count", v, low=low)
    return parse


def _run_options(p):
    """Options that override a scene file's [run] table (run and batch)."""
    from .methods import names

    p.add_argument("--method", choices=names(), help="integrator (overrides [run] method)")
    p.add_argument("--dt", type=_positive_float, help="time step [s] (overrides [run] dt)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--t-end", type=_positive_float, help="end time [s] (overrides [run])")
    g.add_argument("--steps", type=_count(0), help="number of steps instead of --t-end")
    p.add_argument("--record-every", type=_count(1), metavar="K",
                   help="record a frame every K steps (default: about 100 frames)")
    p.add_argument("--record-v", action="store_true", default=None,
                   help="record velocities too (output key v)")


def _overrides(args):
    return dict(method=args.method, dt=args.dt, t_end=args.t_end, steps=args.steps,
                record_every=args.record_every, record_v=args.record_v)


def _format_option(p, default=None):
    from .outputs import FORMATS
    p.add_argument("--format", choices=list(FORMATS), default=default,
                   help="output format (default: from the --out suffix"
                        + (f", else {default})" if default else ")"))


# -- run -----------------------------------------------------------------------
def _run_arguments(p):
    p.add_argument("scene", nargs="?", metavar="SCENE.toml",
                   help="scene file (default: the built-in demo, a cloth in the rain)")
    p.add_argument("--out", metavar="PATH", help="write the recorded frames here "
                   "(.npz, .h5, or .pvd: a ParaView index plus a folder of .vtu frames "
                   "beside it, PATH without .pvd)")
    _format_option(p)
    p.add_argument("--force", action="store_true",
                   help="replace an existing output (only one that fastparticles wrote)")
    _run_options(p)
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    p.add_argument("--rain", type=_count(0), help="demo only: rain particles (default 20000)")


@subcommand("run", "run a scene file, or the built-in demo", _run_arguments)
def _run(args):
    from . import outputs, runner

    progress = "auto" if args.progress is None else args.progress
    out = args.out
    if out is None and args.format is not None:
        raise UsageError("--format needs --out PATH")
    if args.scene is None:
        return _run_demo(args, progress)
    if args.rain is not None:
        raise UsageError("--rain is for the built-in demo; set particle counts in the scene file")
    spec, settings, report = runner.run_file(args.scene, out, args.format, progress,
                                             args.force, **_overrides(args))
    print(f"scene {args.scene}: method {settings.method}, dt {settings.dt:g} s, "
          f"record every {settings.every()} steps")
    print("\n".join(report.lines()))
    if out is not None:
        print(f"output             {out} ({outputs.format_for(out, args.format)}, "
              f"{report.frames} frames)")
    return 0


def _run_demo(args, progress):
    from . import outputs, runner
    from .demo import DEMO_RUN, demo_scene
    from .scenefile import RunSettings

    settings = runner.with_overrides(RunSettings(**DEMO_RUN), **_overrides(args))
    if args.out is not None:  # before the demo is built and run
        fmt = outputs.format_for(args.out, args.format)
        outputs.check_target(args.out, fmt, args.force)
    scene = demo_scene(rain=20_000 if args.rain is None else args.rain)
    print(f"demo scene: {scene.n} particles, method {settings.method}, dt {settings.dt:g} s, "
          f"{settings.n_steps()} steps")
    print(scene.plan(settings.method))
    if args.out is None:
        report = runner.execute(scene, settings, None, progress, "demo")
    else:
        with outputs.open_writer(fmt, args.out, scene.n, scene.dtype, settings.record_v,
                                 meta={"scene": "demo", "method": settings.method,
                                       "dt": settings.dt}, force=args.force,
                                 mass=scene.mass) as w:
            report = runner.execute(scene, settings, w, progress, "demo")
    print("\n".join(report.lines()))
    return 0


# -- validate --------------------------------------------------------------------
def _validate_arguments(p):
    p.add_argument("scenes", nargs="+", metavar="SCENE.toml", help="scene files to check")


@subcommand("validate", "check scene files without running them", _validate_arguments)
def _validate(args):
    from .scenefile import SceneFileError, check

    bad = 0
    for path in args.scenes:
        try:
            spec = check(path)  # builds the scene too: says ok only where run builds
        except SceneFileError as e:
            print(e, file=sys.stderr)
            bad += 1
            continue
        n = sum(b["size"] for b in spec.particles)
        extra = "".join(f", {what}" for what, there in (
            ("a periodic box" if spec.box and any(spec.box.get("periodic", ())) else "a box",
             spec.box), ("Lennard-Jones pairs", spec.lennard_jones),
            ("sphere contact", spec.contact)) if there)
        print(f"{path}: ok ({n} particles in {len(spec.particles)} blocks, "
              f"{len(spec.planes)} planes{extra}; {spec.run.method}, {spec.run.n_steps()} "
              f"steps of {spec.run.dt:g} s)")
    return 2 if bad else 0


# -- batch ------------------------------------------------------------------------
def _batch_arguments(p):
    p.add_argument("scenes", nargs="+", metavar="SCENE.toml", help="scene files")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory: DIR/<stem>.<ext> per scene")
    _format_option(p, default="npz")
    p.add_argument("--workers", type=_count(1), metavar="N",
                   help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on this Dask distributed scheduler instead of local processes")
    p.add_argument("--force", action="store_true", help="rerun scenes whose output exists")
    _run_options(p)


@subcommand("batch", "run many scene files in parallel", _batch_arguments)
def _batch(args):
    from . import batch

    if args.scheduler and args.workers:
        raise UsageError("--workers is for the local pool; with --scheduler the Dask "
                         "cluster's workers run the scenes")
    results, failed = batch.batch(args.scenes, args.out, args.format, args.workers,
                                  args.scheduler, args.force, _overrides(args))
    print(batch.table(results))
    if failed:
        print(f"{failed} of {len(results)} scenes failed", file=sys.stderr)
    return 1 if failed else 0


# -- render -------------------------------------------------------------------------
def _render_arguments(p):
    p.add_argument("result", metavar="RESULT", help="an output of run or batch")
    p.add_argument("--out", required=True, metavar="FILE.png|FILE.gif")
    p.add_argument("--frame", type=int, default=None,
                   help="frame of a PNG, negative from the end (default: the frame where "
                        "the particles spread most)")
    p.add_argument("--max-frames", type=_count(1), default=120, help="GIF frames at most")
    p.add_argument("--fps", type=_count(1), default=20, help="GIF frames per second")
    p.add_argument("--elev", type=float, default=20.0, help="view elevation [degrees]")
    p.add_argument("--azim", type=float, default=-60.0, help="view azimuth [degrees]")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="frames drawn, on stderr (default: when stderr is a terminal)")


@subcommand("render", "draw a run output as a PNG or an animated GIF", _render_arguments)
def _render(args):
    from .render import render

    if not os.path.exists(args.result):
        raise UsageError(f"{args.result}: no such output")
    render(args.result, args.out, frame=args.frame, max_frames=args.max_frames, fps=args.fps,
           elev=args.elev, azim=args.azim,
           progress="auto" if args.progress is None else args.progress)
    print(f"wrote {args.out}")
    return 0


# -- bench work-precision ------------------------------------------------------------
def _bench_arguments(p):
    bsub = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    wp = bsub.add_parser("work-precision", help="run time against error for every method",
                         description="Sweep dt / tolerance for every method and scipy's "
                                     "solve_ivp on three problems at each size; write "
                                     "work_precision.csv, speedup.csv, work_precision.md and "
                                     "work_precision.png to --out.")
    wp.add_argument("--quick", action="store_true", help="short sweeps (a few minutes)")
    wp.add_argument("--sizes", type=_count(4), nargs="+", default=None, metavar="N",
                    help="particle counts (default: 100 1000 10000 100000)")
    wp.add_argument("--problems", nargs="+", default=None, metavar="NAME",
                    choices=("drag_projectile", "cloth", "stiff_cloth"),
                    help="a subset of drag_projectile, cloth, stiff_cloth (default: all)")
    wp.add_argument("--budget", type=_positive_float, default=None, metavar="SECONDS",
                    help="a sweep stops before a run predicted to take longer "
                         "(default 30; 5 with --quick)")
    wp.add_argument("--out", required=True, metavar="DIR", help="output directory")


@subcommand("bench", "benchmarks: work-precision (run time against error)", _bench_arguments)
def _bench(args):
    try:
        import matplotlib  # noqa: F401
        import scipy  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"bench work-precision needs scipy and matplotlib ({exc.name} is "
                         "missing): pip install 'fastparticles[bench]'") from None
    from .workprecision import run_work_precision

    run_work_precision(args.out, quick=args.quick, sizes=args.sizes,
                       problem_names=args.problems, budget=args.budget)
    print(f"wrote {args.out}/work_precision.csv, speedup.csv, work_precision.md, "
          "work_precision.png")
    return 0


# -- info ------------------------------------------------------------------------------
@subcommand("info", "versions, threads and the Numba cache directory", lambda p: None)
def _info(args):
    import importlib.metadata as md

    import numba
    import numpy

    from . import __version__
    from .threads import thread_info

    print(f"fastparticles {__version__}")
    print(f"python {sys.version.split()[0]}, numpy {numpy.__version__}, numba {numba.__version__}")
    extras = []
    for dist in ("h5py", "meshio", "matplotlib", "tqdm", "distributed"):
        try:
            extras.append(f"{dist} {md.version(dist)}")
        except md.PackageNotFoundError:
            extras.append(f"{dist} (not installed)")
    print("optional " + ", ".join(extras))
    th = thread_info()
    parallel_min = th.get("parallel_min")
    if parallel_min is None:  # until thread_info reports it (threads.py is not the CLI's)
        from ._jit import PARALLEL_MIN as parallel_min
    print(f"threads {th['threads']} of {th['cores']} cores (serial kernels below "
          f"{parallel_min} particles, or each kernel's own measured size; change with "
          "FASTPARTICLES_THREADS, NUMBA_NUM_THREADS or fastparticles.set_threads)")
    print(f"threading layer {th['layer']} (requested: {th['layer_requested']}; change with "
          "NUMBA_THREADING_LAYER=omp|workqueue|tbb)")
    how = "set by fastparticles" if "OMP_WAIT_POLICY" in th["set_by_fastparticles"] else (
        "from the environment" if th["wait_policy"] != "unset" else "the runtime's own")
    print(f"wait policy {th['wait_policy']} ({how}; OMP_WAIT_POLICY=PASSIVE|ACTIVE, "
          "omp layer only)")
    for note in th["notes"]:
        print(f"note: {note}")
    print(f"cache dir {numba.config.CACHE_DIR or '__pycache__ next to the kernels'}")
    return 0


# -- entry point ---------------------------------------------------------------------------
def _parser():
    from . import __version__

    p = argparse.ArgumentParser(prog="fastparticles",
                                description="Particle-system simulator with Numba kernels.")
    p.add_argument("--version", action="version", version=f"fastparticles {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help, arguments, _) in COMMANDS.items():
        arguments(sub.add_parser(name, help=help, description=help))
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A warning as a command-line user reads it: one line, no source line."""
    text = " ".join(str(message).split())
    # The library speaks of its API; here the step is --dt or the file's [run] dt.
    text = re.sub(r"scene\.stable_dt\('(\w+)'\)", r"the stable step estimate for \1", text)
    text = re.sub(r"^dt = ", "the time step (--dt or [run] dt) ", text)
    text = re.sub(r'method="(\w+)"', r"--method \1", text)
    print(f"warning: {text}", file=sys.stderr if file is None else file)


def main(argv=None):
    from .outputs import MissingExtra, OutputError, OutputRefused
    from .runner import RunFailed
    from .scenefile import SceneFileError

    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    shown, warnings.showwarning = warnings.showwarning, _show_warning
    from . import runner
    stops = runner.stop_on_signals() if args.command == "run" else contextlib.nullcontext()
    try:
        with stops:
            return COMMANDS[args.command][2](args)
    except (SceneFileError, MissingExtra) as e:
        print(e, file=sys.stderr)
        return 2
    except (UsageError, ValueError, OutputRefused) as e:
        if os.environ.get("FASTPARTICLES_TRACEBACK"):
            raise
        print(f"fastparticles {args.command}: error: {e}", file=sys.stderr)
        return 2
    except RunFailed as e:
        print(f"fastparticles {args.command}: run failed: {e}", file=sys.stderr)
        return 1
    except OutputError as e:
        print(f"fastparticles {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:
        if e.code == 130:  # Ctrl-C that arrived while Numba compiled (runner.STOP)
            print("interrupted", file=sys.stderr)
        raise
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    sys.exit(main())
