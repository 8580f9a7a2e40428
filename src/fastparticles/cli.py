"""The ``fastparticles`` command."""

import argparse
import sys
import time

__all__ = ["main"]


def _positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return v


def _parser():
    from .integrators import names

    p = argparse.ArgumentParser(prog="fastparticles",
                                description="Particle-system simulator with Numba kernels.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    r = sub.add_parser("run", help="run the built-in demo scene (a cloth falling in the rain)",
                       description="Run the built-in demo: a pinned cloth dropping onto the "
                                   "ground among raining particles.")
    r.add_argument("--method", choices=names(), help="integrator (default symplectic_euler)")
    r.add_argument("--dt", type=_positive_float, help="time step [s] (default 1e-3)")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--t-end", type=_positive_float, help="end time [s] (default 1.0)")
    g.add_argument("--steps", type=_positive_int, help="number of steps instead of --t-end")
    r.add_argument("--rain", type=_positive_int, default=20_000, help="rain particles (default 20000)")
    sub.add_parser("info", help="versions, threads and the Numba cache directory")
    _add_bench(sub)
    return p


# -- bench work-precision (self-contained block) ------------------------------
def _add_bench(sub):
    b = sub.add_parser("bench", help="benchmarks")
    bsub = b.add_subparsers(dest="bench", metavar="BENCH", required=True)
    wp = bsub.add_parser("work-precision", help="run time against error for every method",
                         description="Sweep dt / tolerance for every method and scipy's "
                                     "solve_ivp on three problems; write work_precision.csv, "
                                     "speedup.csv and work_precision.png to --out.")
    wp.add_argument("--quick", action="store_true", help="short sweeps (a few minutes)")
    wp.add_argument("--out", required=True, metavar="DIR", help="output directory")


def _bench(args):
    try:
        import matplotlib  # noqa: F401
        import scipy  # noqa: F401
    except ImportError as exc:
        print(f"bench work-precision needs scipy and matplotlib ({exc.name} is missing): "
              "pip install 'fastparticles[bench]'", file=sys.stderr)
        return 2
    from .workprecision import run_work_precision

    run_work_precision(args.out, quick=args.quick)
    print(f"wrote {args.out}/work_precision.csv, speedup.csv, work_precision.png")
    return 0


def _run(args):
    from .demo import DEMO_RUN, demo_scene

    method = args.method or DEMO_RUN["method"]
    dt = args.dt or DEMO_RUN["dt"]
    steps = args.steps if args.steps is not None else int(round((args.t_end or DEMO_RUN["t_end"]) / dt))
    scene = demo_scene(rain=args.rain)
    print(f"demo scene: {scene.n} particles, method {method}, dt {dt:g} s, {steps} steps")
    print(scene.plan(method))
    e0 = scene.energy()
    t0 = time.perf_counter()
    scene.step(dt, n=min(steps, 1), method=method)  # loads or compiles the kernels
    t1 = time.perf_counter()
    scene.step(dt, n=steps - min(steps, 1), method=method)
    t2 = time.perf_counter()
    e1 = scene.energy()
    rate = scene.n * (steps - 1) / (t2 - t1) if steps > 1 and t2 > t1 else float("nan")
    print(f"particles          {scene.n}")
    print(f"steps              {steps}")
    print(f"simulated time     {scene.t:.6g} s")
    print(f"wall time          {t2 - t0:.3f} s (first step {t1 - t0:.3f} s: kernel load/compile)")
    print(f"particle-steps/s   {rate:.4g} (steps after the first)")
    print(f"energy start       kinetic {e0.kinetic:.6g} J, potential {e0.potential:.6g} J, "
          f"total {e0.total:.6g} J")
    print(f"energy end         kinetic {e1.kinetic:.6g} J, potential {e1.potential:.6g} J, "
          f"total {e1.total:.6g} J")
    return 0


def _info(args):
    import numba
    import numpy

    from . import __version__
    from ._jit import PARALLEL_MIN

    print(f"fastparticles {__version__}")
    print(f"python {sys.version.split()[0]}, numpy {numpy.__version__}, numba {numba.__version__}")
    print(f"threads {numba.get_num_threads()} (serial kernels below {PARALLEL_MIN} particles)")
    print(f"threading layer {numba.config.THREADING_LAYER}")
    print(f"cache dir {numba.config.CACHE_DIR or '__pycache__ next to the kernels'}")
    return 0


def main(argv=None):
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    return {"run": _run, "info": _info, "bench": _bench}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
