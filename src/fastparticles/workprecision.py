"""Work-precision benchmark: run time against error, for every method.

``fastparticles bench work-precision [--quick] --out DIR`` calls
:func:`run_work_precision`.  Three problems, each at N >= 1000 particles in
the full run:

- ``drag_projectile``: independent particles under gravity and linear drag;
  reference: the closed form.
- ``cloth``: a 32 x 32 cloth pinned at two corners, damped springs, under
  gravity; reference: scipy's DOP853 at rtol = atol = 1e-13.
- ``stiff_cloth``: a 32 x 32 cloth hanging from its top row and swinging,
  with stiff, strongly damped springs (omega_max dt >> 2 for the steps that
  its slow motion would allow); reference: the same.

Fixed-step methods sweep ``dt``; ``rk45`` and the scipy solvers sweep the
tolerance (``atol = rtol / 100``).  scipy's ``solve_ivp`` gets the same
derivative routine (the Numba plan) and, for its implicit methods, the
Jacobian's sparsity pattern.  Error: the largest position error at the end
time [m].  Time: warm wall time, the minimum of repeats, the scene or
right-hand side built beforehand; the first call's time (JIT compile or
cache load) goes in its own column.  Runs that blow up are recorded with
status ``unstable``, not dropped.
"""

import csv
import os
import time

import numpy as np

from . import builders
from .forces import Drag, Gravity, Springs
from .methods import names as method_names
from .scene import Scene, model_of

__all__ = ["run_work_precision", "PROBLEMS"]

G = (0.0, 0.0, -9.81)
SCIPY_METHODS = ("RK45", "DOP853", "BDF", "Radau")
FIELDS = ("problem", "method", "param_name", "param", "error", "seconds", "steps",
          "compile_seconds", "status", "n")


class Problem:
    """A benchmark problem: a scene builder, an end time and sweeps."""

    def __init__(self, name, build, t_end, dts, rtols, implicit_dts=None, exact=None):
        self.name = name
        self.build = build
        self.t_end = t_end
        self.dts = dts
        self.rtols = rtols
        self.implicit_dts = implicit_dts or dts
        self.exact = exact

    def params(self, method):
        if method == "rk45" or method.startswith("scipy-"):
            return "rtol", self.rtols
        if method == "implicit_euler":
            return "dt", self.implicit_dts
        return "dt", self.dts


# -- problems ------------------------------------------------------------------
def _drag(n, k=0.5, m=1.0):
    rng = np.random.default_rng(0)
    x0 = rng.uniform(-1, 1, (n, 3))
    v0 = rng.uniform(-5, 5, (n, 3))

    def build():
        s = Scene()
        s.add_particles(x0, v=v0, mass=m)
        s.add(Gravity(G))
        s.add(Drag(k))
        return s

    def exact(t):
        tau = m / k
        vinf = tau * np.array(G)
        return x0 + vinf * t + tau * (v0 - vinf) * (1 - np.exp(-t / tau))

    return build, exact


def _cloth(side, ks, kd, m, spacing, hanging=False):
    """A cloth of side x side particles with structural and shear springs at
    their rest lengths plus a little noise.  Lying flat, pinned at two
    corners; or ``hanging`` in the x-z plane from its whole top row, swinging
    (a tensioned sheet: no buckling, so errors converge cleanly)."""
    x, st, sh, corners = builders.cloth((side, side), spacing, origin=(0.0, 0.0, 1.0))
    rng = np.random.default_rng(1)
    x = x + rng.normal(scale=0.05 * spacing, size=x.shape)  # excite every mode a little
    v = np.zeros_like(x)
    pins = corners[:2]
    if hanging:
        x = x[:, [0, 2, 1]] * [1, 1, -1] + [0, 0, 1]  # grid y -> depth below z = 1
        depth = 1 - x[:, 2]
        v[:, 1] = 2.0 * depth  # a sideways swing
        pins = np.flatnonzero(np.arange(side * side) % side == 0)
    rest = spacing * np.concatenate([np.ones(len(st)), np.full(len(sh), np.sqrt(2))])

    def build():
        s = Scene()
        s.add_particles(x, v=v, mass=m)
        s.add(Gravity(G))
        s.add(Springs(np.concatenate([st, sh]), ks=ks, kd=kd, rest=rest))
        s.pin(pins)
        return s

    return build


