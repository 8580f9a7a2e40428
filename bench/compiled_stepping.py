"""Compiled fixed-step chunks against the Python-driven steps on the bench
cloth (``python -m bench.compiled_stepping --sizes 1e4 1e5``): per method
and size the best of several calls of each path, interleaved in one process,
and the serial and parallel copies of the compiled loop forced in turn.
Checks that every path gives the same bits before timing."""

import argparse
import os
import time

import numpy as np

from fastparticles import _jit
from fastparticles import plan as fplan

from . import scenes

PATHS = ("python", "compiled", "compiled-serial", "compiled-parallel")


def _set(path):
    fplan.COMPILED = path != "python"
    _jit.FORCE = {"compiled-serial": "serial", "compiled-parallel": "parallel"}.get(path)


def measure(n, method, steps, repeats, dtype=np.float64):
    """``{path: particle-steps/s}`` (best of ``repeats``) for one size."""
    made = {p: scenes.cloth(n, dtype) for p in PATHS}
    best = dict.fromkeys(PATHS, np.inf)
    try:
        for p in PATHS:  # warm (compile or load) and check the bits
            _set(p)
            made[p].step(scenes.CLOTH_DT, steps, method=method)
        ref = made["python"]
        for p in PATHS:
            assert np.array_equal(made[p].x, ref.x) and np.array_equal(made[p].v, ref.v), p
        for _ in range(repeats):
            for p in PATHS:
                _set(p)
                t = time.perf_counter()
                made[p].step(scenes.CLOTH_DT, steps, method=method)
                best[p] = min(best[p], time.perf_counter() - t)
    finally:
        _set("compiled")
        _jit.FORCE = None
    return {p: made[p].n * steps / best[p] for p in PATHS}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e4, 1e5])
    ap.add_argument("--methods", nargs="+", default=["rk4", "verlet", "midpoint",
                                                      "symplectic_euler"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    args = ap.parse_args(argv)
    print(f"load {os.getloadavg()[0]:.1f}, {os.cpu_count()} cpus")
    print("N method " + " ".join(f"{p:>18}" for p in PATHS) + "  (M particle-steps/s)")
    for n in (int(s) for s in args.sizes):
        steps = max(4, min(100, 2 * 10**6 // n))
        for m in args.methods:
            r = measure(n, m, steps, args.repeats, np.dtype(args.dtype))
            print(f"{n} {m} " + " ".join(f"{r[p] / 1e6:18.2f}" for p in PATHS)
                  + f"  x{r['compiled'] / r['python']:.2f}", flush=True)
    print(f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
