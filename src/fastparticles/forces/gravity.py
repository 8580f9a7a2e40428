"""Uniform gravity: the record and its stage."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .. import _checks
from ..kernels import energy as ke
from ..kernels import forces as kf
from .base import Record, Stage, frozen

__all__ = ["Gravity"]


class Gravity(Record):
    """Uniform gravity, ``f_i += m_i g``.

    Immutable once made (see the module's notes); ``g`` is a read-only copy.

    Parameters
    ----------
    g : array_like, shape (3,)
        Gravitational acceleration [m/s^2]; default ``(0, 0, -9.81)``.
    """

    __slots__ = ("g",)
    g: npt.NDArray[np.float64]
    _FIELDS = ("g",)
    KIND = "gravity"
    FITS = ("g",)

    def __init__(self, g: npt.ArrayLike = (0.0, 0.0, -9.81)) -> None:
        self._set(g=frozen(_checks.vec3(g, "Gravity.g")))

    def __repr__(self) -> str:
        return f"Gravity(g={tuple(float(c) for c in self.g)})"


class GravityStage(Stage):
    """``f_i += m_i g`` with ``g`` the sum of every Gravity in the scene."""

    name = "gravity"
    lane = "gravity"

    def __init__(self, g, mass):
        self.g = g
        self.mass = mass
        self._kernel = kf.gravity.pick(mass.shape[0])

    @classmethod
    def bind(cls, entries, model):
        if not entries:
            return None
        g = np.sum([f.g for f in entries], axis=0)
        if not np.any(g):
            return None
        return cls(tuple(model.dtype.type(c) for c in g), model.mass)

    @property
    def norm(self):
        """``|g|`` [m/s^2]."""
        return math.hypot(*(float(c) for c in self.g))

    def add_forces(self, xs, vs, t, f):
        gx, gy, gz = self.g
        self._kernel(self.mass, gx, gy, gz, f)

    def describe(self):
        return "gravity g = ({:g}, {:g}, {:g})".format(*self.g)

    def energy(self, xs, mass):
        gx, gy, gz = (float(c) for c in self.g)
        return ke.gravity_potential(xs, mass, gx, gy, gz)
