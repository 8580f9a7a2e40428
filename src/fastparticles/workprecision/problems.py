"""The work-precision problems, each at any size N.

Three scenes, scaled by their particle count (a square cloth of ``side x
side`` particles, ``side = round(sqrt(N))``, and the same count of
independent particles), with the same physics at every N: the step-size
limits (``omega_max``) do not depend on N, so the sweeps are the same.
"""

import numpy as np

from .. import builders
from ..forces import Drag, Gravity, Springs
from ..methods import ImplicitEuler, get
from ..scene import Scene

__all__ = ["Problem", "problems", "PROBLEMS", "SIZES", "side_of", "ref_rtol"]

G = (0.0, 0.0, -9.81)
#: The default particle counts (``--sizes``).
SIZES = (100, 1000, 10_000, 100_000)
PROBLEMS = ("drag_projectile", "cloth", "stiff_cloth")


def side_of(n):
    """The cloth side for about ``n`` particles: 10, 32, 100, 316 for the
    default sizes (1e3 gives the 32 x 32 cloth of the earlier benchmark)."""
    return max(2, int(round(np.sqrt(n))))


def ref_rtol(n):
    """rtol = atol of scipy's DOP853 reference at ``n`` particles: 1e-13, or
    1e-10 from 5e4 particles (there a sweep within a practical budget stops
    above 1e-6, and a 1e-13 solve takes over 10 minutes on 2 cores)."""
    return 1e-13 if n < 50_000 else 1e-10


class Problem:
    """A benchmark problem: a scene builder, an end time and sweeps.

    ``exact(t)`` gives the closed-form positions (N, 3) [m] where there is
    one; otherwise the reference is scipy's DOP853 at ``ref_rtol(n)``.
    """

    def __init__(self, name, build, n, t_end, dts, rtols, implicit_dts=None, exact=None):
        self.name = name
        self.build = build
        self.n = n
        self.t_end = t_end
        self.dts = dts
        self.rtols = rtols
        self.implicit_dts = implicit_dts or dts
        self.exact = exact

    def params(self, method):
        """``(name, values)`` of the swept parameter of ``method``: ``rtol``
        for adaptive and scipy methods, else ``dt`` [s]; coarse to fine."""
        if method.startswith("scipy-"):
            return "rtol", self.rtols
        m = get(method)
        if m.adaptive:
            return "rtol", self.rtols
        if isinstance(m, ImplicitEuler):
            return "dt", self.implicit_dts
        return "dt", self.dts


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


def problems(quick=False, n=1000):
    """The benchmark problems at about ``n`` particles (``side_of(n)**2``);
    ``quick`` shortens the sweeps."""
    side = side_of(n)
    count = side * side

    def sweep(t_end, lo, hi):  # dt = t_end / 2^k for steps 2^lo .. 2^hi
        ks = range(lo, hi + 1, 2 if quick else 1)
        return [t_end / 2 ** k for k in ks]

    rt = [1e-3, 1e-5, 1e-7, 1e-9] if quick else [10.0 ** -k for k in range(3, 12)]
    drag_build, drag_exact = _drag(count)
    return [
        Problem("drag_projectile", drag_build, count, 2.0,
                sweep(2.0, 3, 13 if not quick else 11), rt, exact=drag_exact),
        # omega_max ~ 2 sqrt(4 ks / m) = 566 rad/s: explicit dt < 3.5e-3
        Problem("cloth", _cloth(side, ks=20.0, kd=0.002, m=0.001, spacing=0.03), count, 0.5,
                sweep(0.5, 7, 13 if not quick else 11), rt,
                implicit_dts=sweep(0.5, 4, 12 if not quick else 10)),
        # hanging from its top row; omega_max ~ 12650 rad/s, damping rates
        # ~ 16 kd / m = 16000 1/s: explicit dt < ~1.7e-4.  Short: the swinging
        # sheet's free edge amplifies differences ~1e3-fold by t = 0.2 s.
        Problem("stiff_cloth", _cloth(side, ks=1e4, kd=1.0, m=0.001, spacing=0.03,
                                      hanging=True), count, 0.05,
                sweep(0.05, 8, 12), rt[:3] if quick else rt[:7],
                implicit_dts=sweep(0.05, 2, 10 if not quick else 8)),
    ]
