"""Per-step state: positions, velocities, the force accumulator and time."""

import numpy as np

__all__ = []


class State:
    """Phase-space state, stored structure-of-arrays.

    Attributes
    ----------
    xs, vs, f : ndarray, shape (3, N), C-contiguous
        Positions [m], velocities [m/s] and the force accumulator [N].  Users
        see them through ``Scene.x`` etc. as (N, 3) views (``xs.T``).
    t : float
        Simulated time [s].
    controller : dict
        Scalars an adaptive method keeps between calls (its step size),
        saved with checkpoints.
    """

    def __init__(self, dtype, n=0):
        self.xs = np.zeros((3, n), dtype)
        self.vs = np.zeros((3, n), dtype)
        self.f = np.zeros((3, n), dtype)
        self.t = 0.0
        self.controller = {}
        self._scratch = {}

    def scratch(self, name):
        """A work array of the state's shape, kept between steps (no
        allocation in the step loop)."""
        arr = self._scratch.get(name)
        if arr is None or arr.shape != self.xs.shape or arr.dtype != self.xs.dtype:
            arr = np.zeros_like(self.xs)
            self._scratch[name] = arr
        return arr

    def grow(self, x_new, v_new):
        """Append particles (rows of (k, 3) arrays); reallocates."""
        self.xs = np.ascontiguousarray(np.concatenate([self.xs, x_new.T], axis=1))
        self.vs = np.ascontiguousarray(np.concatenate([self.vs, v_new.T], axis=1))
        self.f = np.zeros_like(self.xs)
        self._scratch.clear()
