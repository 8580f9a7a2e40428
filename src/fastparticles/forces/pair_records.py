"""The pair-force records: Lennard-Jones, sphere contact, a user's pair force.

Each is a validated, immutable :class:`~fastparticles.forces.base.Record`;
one stage (:class:`fastparticles.forces.pairs.PairStage`) evaluates every
record of the three kinds over one shared Verlet neighbour list.
"""

from __future__ import annotations

import numpy as np
from numba.core.registry import CPUDispatcher

from .. import _checks
from ..kernels import pairs as kp
from .base import Record

__all__ = ["LennardJones", "Contact", "PairForce"]


def _skin(skin, name):
    return None if skin is None else _checks.scalar(skin, name, low=0.0)


class _PairRecord(Record):
    __slots__ = ()

    def check_model(self, model):
        """The pair range against the scene's periodic box (ValueError
        naming the field when ``range + skin > L / 2``); nothing changes."""
        from .pairs import check_domain  # pairs imports this module

        check_domain(model, record=self)


class LennardJones(_PairRecord):
    """Lennard-Jones pairs (LAMMPS ``lj/cut``).

    ``U(r) = 4 epsilon [(sigma/r)^12 - (sigma/r)^6]`` for ``r < cutoff``,
    0 beyond; the force is ``-dU/dr`` along the pair (not shifted, so it
    jumps to 0 at the cutoff, as in LAMMPS).

    Parameters
    ----------
    epsilon : float
        Well depth [J], > 0.
    sigma : float
        Distance where ``U = 0`` [m], > 0; the minimum is at ``2^(1/6) sigma``.
    cutoff : float
        Interaction range [m], > 0.
    shift : bool
        Subtract ``U(cutoff)`` from each pair's energy (``scene.energy()``
        then is continuous as pairs cross the cutoff); forces unchanged.
    skin : float, optional
        Verlet skin [m], >= 0: the neighbour list holds pairs within
        ``cutoff + skin`` and is rebuilt when a particle has moved more than
        ``skin / 2``.  Default: ``0.12`` times the scene's longest pair range
        (0.3 for ``cutoff = 2.5``, LAMMPS's ``in.lj``); see ``PairStage``.
    """

    __slots__ = ("epsilon", "sigma", "cutoff", "shift", "skin")
    epsilon: float
    sigma: float
    cutoff: float
    shift: bool
    skin: float | None
    _FIELDS = ("epsilon", "sigma", "cutoff", "shift", "skin")
    KIND = "lennard_jones"
    FITS = ("epsilon", "sigma", "cutoff")

    def __init__(self, epsilon: float = 1.0, sigma: float = 1.0, cutoff: float = 2.5,
                 shift: bool = False, skin: float | None = None) -> None:
        self._set(epsilon=_checks.scalar(epsilon, "LennardJones.epsilon", low=0.0,
                                         low_open=True),
                  sigma=_checks.scalar(sigma, "LennardJones.sigma", low=0.0, low_open=True),
                  cutoff=_checks.scalar(cutoff, "LennardJones.cutoff", low=0.0,
                                        low_open=True),
                  shift=_checks.flag(shift, "LennardJones.shift"),
                  skin=_skin(skin, "LennardJones.skin"))

    def range(self, radius_max):
        """The pair range [m] the neighbour list must cover."""
        return self.cutoff

    def __repr__(self) -> str:
        return (f"LennardJones(epsilon={self.epsilon}, sigma={self.sigma}, "
                f"cutoff={self.cutoff}, shift={self.shift})")


