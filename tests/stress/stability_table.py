"""Measured stability limits of every method against theory.

A pair of unit masses on one undamped spring (``omega^2 = 2 ks / m``, which
the Gershgorin estimate gives exactly) is stepped ``steps`` steps at
``y = omega dt``; the run is *unstable* when its energy grows by more than
``factor`` (or turns non-finite).  The boundary ``y*`` is found by bisection
and compared with the imaginary-axis limit of docs/numerics.md (and with
``scene.stable_dt(method) * omega``).

Run:  python tests/stress/stability_table.py [--steps N] [--markdown]
"""

import argparse
import math
import os
import platform
import subprocess
import warnings

import numpy as np

import fastparticles as fp

THEORY = {"euler": 0.0, "symplectic_euler": 2.0, "midpoint": 0.0, "rk4": 2 * math.sqrt(2),
          "verlet": 2.0, "implicit_euler": math.inf}
METHODS = list(THEORY)  # rk45 chooses its own steps: no fixed-dt map
FACTOR = 10.0


def window(y, steps):
    """Steps in the first and last windows: a few oscillation periods."""
    return int(min(steps // 4, max(8, math.ceil(4 * math.pi / y))))


def growth_factor(method, y):
    """Exact per-step energy factor of a linear oscillator, where the method
    has no stable range (forward Euler 1 + y^2, midpoint 1 + y^4/4)."""
    return {"euler": 1 + y * y, "midpoint": 1 + y**4 / 4}[method]


def expected_boundary(method, steps, factor=FACTOR):
    """The theoretical y* of :func:`boundary`: the imaginary-axis limit for
    methods stable below it; for the slowly unstable ones the y at which the
    late window's energy is ``factor`` times the early one's,
    ``r(y)^(steps - window) = factor``."""
    if method not in ("euler", "midpoint"):
        return THEORY[method]
    lo, hi = 1e-4, 8.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if (steps - window(mid, steps)) * math.log(growth_factor(method, mid)) > math.log(factor):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def pair(ks, m=1.0, stretch=0.01):
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [1.0 + stretch, 0.0, 0.0]], mass=m)
    s.add(fp.Springs([[0, 1]], ks=ks, kd=0.0, rest=1.0))
    return s


def energies(method, ks, y, steps, m=1.0, stretch=0.01):
    """Energy [J] at the start and after each of ``steps`` steps at
    ``omega dt = y``."""
    s = pair(ks, m, stretch)
    omega = math.sqrt(2 * ks / m)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        tr = s.run(steps * (y / omega), dt=y / omega, method=method, record_every=1,
                   record_v=True, check_every=0)
        kin = 0.5 * m * np.sum(tr.v ** 2, axis=(1, 2))
        pot = 0.5 * ks * (np.linalg.norm(tr.x[:, 1] - tr.x[:, 0], axis=1) - 1.0) ** 2
        # (the spring is exactly linear along its axis while the masses do not cross)
    return kin + pot


def unstable(method, ks, y, steps, factor=FACTOR):
    """Energy in the last window over ``factor`` times that of the first
    (maxima over a few periods, so a stable method's bounded oscillation of
    the true energy does not count), or non-finite."""
    e = energies(method, ks, y, steps)
    w = window(y, steps)
    with np.errstate(all="ignore"):
        return not e[-w:].max() <= factor * e[1:w + 1].max()


def boundary(method, ks, steps=2000, y_max=8.0, tol=1e-4):
    """The measured y* = omega dt at which the method turns unstable
    (0: unstable at the smallest y tried; inf: stable up to y_max)."""
    lo, hi = 1e-3, y_max
    if not unstable(method, ks, hi, steps):
        return math.inf
    if unstable(method, ks, lo, steps):
        return 0.0
    while hi - lo > tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not unstable(method, ks, mid, steps) else (lo, mid)
    return 0.5 * (lo + hi)


def machine():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(l.split(":", 1)[1].strip() for l in out.splitlines()
                     if l.startswith("Model name"))
    except Exception:
        model = platform.processor() or "unknown"
    return f"{model}, {os.cpu_count()} cores"


def table(stiffness=(1.0, 1e2, 1e4), steps=2000, tol=1e-4):
    rows = []
    for m in METHODS:
        measured = [boundary(m, ks, steps, tol=tol) for ks in stiffness]
        est = pair(stiffness[0]).stable_dt(m) * math.sqrt(2 * stiffness[0])
        rows.append((m, THEORY[m], expected_boundary(m, steps), est, measured))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    stiff = (1.0, 1e2, 1e4)
    print(f"machine: {machine()}; fastparticles {fp.__version__}; {args.steps} steps per run, "
          "energy growth > 10x counts as unstable")
    print()
    print("| method | theory: omega dt limit | expected 10x-growth y | stable_dt * omega "
          "| measured y*, ks = " + " / ".join(f"{k:g}" for k in stiff) + " N/m |")
    print("|---|---|---|---|---|")
    for m, th, exp, est, meas in table(stiff, args.steps):
        f = lambda v: "stable to y = 8" if math.isinf(v) else f"{v:.4f}"  # noqa: E731
        th_s = {0.0: "0 (unstable for any dt)", math.inf: "none"}.get(th, f"{th:.4f}")
        print(f"| {m} | {th_s} | {f(exp)} | {'inf' if math.isinf(est) else f'{est:.4f}'} | "
              + " / ".join(f(v) for v in meas) + " |")


if __name__ == "__main__":
    main()
