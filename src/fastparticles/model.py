"""Static model data: masses, pins, forces and planes (no per-step state)."""

import numpy as np

from .forces import RECORDS

__all__ = []


class Model:
    """What a scene is made of; changes only through ``Scene`` methods.

    Attributes
    ----------
    dtype : numpy.dtype
        float64 or float32, for every array below.
    mass : ndarray, shape (N,)
        Particle masses [kg], finite and > 0.
    inv_mass : ndarray, shape (N,)
        ``1 / mass`` [1/kg], 0 for pinned particles.
    pinned : ndarray of bool, shape (N,)
        True where a particle is pinned.
    radius : ndarray, shape (N,)
        Sphere radii [m], ``>= 0`` (all 0 unless given: point particles).
    items : list
        Every force and plane object added, in the order added (what
        ``Scene.forces``, ``Scene.planes`` and ``Scene.remove`` work from).
    gravity, drag, fields, planes, box : list
        The force and plane objects added, by kind, in order (one list per
        force kind, named by its record's ``KIND``).
    springs : list of tuple
        One ``(pairs (M, 2) int64, ks, kd, rest)`` per spring set, arrays of
        shape (M,) in float64, ``rest`` resolved to lengths [m]; in the order
        of the Springs objects in ``items``.
    """

    def __init__(self, dtype):
        self.dtype = dtype
        self.mass = np.zeros(0, dtype)
        self.inv_mass = np.zeros(0, dtype)
        self.pinned = np.zeros(0, bool)
        self.radius = np.zeros(0, dtype)
        self.items = []
        for record in RECORDS:  # gravity, drag, springs, fields, ... (Record.entry each)
            setattr(self, record.KIND, [])
        self.planes = []
        self.box = []  # at most one Box (Scene.add refuses a second)

    @property
    def n(self):
        return self.mass.shape[0]
