"""Force objects: validated parameters, no loops.

Each force is a small immutable object.  ``Scene.add`` checks it against the
scene (particle indices, dtype) and the plan launches one kernel per kind of
force present; a kind that is absent costs nothing.
"""

import numpy as np

from . import _checks

__all__ = ["Gravity", "Drag", "Springs", "ForceField"]


def _frozen(arr):
    arr.setflags(write=False)
    return arr


class Gravity:
    """Uniform gravity, ``f_i += m_i g``.

    Parameters
    ----------
    g : array_like, shape (3,)
        Gravitational acceleration [m/s^2]; default ``(0, 0, -9.81)``.
    """

    def __init__(self, g=(0.0, 0.0, -9.81)):
        self.g = _frozen(_checks.vec3(g, "Gravity.g"))

    def __repr__(self):
        return f"Gravity(g={tuple(float(c) for c in self.g)})"


class Drag:
    """Viscous drag, ``f_i -= k v_i``.

    Parameters
    ----------
    k : float
        Drag coefficient [kg/s], ``k >= 0``.
    """

    def __init__(self, k=0.1):
        self.k = _checks.scalar(k, "Drag.k", low=0.0)

    def __repr__(self):
        return f"Drag(k={self.k})"


class Springs:
    """A set of damped springs (Hooke's law with damping, as in the notes).

    For a spring between particles a and b, ``l = x_a - x_b``:
    ``f_a = -[ks (|l| - r) + kd (ldot . l) / |l|] l / |l|``, ``f_b = -f_a``,
    and no force while ``|l| = 0``.

    Parameters
    ----------
    pairs : array_like of int, shape (n_springs, 2)
        Particle indices (a, b) of each spring; checked against the scene when
        added (no negatives, no self-springs).
    ks : float or array_like, shape (n_springs,)
        Spring stiffness [N/m], ``>= 0``.
    kd : float or array_like, shape (n_springs,)
        Spring damping [N s/m], ``>= 0``.
    rest : None, float or array_like, shape (n_springs,)
        Rest length [m], ``>= 0``; ``None`` takes the lengths at the moment the
        springs are added to a scene.
    """

    def __init__(self, pairs, ks=500.0, kd=0.5, rest=None):
        p = _checks.indices(pairs, "Springs.pairs", n=np.iinfo(np.int64).max,
                            shape_desc="(n_springs, 2)", ndim=2, last=2)
        if p.size and np.any(p[:, 0] == p[:, 1]):
            i = int(np.argmax(p[:, 0] == p[:, 1]))
            raise ValueError(f"Springs.pairs: spring {i} joins particle {int(p[i, 0])} "
                             "to itself; each spring needs two different particles")
        m = p.shape[0]
        self.pairs = _frozen(p)
        self.ks = _frozen(_checks.per_item(ks, "Springs.ks", m, np.float64, low=0.0))
        self.kd = _frozen(_checks.per_item(kd, "Springs.kd", m, np.float64, low=0.0))
        self.rest = None if rest is None else _frozen(
            _checks.per_item(rest, "Springs.rest", m, np.float64, low=0.0))

    def __len__(self):
        return self.pairs.shape[0]

    def __repr__(self):
        return f"Springs({len(self)} springs)"


class ForceField:
    """A user's force field ``fn(x, v, t) -> (fx, fy, fz)``.

    Parameters
    ----------
    fn : numba dispatcher
        An ``@numba.njit`` function taking a particle's position [m] and
        velocity [m/s] (each a (3,) array view) and the time [s], and returning
        the force [N] on that particle as a 3-tuple.  It is called once per
        particle per derivative evaluation, possibly from several threads, so
        it must not write to shared state.
    """

    def __init__(self, fn):
        from numba.core.registry import CPUDispatcher

        if not isinstance(fn, CPUDispatcher):
            raise TypeError("ForceField.fn: must be a function decorated with @numba.njit "
                            f"(got {type(fn).__name__}); decorate it and pass it again")
        self.fn = fn

    def __repr__(self):
        return f"ForceField({getattr(self.fn, '__name__', 'fn')})"
