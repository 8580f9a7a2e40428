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
    h : float or None
        The adaptive (``rk45``) controller's next step size [s]: part of the
        state, so a checkpoint that keeps it resumes bit for bit.  None until
        an adaptive run has chosen one (Hairer's starting step then picks it).
    """

    def __init__(self, dtype, n=0):
        self.xs = np.zeros((3, n), dtype)
        self.vs = np.zeros((3, n), dtype)
        self.f = np.zeros((3, n), dtype)
        self.t = 0.0
        self.h = None
        #: (max |x|, max |v|) of the last guard scan of a time-fused call, or
        #: None; cleared whenever x or v are set, so that a fused call can
        #: tell it cannot blow up (``guard.Guard.free_begin``).
        self.scan_max = None
        #: Time-fused steps taken since the last scan (short calls may skip
        #: their start scan, ``guard.Guard.free_begin``).
        self.unscanned = 0
        #: Per-run data of the methods (e.g. Verlet's reusable force,
        #: implicit Euler's last CG statistics): on the state, not on the
        #: registry's shared method instances, so scenes stepped from two
        #: threads do not see each other's.
        self.method_data = {}
        self._scratch = {}

    def scratch(self, name):
        """A work array of the state's shape, kept between steps (no
        allocation in the step loop)."""
        arr = self._scratch.get(name)
        if arr is None or arr.shape != self.xs.shape or arr.dtype != self.xs.dtype:
            arr = np.zeros_like(self.xs)
            self._scratch[name] = arr
        return arr

    def work(self, name, shape, dtype=None):
        """A zero-initialised work array of any ``shape`` (in the state's
        dtype unless given), kept between steps like :meth:`scratch`
        (integrator stages, solver vectors)."""
        key = ("work", name)
        dtype = self.xs.dtype if dtype is None else np.dtype(dtype)
        arr = self._scratch.get(key)
        if arr is None or arr.shape != tuple(shape) or arr.dtype != dtype:
            arr = np.zeros(shape, dtype)
            self._scratch[key] = arr
        return arr

    def grow(self, x_new, v_new=None):
        """Append particles: ``x_new``, ``v_new`` (3, k) C-contiguous arrays in
        the state's dtype (``v_new`` None: at rest).  The first particles'
        arrays are adopted, not copied; later ones reallocate."""
        self.scan_max = None
        k = x_new.shape[1]
        if v_new is None:
            v_new = np.zeros((3, k), self.xs.dtype)
        if self.xs.shape[1] == 0:
            self.xs, self.vs = x_new, v_new
        else:
            self.xs = np.concatenate([self.xs, x_new], axis=1)
            self.vs = np.concatenate([self.vs, v_new], axis=1)
        self.f = np.zeros_like(self.xs)
        self._scratch.clear()
