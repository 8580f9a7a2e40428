"""Linearised implicit (backward) Euler with a matrix-free CG solve."""

import threading

import numpy as np

from ..kernels import implicit as kimp
from .base import Method
from .registry import register

__all__ = ["ImplicitEuler"]


@register
class ImplicitEuler(Method):
    """Linearised backward Euler of Baraff & Witkin, *Large Steps in Cloth
    Simulation* (1998): one Newton step of backward Euler per time step,

        (M - h df/dv - h^2 df/dx) dv = h (f0 + h df/dx v0),
        v1 = v0 + dv,  x1 = x0 + h v1,

    with the spring and drag Jacobians (kernels.implicit), solved matrix-free
    by Jacobi-preconditioned conjugate gradients; pinned particles are
    filtered out of the solve.  Order 1, unconditionally stable for springs
    and drag.  Gravity has no Jacobian; user force fields enter through
    ``f0`` only (explicitly).  Particles only.  The operator's arrays come
    from the system (``implicit_operator()``, ``Plan.implicit_operator``).

    Attributes
    ----------
    cg_tol : float or None
        Relative preconditioned residual at which CG stops; None means 1e-6
        in float64 and 1e-5 in float32 (the step's own error is first order,
        far above either).
    cg_max_iter : int or None
        Iteration cap; None means ``max(100, 3 N)``.  ``cg_tol`` and
        ``cg_max_iter`` are settings of the shared registry instance: they
        apply to every scene.
    last_iterations, last_residual
        CG iterations and relative residual of the last step taken in the
        calling thread.  A scene's own last statistics are in its state,
        ``state.method_data["implicit_euler.cg"]`` = (iterations, residual).
    """

    name = "implicit_euler"
    contact_drift = 1.0
    order = 1
    first_order_ok = False
    stability_limits = (float("inf"), float("inf"))
    # Pair forces and force fields come in explicitly, through f0: for them a
    # step is a symplectic Euler step (omega h < 2, c h < 2).
    explicit_limits = (2.0, 2.0)
    cg_tol = None
    cg_max_iter = None

    _STATS = "implicit_euler.cg"

    def __init__(self):
        # Per-thread: two threads stepping two scenes must not see each
        # other's statistics (the per-scene ones are in the state).
        self._local = threading.local()

    @property
    def last_iterations(self):
        return getattr(self._local, "stats", (0, 0.0))[0]

    @property
    def last_residual(self):
        return getattr(self._local, "stats", (0, 0.0))[1]

    def step(self, system, state, t, dt):
        op = system.implicit_operator()
        n = system.n
        h = system.dtype.type(dt)
        a = state.scratch("a")
        system.accel(state.xs, state.vs, t, a)  # fills system.f = f0
        m = op.count
        u = state.work("implicit.u", (3, m))
        cl = state.work("implicit.c", (m,))
        if m:
            kimp.spring_frames.pick(m)(state.xs, op.a, op.b, op.rest, u, cl)
        names_ = ("dv", "r", "p", "q", "z", "dinv")
        dv, r, p, q, z, dinv = (state.work("implicit." + k, (3, n)) for k in names_)
        wsp = state.work("implicit.w", (3, m))
        tol = self.cg_tol if self.cg_tol is not None else (
            1e-6 if system.dtype == np.float64 else 1e-5)
        max_iter = self.cg_max_iter if self.cg_max_iter is not None else max(100, 3 * n)
        # The records pair the plan's operator with this state's work arrays
        # (per step: ~1 us against a CG solve of several kernel passes).
        it, res = kimp.cg_solve.pick(n)(op.mass, op.inv_mass, op.kdrag, h, system.f, state.vs,
                                        (op.a, op.b, op.ks, op.kd, u, cl, op.ptr, op.spring,
                                         op.sign), float(tol), int(max_iter),
                                        (dv, r, p, q, z, dinv, wsp))
        state.method_data[self._STATS] = self._local.stats = (it, res)
        if not (np.isfinite(res) and np.isfinite(np.add.reduce(system.f, axis=None))):
            # A non-finite force makes CG stop at once with dv = 0, which
            # would hide it: pass the NaN on to the state, where the guard
            # finds it and restores the last good state.
            dv.fill(np.nan)
        kimp.implicit_update.pick(n)(state.xs, state.vs, dv, h)
