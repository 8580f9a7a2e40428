"""Fourth-order symplectic composition: ``pefrl``, the position-extended
Forest-Ruth-like method of Omelyan, Mryglod & Folk (Comput. Phys. Commun.
146, 188 (2002), eq. 20).

A step is five drifts ``x += d_i h v`` and four kicks ``v += k_i h a(x, t)``
between them: for forces that do not read v it is symplectic, time-reversible
and of order 4, with 4 force evaluations per step (no first-same-as-last:
the step starts and ends with a drift).  Its stability limits come from the
composition itself (``stability``: ``composition``).
"""

from ..kernels import linalg
from .base import Method, flat
from .registry import register

__all__ = ["PEFRL"]

#: Omelyan, Mryglod & Folk's optimised parameters (their eq. 20).
XI = 0.1786178958448091
LAMBDA = -0.2123418310626054
CHI = -0.6626458266981849e-1

#: Drift fractions d_1 .. d_5 (sum 1) and kick fractions k_1 .. k_4 (sum 1).
DRIFTS = (XI, CHI, 1 - 2 * (CHI + XI), CHI, XI)
KICKS = ((1 - 2 * LAMBDA) / 2, LAMBDA, LAMBDA, (1 - 2 * LAMBDA) / 2)


@register
class PEFRL(Method):
    """PEFRL: ``x += xi h v; v += (1 - 2 lambda) h/2 a; x += chi h v;
    v += lambda h a; x += (1 - 2 (chi + xi)) h v; v += lambda h a;
    x += chi h v; v += (1 - 2 lambda) h/2 a; x += xi h v``, each ``a``
    evaluated at the positions just drifted to and at the time those drifts
    reach (``t + h (d_1 + .. + d_i)``).  Order 4 for forces that do not read
    v (gravity, undamped springs, pair forces); particles only.

    Velocity-dependent forces (drag, spring damping ``kd > 0``, force fields,
    which may read v): each kick reads the velocity it starts from, so the
    kicks are forward-Euler steps of the damping, and the method is then
    only first order in those forces (for ``v' = -c v`` the step's factor is
    ``1 - c h + (1 - sum k_i^2) (c h)^2 / 2 + ...``), though still stable
    below its real-axis limit; use ``rk4`` or ``dop853`` for accuracy there.
    Planes act after the step as for the other fixed-step methods (drift
    ``h/2``: the step is exact under constant acceleration).  x and v are
    written only after the last force evaluation, so a force that raises
    leaves the state at the start of the step.
    """

    name = "pefrl"
    order = 4
    first_order_ok = False
    contact_drift = 0.5
    composition = (DRIFTS, KICKS)

    def step(self, system, state, t, dt):
        a = state.scratch("a")
        x1 = state.scratch("pefrl.x")
        v1 = state.scratch("pefrl.v")
        x1[...] = state.xs
        v1[...] = state.vs
        xf, vf, af = flat(x1), flat(v1), flat(a)
        ty = system.dtype.type
        axpy = linalg.axpy.pick(system.n)
        tau = 0.0
        for d, k in zip(DRIFTS, KICKS):
            axpy(ty(d * dt), vf, xf)
            tau += d
            system.accel(x1, v1, t + tau * dt, a)
            axpy(ty(k * dt), af, vf)
        axpy(ty(DRIFTS[-1] * dt), vf, xf)
        state.xs[...] = x1
        state.vs[...] = v1