def problems(quick=False):
    """The benchmark problems; ``quick`` shortens the sweeps (same sizes)."""
    side = 32  # 1024 particles
    n_drag = 1024

    def sweep(t_end, lo, hi):  # dt = t_end / 2^k for steps 2^lo .. 2^hi
        ks = range(lo, hi + 1, 2 if quick else 1)
        return [t_end / 2 ** k for k in ks]

    rt = [1e-3, 1e-5, 1e-7, 1e-9] if quick else [10.0 ** -k for k in range(3, 12)]
    drag_build, drag_exact = _drag(n_drag)
    out = [
        Problem("drag_projectile", drag_build, 2.0, sweep(2.0, 3, 13 if not quick else 11),
                rt, exact=drag_exact),
        # omega_max ~ 2 sqrt(4 ks / m) = 566 rad/s: explicit dt < 3.5e-3
        Problem("cloth", _cloth(side, ks=20.0, kd=0.002, m=0.001, spacing=0.03), 0.5,
                sweep(0.5, 7, 13 if not quick else 11), rt,
                implicit_dts=sweep(0.5, 4, 12 if not quick else 10)),
        # hanging from its top row; omega_max ~ 12650 rad/s, damping rates
        # ~ 16 kd / m = 16000 1/s: explicit dt < ~1.7e-4.  Short: the swinging
        # sheet's free edge amplifies differences ~1e3-fold by t = 0.2 s.
        Problem("stiff_cloth", _cloth(side, ks=1e4, kd=1.0, m=0.001, spacing=0.03,
                                      hanging=True), 0.05,
                sweep(0.05, 8, 12), rt[:3] if quick else rt[:7],
                implicit_dts=sweep(0.05, 2, 10 if not quick else 8)),
    ]
    return out


PROBLEMS = ("drag_projectile", "cloth", "stiff_cloth")


# -- running ---------------------------------------------------------------------
def _rhs_for(scene):
    """scipy's view of a scene: ``y = [xs; vs]`` flattened (6N,), with the
    scene's own Numba derivative."""
    plan = scene.plan("rk4")
    n = scene.n
    f = np.zeros((3, n))

    def rhs(t, y):
        y = np.ascontiguousarray(y).reshape(6, n)
        dy = np.empty((6, n))
        dy[:3] = y[3:]
        plan.derivative(y[:3], y[3:], t, f, dy[3:])
        return dy.reshape(-1)

    return rhs


def _sparsity(scene):
    """Sparsity of d(rhs)/dy for y = [xs; vs] (6, N) flattened."""
    from scipy import sparse

    n = scene.n
    ab = [p for p, *_ in model_of(scene).springs]  # each set's (M, 2) pairs
    ab = np.concatenate(ab) if ab else np.zeros((0, 2), np.int64)
    pairs = np.concatenate([ab, ab[:, ::-1], np.stack([np.arange(n)] * 2, 1)])
    rows, cols = [], []
    idx = np.arange(n)
    for d in range(3):  # dx_d,i / dv_d,i
        rows.append(d * n + idx)
        cols.append((3 + d) * n + idx)
    for d in range(3):  # dv_d,i / d(x, v)_e,j for j a neighbour (or i)
        for e in range(6):
            rows.append((3 + d) * n + pairs[:, 0])
            cols.append(e * n + pairs[:, 1])
    r, c = np.concatenate(rows), np.concatenate(cols)
    return sparse.csr_matrix((np.ones(r.size), (r, c)), shape=(6 * n, 6 * n))


def _y0(scene):
    return np.concatenate([scene.x.T.ravel(), scene.v.T.ravel()])


def reference(problem):
    """End positions (N, 3): closed form, or scipy DOP853 at 1e-13."""
    if problem.exact is not None:
        return problem.exact(problem.t_end)
    from scipy.integrate import solve_ivp

    s = problem.build()
    sol = solve_ivp(_rhs_for(s), (0.0, problem.t_end), _y0(s), method="DOP853",
                    rtol=1e-13, atol=1e-13)
    if not sol.success:
        raise RuntimeError(f"{problem.name}: reference solve failed: {sol.message}")
    return sol.y[:, -1].reshape(6, s.n)[:3].T.copy()


