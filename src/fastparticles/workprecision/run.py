"""The driver: every problem at every size, written to CSV, markdown and PNG."""

import csv
import os

from ..methods import names as method_names
from .derivs import DERIVS
from .problems import PROBLEMS, SIZES, problems
from .report import markdown, plot, speedups
from .sweep import FIELDS, run_problem, scipy_name

__all__ = ["run_work_precision", "SCIPY_METHODS"]

SCIPY_METHODS = ("RK45", "DOP853", "BDF", "Radau")


def _write_csv(path, rows, fields):
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def _check_names(given, valid, what):
    bad = [g for g in given if g not in valid]
    if bad:
        raise ValueError(f"{what}: unknown {', '.join(map(repr, bad))}; valid are "
                         f"{', '.join(map(str, valid))}")


def _log_speedups(sp, log):
    log("")
    log("best fastparticles vs best scipy.solve_ivp (Numba derivative / NumPy derivative)")
    for r in sp:
        f = f"{r['fp_method']} {r['fp_seconds']:.3g} s" if r["fp_method"] else "none"
        x = f"{r['speedup']:.3g}x" if r["speedup"] else "-"
        y = f"{r['speedup_numpy']:.3g}x" if r["speedup_numpy"] else "-"
        log(f"  {r['problem']:<16} N={r['n']:<7} error <= {r['error_level']:<8.0e} "
            f"fastparticles {f:<28} speedup {x:<8} vs NumPy derivative {y}")


def run_work_precision(out_dir, quick=False, problem_names=None, methods=None,
                       scipy_methods=None, repeats=None, log=print, sizes=None, budget=None,
                       derivs=DERIVS):
    """Run the benchmark; write ``work_precision.csv``, ``speedup.csv``,
    ``work_precision.md`` and ``work_precision.png`` under ``out_dir``.

    Parameters
    ----------
    out_dir : str or path
        Output directory (created).
    quick : bool
        Shorter sweeps, one repeat, a 5 s budget (the same problem sizes).
    problem_names, methods, scipy_methods : sequence of str, optional
        Subsets (default: all problems, every registered method, and
        scipy's RK45, DOP853, BDF and Radau; Radau not in ``quick``).
    repeats : int, optional
        Timed repeats per point (default 1 quick, 3 full); the minimum is kept.
    sizes : sequence of int, optional
        Particle counts (default 100, 1e3, 1e4, 1e5); each cloth is
        ``round(sqrt(n))`` on a side.
    budget : float, optional
        Seconds [s] per run beyond which a sweep stops (default 5 quick,
        30 full); a method whose coarsest run at a smaller size, scaled by
        N, predicts more is skipped at the larger size.
    derivs : sequence of str
        scipy's derivatives: ``"numba"`` (the scene's plan) and/or
        ``"numpy"`` (plain NumPy).

    Returns
    -------
    list of dict
        One row per run, with the CSV's columns.
    """
    methods = list(method_names()) if methods is None else list(methods)
    scipy_methods = list(SCIPY_METHODS if not quick else SCIPY_METHODS[:3]) \
        if scipy_methods is None else list(scipy_methods)
    sizes = list(SIZES) if sizes is None else [int(n) for n in sizes]
    _check_names(methods, method_names(), "methods")
    _check_names(scipy_methods, SCIPY_METHODS, "scipy_methods")
    _check_names(problem_names or [], PROBLEMS, "problem_names")
    _check_names(derivs, DERIVS, "derivs")
    if not sizes or min(sizes) < 4:
        raise ValueError(f"sizes: need particle counts >= 4, got {sizes}")
    repeats = (1 if quick else 3) if repeats is None else repeats
    budget = (5.0 if quick else 30.0) if budget is None else float(budget)
    scipy_rows = [scipy_name(m, d) for d in derivs for m in scipy_methods]
    os.makedirs(out_dir, exist_ok=True)
    rows, history = [], {}
    for n in sorted(sizes):
        for p in problems(quick, n):
            if problem_names is None or p.name in problem_names:
                rows += run_problem(p, methods, scipy_rows, repeats, log=log, budget=budget,
                                    history=history)
                # rewritten after each problem: a run cut short keeps what it measured
                _write_csv(os.path.join(out_dir, "work_precision.csv"), rows, FIELDS)
    sp = speedups(rows)
    _write_csv(os.path.join(out_dir, "speedup.csv"), sp, list(sp[0]) if sp else ["problem"])
    with open(os.path.join(out_dir, "work_precision.md"), "w") as fh:
        fh.write(markdown(rows))
    _log_speedups(sp, log)
    try:
        plot(rows, os.path.join(out_dir, "work_precision.png"))
    except ImportError:
        log("matplotlib not installed: no plot (pip install fastparticles[bench])")
    return rows
