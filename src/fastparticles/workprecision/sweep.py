"""Timed runs of one problem: every method over its sweep.

Time: warm wall time, the minimum of repeats (a run over 1 s is not
repeated), the scene or right-hand side built beforehand; the first call's
time (JIT compile or cache load) goes in its own column.  A sweep runs
coarse to fine and stops before a run that it predicts (from the growth of
the last two) to take longer than the budget; a scipy run is stopped at
twice the budget (status ``over budget``).
"""

import time
import warnings

import numpy as np

from ..errors import InstabilityError
from ..methods import get
from .derivs import OverBudget, numpy_rhs_for, reference, rhs_for, sparsity, with_deadline, y0_of

__all__ = ["run_problem", "scipy_name", "parse_scipy", "FIELDS"]

FIELDS = ("problem", "method", "param_name", "param", "error", "seconds", "steps",
          "compile_seconds", "status", "n", "deriv", "reference")
REPEAT_UNDER = 1.0  # [s]: runs longer than this are timed once


def scipy_name(method, deriv):
    """Row name of a scipy method: ``scipy-RK45`` (Numba derivative) or
    ``scipy-RK45/numpy`` (the NumPy one)."""
    return f"scipy-{method}" + ("" if deriv == "numba" else f"/{deriv}")


def parse_scipy(name):
    """``(solve_ivp method, derivative kind)`` of a scipy row name."""
    method, _, deriv = name[6:].partition("/")
    return method, deriv or "numba"


def _run_fp(problem, method, param, repeats):
    best, steps, x = np.inf, 0, None
    adaptive = get(method).adaptive
    for _ in range(repeats):
        s = problem.build()
        s.plan(method)  # build the plan outside the timing
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):
            if adaptive:
                tr = s.run(problem.t_end, method=method, rtol=param, atol=param / 100)
            else:
                tr = s.run(problem.t_end, dt=param, method=method)
        best = min(best, time.perf_counter() - t0)
        steps, x = tr.steps, s.x.copy()
        if best > REPEAT_UNDER:
            break
    return x, best, steps


def _run_scipy(problem, name, rtol, repeats, deadline):
    from scipy.integrate import solve_ivp

    method, deriv = parse_scipy(name)
    best, steps, x = np.inf, 0, None
    for _ in range(repeats):
        s = problem.build()
        rhs = (rhs_for if deriv == "numba" else numpy_rhs_for)(s)
        y0 = y0_of(s)
        kw = {"jac_sparsity": sparsity(s)} if method in ("BDF", "Radau") else {}
        rhs(0.0, y0)
        rhs = with_deadline(rhs, deadline)
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):
            sol = solve_ivp(rhs, (0.0, problem.t_end), y0, method=method, rtol=rtol,
                            atol=rtol / 100, **kw)
        best = min(best, time.perf_counter() - t0)
        steps = sol.t.size - 1
        x = sol.y[:, -1].reshape(6, s.n)[:3].T.copy() if sol.success else None
        if best > REPEAT_UNDER:
            break
    return x, best, steps


def _first_call(problem, method):
    """Seconds of the first short run in this process: Numba compiles (or
    loads from its cache) every kernel the method needs.  A method that
    refuses the scene raises here (ValueError)."""
    s = problem.build()
    t0 = time.perf_counter()
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if get(method).adaptive:
            s.run(problem.t_end * 1e-3, method=method)
        else:
            s.step(problem.t_end * 1e-3, n=2, method=method)
    return time.perf_counter() - t0