def _run_fp(problem, method, param, repeats):
    best, steps, x = np.inf, 0, None
    for _ in range(repeats):
        s = problem.build()
        s.plan(method)  # build the plan outside the timing
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):
            if method == "rk45":
                tr = s.run(problem.t_end, method=method, rtol=param, atol=param / 100)
            else:
                tr = s.run(problem.t_end, dt=param, method=method)
        best = min(best, time.perf_counter() - t0)
        steps, x = tr.steps, s.x.copy()
    return x, best, steps


def _run_scipy(problem, method, rtol, repeats):
    from scipy.integrate import solve_ivp

    best, steps, x = np.inf, 0, None
    for _ in range(repeats):
        s = problem.build()
        rhs = _rhs_for(s)
        y0 = _y0(s)
        kw = {"jac_sparsity": _sparsity(s)} if method in ("BDF", "Radau") else {}
        rhs(0.0, y0)
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):
            sol = solve_ivp(rhs, (0.0, problem.t_end), y0, method=method, rtol=rtol,
                            atol=rtol / 100, **kw)
        best = min(best, time.perf_counter() - t0)
        steps = sol.t.size - 1
        x = sol.y[:, -1].reshape(6, s.n)[:3].T.copy() if sol.success else None
    return x, best, steps


def _first_call(problem, method):
    """Seconds of the first short run in this process: Numba compiles (or
    loads from its cache) every kernel the method needs."""
    s = problem.build()
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        if method == "rk45":
            s.run(problem.t_end * 1e-3, method=method)
        else:
            s.step(problem.t_end * 1e-3, n=2, method=method)
    return time.perf_counter() - t0


def run_problem(problem, methods, scipy_methods, repeats=1, log=print, time_limit=None):
    """Rows (dicts with FIELDS) for one problem.  A sweep stops early once a
    run takes longer than ``time_limit`` seconds."""
    x_ref = reference(problem)
    n = x_ref.shape[0]
    rows = []
    for method in list(methods) + [f"scipy-{m}" for m in scipy_methods]:
        pname, params = problem.params(method)
        compile_s = "" if method.startswith("scipy-") else _first_call(problem, method)
        for p in params:
            try:
                if method.startswith("scipy-"):
                    x, sec, steps = _run_scipy(problem, method[6:], p, repeats)
                else:
                    x, sec, steps = _run_fp(problem, method, p, repeats)
                err = float(np.abs(x - x_ref).max()) if x is not None else np.nan
                status = "ok" if np.isfinite(err) and err < 1e3 else "unstable"
            except Exception as exc:  # recorded, not hidden
                x, sec, steps, err = None, np.nan, 0, np.nan
                status = f"error: {type(exc).__name__}: {exc}".replace("\n", " ")[:200]
            row = dict(problem=problem.name, method=method, param_name=pname, param=p,
                       error=err, seconds=sec, steps=steps,
                       compile_seconds=compile_s, status=status, n=n)
            rows.append(row)
            log(_fmt(row))
            if time_limit is not None and np.isfinite(sec) and sec > time_limit:
                break
    return rows


def _fmt(r):
    comp = f"{r['compile_seconds']:.2f}" if r["compile_seconds"] != "" else "-"
    return (f"{r['problem']:<16} {r['method']:<17} {r['param_name']}={r['param']:<10.3g} "
            f"error {r['error']:<10.3g} time {r['seconds']:<10.4g} steps {r['steps']:<7} "
            f"first-call {comp:<6} {r['status']}")


