"""Recorded runs: :class:`Trajectory`, saved and loaded in every output format."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, Optional

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from .scene import Scene

__all__ = ["Trajectory", "Energy", "load_trajectory", "trajectory_energies"]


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
    energy : ndarray, shape (K, 3) or None
        Kinetic, potential and total energy of each frame [J], when asked for
        (:meth:`with_energies`, :func:`trajectory_energies`).
    """

    t: np.ndarray
    x: np.ndarray
    v: Optional[np.ndarray] = None
    steps: int = 0
    energy: Optional[np.ndarray] = None

    def __len__(self) -> int:
        return self.t.shape[0]

    def with_energies(self, scene: Scene) -> Trajectory:
        """This trajectory with :attr:`energy` filled in for ``scene``'s forces.

        See :func:`trajectory_energies` (needs recorded velocities).
        """
        return dataclasses.replace(self, energy=trajectory_energies(scene, self))

    def save(self, path: str | os.PathLike[str], format: str | None = None,
             springs: npt.ArrayLike = (), meta: dict[str, Any] | None = None,
             force: bool = False, mass: npt.ArrayLike | None = None,
             radius: npt.ArrayLike | None = None) -> str:
        """Write the trajectory as a run output: ``.npz``, ``.h5`` or ``.pvd`` (VTK).

        The writers of ``fastparticles run`` are used, with their promises: the
        file appears under ``path`` only when complete, an existing one is
        refused unless ``force``, and nothing that fastparticles did not write
        is replaced.  :func:`load_trajectory` reads it back.

        Parameters
        ----------
        path : str or os.PathLike
            The output.  A VTK output is the index ``path`` (``run.pvd``) and
            the folder of frames beside it (``run/``).
        format : {"npz", "hdf5", "vtk"}, optional
            Default: from the suffix of ``path``.
        springs : array_like of int, shape (M, 2)
            Particle pairs to store (lines in pictures and in ParaView).
        meta : dict, optional
            Stored with the frames (JSON); ``steps`` is added.
        force : bool
            Replace an existing output.
        mass, radius : array_like, shape (N,) or scalar, optional
            Per-particle mass [kg] and radius [m], VTK point data.

        Returns
        -------
        str
            ``path``.

        Raises
        ------
        ValueError
            Unknown format or suffix, or arrays of inconsistent shapes.
        fastparticles.outputs.OutputRefused
            ``path`` exists (without ``force``), its directory is missing, or
            another process writes it.
        fastparticles.outputs.OutputError
            Writing failed (disk full): nothing is left under ``path``.
        """
        from . import outputs

        x = np.asarray(self.x)
        t = np.asarray(self.t, np.float64)
        if x.ndim != 3 or x.shape[2] != 3 or t.shape != (x.shape[0],):
            raise ValueError(f"x: must have shape (K, N, 3) with t of shape (K,), got x "
                             f"{x.shape} and t {t.shape}")
        k, n = x.shape[0], x.shape[1]
        v = None if self.v is None else np.asarray(self.v)
        if v is not None and v.shape != x.shape:
            raise ValueError(f"v: must have the shape of x {x.shape}, got {v.shape}")
        e = None if self.energy is None else np.asarray(self.energy, np.float64)
        if e is not None and e.shape != (k, 3):
            raise ValueError(f"energy: must have shape ({k}, 3), got {e.shape}")
        fmt = outputs.format_for(path, format)
        info = dict(meta or {})
        info["steps"] = int(self.steps)
        with outputs.open_writer(fmt, path, n, x.dtype, v is not None, springs, info, force,
                                 record_energy=e is not None, mass=mass,
                                 radius=radius) as w:
            for j in range(k):
                w.write(t[j], x[j], None if v is None else v[j], None if e is None else e[j])
        return str(path)


def load_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """Read a :class:`Trajectory` from a run output or :meth:`Trajectory.save`.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.npz``, ``.h5`` or ``.pvd`` output (or a VTK output directory of
        earlier versions).

    Returns
    -------
    Trajectory
        ``t``, ``x``, ``v`` (None unless stored), ``steps`` (from the stored
        metadata, 0 if absent) and ``energy`` (None unless stored).  Values
        are the stored bits; a VTK output's times come from its
        ``meta.json`` (exact), else from the index (15 digits).
    """
    from . import outputs

    r = outputs.load(path)
    return Trajectory(t=np.asarray(r.t, np.float64), x=r.x, v=r.v,
                      steps=int(r.meta.get("steps", 0)), energy=r.energy)


def trajectory_energies(scene: Scene, traj: Trajectory) -> npt.NDArray[np.float64]:
    """Kinetic, potential and total energy [J] of each frame of ``traj``.

    Computed as :meth:`Scene.energy` does, with ``scene``'s masses and forces
    (gravity and springs count in the potential): each frame's positions and
    velocities are put into the scene, its energy read, and the scene's own
    state put back (also after an error), bit for bit.

    Parameters
    ----------
    scene : Scene
        The scene that ran ``traj`` (same particles).
    traj : Trajectory
        Frames with velocities (``record_v=True``).

    Returns
    -------
    ndarray, shape (K, 3)
        ``[kinetic, potential, total]`` per frame.

    Raises
    ------
    ValueError
        ``traj`` has no velocities, or its particle count is not the scene's.
    """
    if traj.v is None:
        raise ValueError("traj.v: the energies need velocities; record them with "
                         "scene.run(..., record_v=True)")
    x, v = np.asarray(traj.x), np.asarray(traj.v)
    if x.ndim != 3 or x.shape[1:] != (scene.n, 3) or v.shape != x.shape:
        raise ValueError(f"traj: frames of shape {x.shape[1:]} (v {v.shape[1:]}) do not fit "
                         f"the scene's {scene.n} particles; pass the scene that ran it")
    out = np.empty((x.shape[0], 3))
    x0, v0 = scene.x.copy(), scene.v.copy()
    try:
        for j in range(x.shape[0]):
            scene.x, scene.v = x[j], v[j]
            out[j] = tuple(scene.energy())
    finally:
        scene.x, scene.v = x0, v0
    return out


class Energy(NamedTuple):
    """Energies of a scene [J]: ``kinetic + potential = total``; potential
    counts gravity (``-sum m G.x``) and springs (``sum 1/2 ks (L - r)^2``)."""

    kinetic: float
    potential: float
    total: float