class Contact(_PairRecord):
    """Contact of spheres (radius from ``scene.add_particles(radius=...)``).

    Spheres i and j touch when ``r = |x_i - x_j| < r_i + r_j``; with the
    overlap ``d = r_i + r_j - r``, the unit normal ``n = (x_i - x_j) / r``
    and ``dv = v_i - v_j``, the force on i is the linear spring-dashpot

        ``f_n = stiffness d - damping (dv . n)``  along ``n``,

    plus a tangential damping ``-damping (dv - (dv . n) n)`` shortened to
    ``friction |f_n|`` when longer (Coulomb).  Head-on, the overlap obeys
    ``m_eff d'' + damping d' + stiffness d = 0`` with the reduced mass
    ``m_eff = m_i m_j / (m_i + m_j)``: the restitution is
    ``e = exp(-pi damping / sqrt(4 m_eff stiffness - damping^2))`` and the
    contact lasts ``pi / sqrt(stiffness / m_eff - (damping / (2 m_eff))^2)``
    (docs/numerics.md, "Particle interactions").  Planes stop a sphere's
    surface when the scene has radii.

    Parameters
    ----------
    stiffness : float
        Normal stiffness ``kn`` [N/m], > 0.
    damping : float
        Normal (and tangential) damping ``gn`` [N s/m], >= 0.
    friction : float
        Coulomb coefficient ``mu`` >= 0 (0: no tangential force).
    skin : float, optional
        Verlet skin [m] (see :class:`LennardJones`).
    """

    __slots__ = ("stiffness", "damping", "friction", "skin")
    stiffness: float
    damping: float
    friction: float
    skin: float | None
    _FIELDS = ("stiffness", "damping", "friction", "skin")
    KIND = "contact"
    FITS = ("stiffness", "damping", "friction")

    def __init__(self, stiffness: float, damping: float = 0.0, friction: float = 0.0,
                 skin: float | None = None) -> None:
        self._set(stiffness=_checks.scalar(stiffness, "Contact.stiffness", low=0.0,
                                           low_open=True),
                  damping=_checks.scalar(damping, "Contact.damping", low=0.0),
                  friction=_checks.scalar(friction, "Contact.friction", low=0.0),
                  skin=_skin(skin, "Contact.skin"))

    def range(self, radius_max):
        """The pair range [m]: two of the largest spheres touching."""
        return 2.0 * radius_max

    def __repr__(self) -> str:
        return (f"Contact(stiffness={self.stiffness}, damping={self.damping}, "
                f"friction={self.friction})")


class PairForce(_PairRecord):
    """A user's pair force ``fn(l, dv, r) -> (fx, fy, fz)``, for ``r < cutoff``.

    Parameters
    ----------
    fn : numba dispatcher
        An ``@numba.njit`` function of ``l = x_i - x_j`` [m] and
        ``dv = v_i - v_j`` [m/s] (3-tuples, minimum image on periodic axes)
        and ``r = |l|`` [m], returning the force on i from j [N] as a
        3-tuple.  It is called for each ordered pair (i, j) and (j, i), from
        several threads: for Newton's third law it must be odd,
        ``fn(-l, -dv, r) = -fn(l, dv, r)``, and it must not write shared state.
    cutoff : float
        Range [m], > 0.
    skin : float, optional
        Verlet skin [m] (see :class:`LennardJones`).

    Notes
    -----
    It has no potential: ``scene.energy()`` leaves it out, and the stable
    step estimate does not see its stiffness.
    """

    __slots__ = ("fn", "cutoff", "skin")
    fn: CPUDispatcher
    cutoff: float
    skin: float | None
    _FIELDS = ("fn", "cutoff", "skin")
    KIND = "pair_forces"
    FITS = ("cutoff",)

    def __init__(self, fn: CPUDispatcher, cutoff: float, skin: float | None = None) -> None:
        if not isinstance(fn, CPUDispatcher):
            raise TypeError("PairForce.fn: must be a function decorated with @numba.njit "
                            f"(got {type(fn).__name__}); decorate it and pass it again")
        self._set(fn=fn, cutoff=_checks.scalar(cutoff, "PairForce.cutoff", low=0.0,
                                               low_open=True),
                  skin=_skin(skin, "PairForce.skin"))

    def range(self, radius_max):
        return self.cutoff

    def entry(self, n, xs):
        """The record itself, after one call of ``fn`` on a pair in the
        scene's dtype (compiled now: a wrong signature is a TypeError here,
        not in the middle of a step)."""
        two = np.array([[0.0, 0.5], [0.0, 0.0], [0.0, 0.0]], xs.dtype)
        out = np.zeros((3, 2), xs.dtype)
        zero = np.zeros(3, xs.dtype)
        ptr = np.array([0, 1, 2], np.int64)
        nbr = np.array([1, 0], np.int32)
        try:
            kp.pair_forces.serial(two, two, ptr, nbr, zero, zero, xs.dtype.type(1.0), self.fn,
                                  out)
        except Exception as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise TypeError("PairForce.fn: must take (l, dv, r) with l and dv 3-tuples and r "
                            f"a float and return a 3-tuple of numbers; calling it failed: "
                            f"{msg}") from None
        return self

    def __repr__(self) -> str:
        return f"PairForce({getattr(self.fn, '__name__', 'fn')}, cutoff={self.cutoff})"
