"""The writer of each format: :func:`open_writer`."""

from .hdf5 import _Hdf5
from .npz import _Npz
from .vtk import _Vtk


_WRITERS = {"npz": _Npz, "hdf5": _Hdf5, "vtk": _Vtk}


def open_writer(fmt, path, n, dtype, record_v=False, springs=(), meta=None, force=False,
                record_energy=False, mass=None, radius=None):
    """A writer of ``fmt`` for ``n`` particles at ``path``.

    ``write(t, x, v, energy)`` per frame; use it as a context manager
    (commits on success, removes its partial output on error).  Raises
    :class:`OutputRefused` at once when ``path`` cannot be written (see
    :func:`check_target`; ``force`` replaces an existing output) or another
    process is writing it; ``write`` and the commit raise :class:`OutputError`
    when the disk is full or a write fails.

    Parameters
    ----------
    record_v : bool
        Store the velocities given to ``write`` (output key ``v``).
    springs : array_like of int, shape (M, 2)
        Particle pairs (lines in a picture or in ParaView).
    meta : dict
        Stored as JSON (``meta``).
    record_energy : bool
        Store the energies given to ``write``, (K, 3) [J] (output key ``energy``).
    mass, radius : array_like, shape (N,) or scalar, optional
        Per-particle mass [kg] and radius [m], written as VTK point data
        (other formats ignore them).
    """
    return _WRITERS[fmt](path, n, dtype, record_v, springs, meta, force, record_energy, mass,
                         radius)