def _one(problem, method, p, repeats, x_ref, budget):
    """``(error, seconds, steps, status)`` of one run; exceptions recorded."""
    try:
        with warnings.catch_warnings():  # StabilityWarning: the sweep crosses the limit on purpose
            warnings.simplefilter("ignore")
            if method.startswith("scipy-"):
                x, sec, steps = _run_scipy(problem, method, p, repeats, 2 * budget)
            else:
                x, sec, steps = _run_fp(problem, method, p, repeats)
    except OverBudget as exc:
        return np.nan, 2 * budget, 0, f"over budget: {exc}"
    except InstabilityError as exc:  # the guard stopped a blow-up
        return np.nan, np.nan, 0, f"unstable: {exc}".replace("\n", " ")[:200]
    except Exception as exc:  # recorded, not hidden
        return np.nan, np.nan, 0, f"error: {type(exc).__name__}: {exc}".replace("\n", " ")[:200]
    err = float(np.abs(x - x_ref).max()) if x is not None else np.nan
    return err, sec, steps, "ok" if np.isfinite(err) and err < 1e3 else "unstable"


def _predicted(times):
    """The next run's time from the last two timed runs of a sweep (x2
    after one; runs that raised have no time and are left out)."""
    t = [x for x in times if np.isfinite(x)]
    if not t:
        return 0.0
    if len(t) < 2:
        return 2 * t[-1]
    return t[-1] * max(t[-1] / max(t[-2], 1e-9), 1.0)


def _skip_row(base, why, log):
    row = dict(base, param=np.nan, error=np.nan, seconds=np.nan, steps=0,
               status=f"skipped: {why}".replace("\n", " ")[:300])
    log(f"{base['problem']:<16} {base['method']:<17} {row['status']}")
    return row


def _too_slow(history, problem, method, budget):
    """Why ``method`` is not run at this size: its coarsest run at a smaller
    size, scaled by the particle count, predicts more than ``budget``."""
    n0, t0 = history.get((problem.name, method), (None, 0.0))
    if n0 and t0 * problem.n / n0 > budget:
        return (f"its coarsest run took {t0:.3g} s at N = {n0}: predicted "
                f"{t0 * problem.n / n0:.3g} s here, over the {budget:g} s budget")
    return None


def run_problem(problem, methods, scipy_rows, repeats=1, log=print, budget=30.0, history=None):
    """Rows (dicts with FIELDS) for one problem: every fastparticles method
    in ``methods`` and every scipy row name in ``scipy_rows``.  A method that
    refuses the scene gets one row with status ``skipped: <its message>``;
    so does one that ``history`` (``(problem, method) -> (n, seconds)`` of
    the coarsest run at a smaller size, updated here) predicts over budget."""
    history = {} if history is None else history
    t0 = time.perf_counter()
    x_ref, how = reference(problem)
    log(f"{problem.name} N={problem.n}: reference {how} ({time.perf_counter() - t0:.1f} s)")
    rows = []
    for method in list(methods) + list(scipy_rows):
        pname, params = problem.params(method)
        base = dict(problem=problem.name, method=method, param_name=pname, n=problem.n,
                    deriv=parse_scipy(method)[1] if method.startswith("scipy-") else "",
                    reference=how, compile_seconds="")
        why = _too_slow(history, problem, method, budget)
        if why:
            rows.append(_skip_row(base, why, log))
            continue
        if not method.startswith("scipy-"):
            try:
                base["compile_seconds"] = _first_call(problem, method)
            except Exception as exc:  # a refusal (ValueError ..): shown, the run goes on
                msg = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
                rows.append(_skip_row(base, msg, log))
                continue
        times = []
        for p in params:
            if times and _predicted(times) > budget:
                break
            err, sec, steps, status = _one(problem, method, p, repeats, x_ref, budget)
            row = dict(base, param=p, error=err, seconds=sec, steps=steps, status=status)
            rows.append(row)
            log(_fmt(row))
            times.append(sec)
            if len(times) == 1 and np.isfinite(sec):
                history[problem.name, method] = (problem.n, sec)
            if status.startswith("over budget"):
                break
    return rows


def _fmt(r):
    comp = f"{r['compile_seconds']:.2f}" if r["compile_seconds"] != "" else "-"
    return (f"{r['problem']:<16} {r['method']:<17} {r['param_name']}={r['param']:<10.3g} "
            f"error {r['error']:<10.3g} time {r['seconds']:<10.4g} steps {r['steps']:<7} "
            f"first-call {comp:<6} {r['status']}")
