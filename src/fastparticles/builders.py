"""Ready-made particle layouts: boxes of random particles, lattices, cloth grids."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from . import _checks

__all__ = ["box", "grid", "cloth"]


def box(count: int, low: npt.ArrayLike, high: npt.ArrayLike,
        seed: int = 0) -> npt.NDArray[np.float64]:
    """``count`` positions drawn uniformly in the box [low, high] [m].

    Returns an array of shape (count, 3).
    """
    count = _checks.count(count, "count")
    lo, hi = _checks.box_bounds(low, high)
    rng = np.random.default_rng(_checks.count(seed, "seed"))
    return lo + (hi - lo) * rng.random((count, 3))


def grid(shape: tuple[int, int, int], spacing: float,
         origin: npt.ArrayLike = (0.0, 0.0, 0.0)) -> npt.NDArray[np.float64]:
    """A regular lattice of ``nx * ny * nz`` positions [m], no springs.

    Parameters
    ----------
    shape : (int, int, int)
        Particles along x, y and z, each >= 1.
    spacing : float
        Distance between neighbours [m], > 0.
    origin : array_like, shape (3,)
        Position of particle 0 [m].

    Returns
    -------
    ndarray, shape (nx * ny * nz, 3)
        Particle ``(i, j, k)`` has index ``(i * ny + j) * nz + k``.
    """
    if len(shape) != 3:
        raise ValueError(f"shape: must be three integers (nx, ny, nz), got {shape!r}")
    nx, ny, nz = (_checks.count(s, f"shape[{a}]", low=1) for a, s in enumerate(shape))
    h = _checks.scalar(spacing, "spacing", low=0.0, low_open=True)
    o = _checks.vec3(origin, "origin")
    _fits(o, h, (nx, ny, nz))
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    return o + h * np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1).astype(np.float64)


def _fits(origin, spacing, shape):
    # The farthest particle, computed as the builders compute it.
    with np.errstate(over="ignore"):
        far = origin + spacing * (np.array(shape, dtype=np.float64) - 1.0)
    if not np.all(np.isfinite(far)):
        raise ValueError(f"spacing: the lattice reaches {far} m, beyond float64; "
                         "use a smaller spacing or origin")


def cloth(shape: tuple[int, int], spacing: float,
          origin: npt.ArrayLike = (0.0, 0.0, 0.0)
          ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.int64],
                     npt.NDArray[np.int64]]:
    """A flat rectangular grid in the x-y plane, with its springs.

    Parameters
    ----------
    shape : (int, int)
        Particles along x and y, each >= 2.
    spacing : float
        Distance between neighbours [m], > 0.
    origin : array_like, shape (3,)
        Position of particle 0 [m].

    Returns
    -------
    x : ndarray, shape (nx * ny, 3)
        Positions; particle ``(i, j)`` has index ``i * ny + j``.
    structural : ndarray of int64, shape (M1, 2)
        Springs between neighbours along x and along y.
    shear : ndarray of int64, shape (M2, 2)
        Springs along both diagonals of every cell.
    corners : ndarray of int64, shape (4,)
        Indices of the four corner particles.
    """
    if len(shape) != 2:
        raise ValueError(f"shape: must be two integers (nx, ny), got {shape!r}")
    nx = _checks.count(shape[0], "shape[0]", low=2)
    ny = _checks.count(shape[1], "shape[1]", low=2)
    h = _checks.scalar(spacing, "spacing", low=0.0, low_open=True)
    o = _checks.vec3(origin, "origin")
    _fits(o, h, (nx, ny, 1))
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    x = np.stack([o[0] + h * i.ravel(), o[1] + h * j.ravel(), np.full(nx * ny, o[2])], axis=1)
    idx = (i * ny + j)
    structural = np.concatenate([
        np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], axis=1),
        np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1)])
    shear = np.concatenate([
        np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()], axis=1),
        np.stack([idx[1:, :-1].ravel(), idx[:-1, 1:].ravel()], axis=1)])
    corners = np.array([idx[0, 0], idx[0, -1], idx[-1, 0], idx[-1, -1]], dtype=np.int64)
    return x, structural.astype(np.int64), shear.astype(np.int64), corners
