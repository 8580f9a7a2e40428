"""Recorded runs."""

from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np

__all__ = ["Trajectory", "Energy"]


@dataclass(frozen=True)
class Trajectory:
    """Frames recorded by :meth:`Scene.run`.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Time of each frame [s].
    x : ndarray, shape (K, N, 3)
        Positions [m].
    v : ndarray, shape (K, N, 3) or None
        Velocities [m/s], when the run was asked to record them.
    steps : int
        Steps taken by the run.
    """

    t: np.ndarray
    x: np.ndarray
    v: Optional[np.ndarray] = None
    steps: int = 0

    def __len__(self):
        return self.t.shape[0]


class Energy(NamedTuple):
    """Energies of a scene [J]: ``kinetic + potential = total``; potential
    counts gravity (``-sum m G.x``) and springs (``sum 1/2 ks (L - r)^2``)."""

    kinetic: float
    potential: float
    total: float
