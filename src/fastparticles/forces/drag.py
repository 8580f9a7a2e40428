"""Viscous drag: the record and its stage."""

from __future__ import annotations

from .. import _checks
from ..kernels import forces as kf
from .base import Record, Stage, Stiffness

__all__ = ["Drag"]


class Drag(Record):
    """Viscous drag, ``f_i -= k v_i``.

    Immutable once made (see the module's notes).

    Parameters
    ----------
    k : float
        Drag coefficient [kg/s], ``k >= 0``.
    """

    __slots__ = ("k",)
    k: float
    _FIELDS = ("k",)
    KIND = "drag"
    FITS = ("k",)

    def __init__(self, k: float = 0.1) -> None:
        self._set(k=_checks.scalar(k, "Drag.k", low=0.0))

    def __repr__(self) -> str:
        return f"Drag(k={self.k})"


class DragStage(Stage):
    """``f_i -= k v_i`` with ``k`` the sum of every Drag in the scene."""

    name = "drag"
    implicit = True  # the CG operator's diagonal carries drag
    lane = "drag"
    velocity_dependent = True

    def __init__(self, k, n):
        self.k = k
        self._kernel = kf.drag.pick(n)

    @classmethod
    def bind(cls, entries, model):
        k = sum(f.k for f in entries)
        return cls(model.dtype.type(k), model.n) if k > 0 else None

    def add_forces(self, xs, vs, t, f):
        self._kernel(vs, self.k, f)

    def describe(self):
        return f"drag k = {self.k:g}"

    def stiffness(self, w, mass):
        # The damping rate of the lightest free particle, k / m.
        k = float(self.k)
        rate = k * float(w.max())
        return Stiffness(None, rate, f"drag k = {k:g} kg/s on a lightest free mass gives a "
                         f"damping rate {rate:.4g} 1/s", None)
