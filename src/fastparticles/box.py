"""The domain: a box, periodic on chosen axes.  Validated parameters, no loops.

A scene has at most one Box.  On a periodic axis the Plan wraps every
position into ``[lo, hi)`` after each step (``kernels.cells.wrap``) and the
pair forces use minimum-image distances; a free axis is left alone (the box
then only records the domain: it is not a wall, add Planes for walls).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from . import _checks
from .forces.base import Record, frozen
from .forces.pairs import check_domain

__all__ = ["Box"]


class Box(Record):
    """The simulation box, periodic on chosen axes.

    Parameters
    ----------
    lo, hi : array_like, shape (3,)
        Opposite corners [m], ``hi > lo`` on every axis.
    periodic : sequence of 3 bool
        Which axes wrap (default all three).  On a periodic axis the pair
        forces' range plus the neighbour skin must not exceed half the box
        length (``ValueError`` when the box or the pair force is added).

    Notes
    -----
    Immutable once made, like the force records: to change it,
    ``scene.remove(old)`` and ``scene.add(old.replace(...))``.  The wrap
    moves every particle, pinned ones too (a pinned particle outside the
    box is moved by whole box lengths to its image inside, once).
    """

    __slots__ = ("lo", "hi", "periodic")
    lo: npt.NDArray[np.float64]
    hi: npt.NDArray[np.float64]
    periodic: tuple[bool, bool, bool]
    _FIELDS = ("lo", "hi", "periodic")
    KIND = "box"
    FITS = ("lo", "hi")

    def __init__(self, lo: npt.ArrayLike, hi: npt.ArrayLike,
                 periodic: tuple[bool, bool, bool] = (True, True, True)) -> None:
        lo_, hi_ = _checks.open_box(lo, hi, "Box")
        self._set(lo=frozen(lo_), hi=frozen(hi_),
                  periodic=_checks.periodic_flags(periodic, "Box.periodic"))

    @property
    def length(self) -> npt.NDArray[np.float64]:
        """``hi - lo`` [m], (3,)."""
        return self.hi - self.lo

    def check_model(self, model):
        """Refuse a second box, or one too small for the scene's pair forces
        (ValueError naming the field); nothing changes."""
        if model.box:
            raise ValueError(f"add: the scene has a Box already ({model.box[0]!r}); one box "
                             "per scene: scene.remove(scene.box) first to replace it")
        check_domain(model, box=self)

    def __repr__(self) -> str:
        return (f"Box(lo={tuple(float(c) for c in self.lo)}, "
                f"hi={tuple(float(c) for c in self.hi)}, periodic={self.periodic})")