def speedups(rows):
    """Per problem and error level 10^-k: the best fastparticles time and the
    best scipy time reaching that error, and their ratio."""
    out = []
    for prob in dict.fromkeys(r["problem"] for r in rows):
        ok = [r for r in rows if r["problem"] == prob and r["status"] == "ok"]
        fp_rows = [r for r in ok if not r["method"].startswith("scipy-")]
        sp_rows = [r for r in ok if r["method"].startswith("scipy-")]
        for k in range(1, 13):
            level = 10.0 ** -k

            def best(rs):
                c = [r for r in rs if r["error"] <= level]
                return min(c, key=lambda r: r["seconds"]) if c else None

            f, s = best(fp_rows), best(sp_rows)
            if f is None and s is None:
                continue
            out.append(dict(problem=prob, error_level=level,
                            fp_method=f and f["method"], fp_seconds=f and f["seconds"],
                            scipy_method=s and s["method"], scipy_seconds=s and s["seconds"],
                            speedup=(s["seconds"] / f["seconds"]) if f and s else None))
    return out


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    probs = list(dict.fromkeys(r["problem"] for r in rows))
    fig, axes = plt.subplots(1, len(probs), figsize=(6 * len(probs), 5), squeeze=False)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colors = {m: plt.cm.tab10(i % 10) for i, m in enumerate(methods)}
    for ax, prob in zip(axes[0], probs):
        for m in methods:
            rs = [r for r in rows if r["problem"] == prob and r["method"] == m
                  and r["status"] == "ok" and r["error"] > 0]
            if not rs:
                continue
            rs.sort(key=lambda r: -float(r["param"]))  # sweep order: coarse to fine
            ax.loglog([r["seconds"] for r in rs], [r["error"] for r in rs],
                      "o--" if m.startswith("scipy-") else "o-", color=colors[m], label=m,
                      ms=4)
        n = next(r["n"] for r in rows if r["problem"] == prob)
        ax.set_title(f"{prob} (N = {n})")
        ax.set_xlabel("warm wall time [s]")
        ax.set_ylabel("max position error at t_end [m]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_work_precision(out_dir, quick=False, problem_names=None, methods=None,
                       scipy_methods=None, repeats=None, log=print):
    """Run the benchmark; write ``work_precision.csv``, ``speedup.csv`` and
    ``work_precision.png`` under ``out_dir`` and print a table.

    Parameters
    ----------
    out_dir : str or path
        Output directory (created).
    quick : bool
        Shorter sweeps and one repeat (the same problem sizes).
    problem_names, methods, scipy_methods : sequence of str, optional
        Subsets (default: all problems, every registered method, and
        scipy's RK45, DOP853, BDF and Radau).
    repeats : int, optional
        Timed repeats per point (default 1 quick, 3 full); the minimum is kept.

    Returns
    -------
    list of dict
        One row per run, with the CSV's columns.
    """
    os.makedirs(out_dir, exist_ok=True)
    methods = list(method_names()) if methods is None else list(methods)
    scipy_methods = list(SCIPY_METHODS if not quick else ("RK45", "DOP853", "BDF")) \
        if scipy_methods is None else list(scipy_methods)
    repeats = (1 if quick else 3) if repeats is None else repeats
    probs = [p for p in problems(quick) if problem_names is None or p.name in problem_names]
    rows = []
    for p in probs:
        rows += run_problem(p, methods, scipy_methods, repeats, log=log,
                            time_limit=5.0 if quick else 30.0)
    with open(os.path.join(out_dir, "work_precision.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    sp = speedups(rows)
    with open(os.path.join(out_dir, "speedup.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(sp[0]) if sp else ["problem"])
        w.writeheader()
        w.writerows(sp)
    log("")
    log("best fastparticles vs best scipy.solve_ivp at each error level (goal: 100x)")
    for r in sp:
        f = f"{r['fp_method']} {r['fp_seconds']:.3g} s" if r["fp_method"] else "none"
        s = f"{r['scipy_method']} {r['scipy_seconds']:.3g} s" if r["scipy_method"] else "none"
        x = f"{r['speedup']:.3g}x" if r["speedup"] else "-"
        log(f"  {r['problem']:<16} error <= {r['error_level']:<8.0e} fastparticles {f:<28} "
            f"scipy {s:<26} speedup {x}")
    try:
        plot(rows, os.path.join(out_dir, "work_precision.png"))
    except ImportError:
        log("matplotlib not installed: no plot (pip install fastparticles[bench])")
    return rows
