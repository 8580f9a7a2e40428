"""Collision planes: validated parameters, no loops.

A plane is immutable once made, like the force objects (see
``fastparticles.forces``): to change one in a scene, ``scene.remove(old)``
and ``scene.add(old.replace(...))``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from . import _checks
from .forces.base import Record, frozen

__all__ = ["Plane", "PlaneSet"]


class Plane(Record):
    """An infinite plane that particles collide with from its normal side.

    Parameters
    ----------
    point : array_like, shape (3,)
        Any point P on the plane [m].
    normal : array_like, shape (3,)
        Normal N pointing to the allowed side; normalised here.  A zero
        normal is an error.
    restitution : float
        Coefficient of restitution ``kr`` in [0, 1]: the normal velocity after
        a bounce is ``-kr`` times the one before.
    friction : float
        Coulomb friction coefficient ``mu >= 0``: the tangential velocity is
        shortened by ``mu`` times the normal impulse, never reversed.

    Notes
    -----
    Immutable once made: assigning an attribute raises ``AttributeError``;
    ``point`` and ``normal`` are read-only copies.  ``replace`` starts from
    the normal as passed, so an unchanged normal keeps its bits.
    """

    __slots__ = ("point", "normal", "restitution", "friction", "_normal_arg")
    point: npt.NDArray[np.float64]
    normal: npt.NDArray[np.float64]
    restitution: float
    friction: float
    _FIELDS = ("point", "normal", "restitution", "friction")
    KIND = "planes"
    FITS = ("point", "restitution", "friction")

    def __init__(self, point: npt.ArrayLike = (0.0, 0.0, 0.0),
                 normal: npt.ArrayLike = (0.0, 0.0, 1.0),
                 restitution: float = 0.5, friction: float = 0.0) -> None:
        p = _checks.vec3(point, "Plane.point")
        n = _checks.direction(normal, "Plane.normal")
        scale = float(np.max(np.abs(n)))
        given = frozen(n)
        n = n / scale  # scaled first so the length cannot overflow or underflow
        self._set(
            point=frozen(p),
            normal=frozen(n / np.sqrt(np.dot(n, n))),
            restitution=_checks.scalar(restitution, "Plane.restitution", low=0.0, high=1.0),
            friction=_checks.scalar(friction, "Plane.friction", low=0.0),
            _normal_arg=given)

    def _args(self):
        return {**super()._args(), "normal": self._normal_arg}

    def __repr__(self) -> str:
        return (f"Plane(point={tuple(float(c) for c in self.point)}, "
                f"normal={tuple(round(float(c), 6) for c in self.normal)}, "
                f"restitution={self.restitution}, friction={self.friction})")


class PlaneSet:
    """A scene's planes as the kernels take them: points ``pp`` and unit
    normals ``pn`` (P, 3), restitutions ``kr`` and frictions ``mu`` (P,),
    in the scene's dtype."""

    def __init__(self, planes, dtype):
        self.count = len(planes)
        self.pp = np.array([p.point for p in planes], dtype=dtype).reshape(-1, 3)
        self.pn = np.array([p.normal for p in planes], dtype=dtype).reshape(-1, 3)
        self.kr = np.array([p.restitution for p in planes], dtype=dtype)
        self.mu = np.array([p.friction for p in planes], dtype=dtype)
