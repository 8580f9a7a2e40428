"""scipy's side of the benchmark: right-hand sides, Jacobian sparsity and
the reference solution.

scipy's ``solve_ivp`` sees a scene as ``y = [xs; vs]`` flattened, shape
(6N,), component-major (``xs`` is (3, N)).  Two right-hand sides:

- ``rhs_for``: the scene's own Numba derivative (the Plan), so scipy and
  fastparticles pay the same per evaluation;
- ``numpy_rhs_for``: what a scipy user writes without Numba: vectorised
  NumPy spring forces and a ``np.bincount`` gather per component.
"""

import time

import numpy as np

from ..forces import RECORDS
from ..scene import model_of
from .problems import ref_rtol

__all__ = ["rhs_for", "numpy_rhs_for", "sparsity", "y0_of", "reference", "OverBudget",
           "with_deadline", "DERIVS"]

#: scipy rows' derivative kinds, as suffixes of their method names.
DERIVS = ("numba", "numpy")


class OverBudget(Exception):
    """A scipy run passed its deadline (raised from inside its rhs)."""


def y0_of(scene):
    """The scene's state as scipy's ``y`` (6N,)."""
    return np.concatenate([scene.x.T.ravel(), scene.v.T.ravel()])


def rhs_for(scene):
    """``rhs(t, y)`` with the scene's own Numba derivative."""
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


def numpy_rhs_for(scene):
    """``rhs(t, y)`` in plain NumPy for gravity, linear drag and damped
    springs (the benchmark's scenes); ValueError for anything else.

    Springs: ``f_a = -[ks (L - r) + kd (ldot . l) / L] l / L`` with
    ``l = x_a - x_b``, ``f_b = -f_a`` (as ``forces.Springs``); pinned
    particles have ``1/m = 0``.
    """
    m = model_of(scene)
    other = [r.KIND for r in RECORDS if r.KIND not in ("gravity", "drag", "springs")
             and getattr(m, r.KIND)] + (["planes"] if m.planes else [])
    if other:
        raise ValueError(f"numpy_rhs_for: only gravity, drag and springs are written in "
                         f"NumPy; the scene has {', '.join(other)}")
    n = scene.n
    mg = np.outer(sum((np.asarray(g.g, float) for g in m.gravity), np.zeros(3)),
                  np.asarray(m.mass, float))
    k = float(sum(d.k for d in m.drag))
    inv = np.asarray(m.inv_mass, float)
    sets = m.springs
    ab = np.concatenate([p for p, *_ in sets]) if sets else np.zeros((0, 2), np.int64)
    a, b = ab[:, 0], ab[:, 1]
    ks, kd, rest = (np.concatenate([s[i] for s in sets]) if sets else np.zeros(0)
                    for i in (1, 2, 3))

    def rhs(t, y):
        x = y[:3 * n].reshape(3, n)
        v = y[3 * n:].reshape(3, n)
        f = mg - k * v
        lv = x[:, a] - x[:, b]
        dv = v[:, a] - v[:, b]
        length = np.sqrt(np.einsum("ij,ij->j", lv, lv))
        safe = np.where(length > 0, length, 1.0)
        c = -(ks * (length - rest) + kd * np.einsum("ij,ij->j", dv, lv) / safe) / safe
        fa = np.where(length > 0, c, 0.0) * lv
        for d in range(3):
            f[d] += np.bincount(a, fa[d], n) - np.bincount(b, fa[d], n)
        return np.concatenate([y[3 * n:], (f * inv).ravel()])

    return rhs


def with_deadline(rhs, seconds):
    """``rhs`` that raises :class:`OverBudget` once ``seconds`` have passed
    since its first call (bounds a scipy run that would take for ever)."""
    start = []

    def timed(t, y):
        now = time.perf_counter()
        if not start:
            start.append(now)
        elif now - start[0] > seconds:
            raise OverBudget(f"over the {seconds:g} s budget")
        return rhs(t, y)

    return timed


def sparsity(scene):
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


def reference(problem):
    """``(x (N, 3), how)``: end positions from the closed form, or scipy's
    DOP853 with the Numba derivative at rtol = atol = ``ref_rtol(N)``."""
    if problem.exact is not None:
        return problem.exact(problem.t_end), "closed form"
    from scipy.integrate import solve_ivp

    s = problem.build()
    tol = ref_rtol(s.n)
    sol = solve_ivp(rhs_for(s), (0.0, problem.t_end), y0_of(s), method="DOP853",
                    rtol=tol, atol=tol)
    if not sol.success:
        raise RuntimeError(f"{problem.name}: reference solve failed: {sol.message}")
    return sol.y[:, -1].reshape(6, s.n)[:3].T.copy(), f"scipy DOP853 rtol=atol={tol:g}"
