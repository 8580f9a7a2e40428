"""Scene's checkpoint methods, ``save`` and ``load`` (a mixin of
:class:`~fastparticles.scene.Scene`; the work is in ``fastparticles.checkpoint``,
imported when called: it sits above the Scene)."""

from __future__ import annotations

import os
from typing import Any, Self

__all__ = ["Checkpoints"]


class Checkpoints:
    """Scene's ``save`` and ``load`` (see :class:`~fastparticles.scene.Scene`)."""

    def save(self, path: str | os.PathLike[str]) -> str:
        """Write an exact checkpoint (one ``.npz`` file), atomically.

        Parameters
        ----------
        path : str or os.PathLike
            The file to write; must end in ``.npz`` (a name without a suffix
            gets ``.npz`` appended, any other suffix is a ``ValueError``).
            Its directory must exist.

        Returns
        -------
        str
            The path written (with the ``.npz`` that was appended, if any).

        Notes
        -----
        The data go to a temporary file in the same directory, are flushed
        to disk and renamed over ``path``: on any failure (full disk, ...)
        the temporary file is removed, a checkpoint already at ``path`` is
        left intact and the ``OSError`` names ``path``.  Force fields are
        stored by ``module:qualname`` only, as a name to match on load:
        :meth:`load` never imports them, so pass them back with ``fields=``.
        """
        from . import checkpoint

        return checkpoint.save(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str], fields: Any = None,
             pair_forces: Any = None) -> Self:
        """A scene from a checkpoint; resuming it gives the same bits as the
        uninterrupted run.

        Parameters
        ----------
        path : str or os.PathLike
            A file written by :meth:`save`.  It is treated as untrusted:
            nothing named in it is imported or called, only the known
            members are read (sizes checked first), and every value is
            checked like input to the public API.
        fields : dict, list or numba dispatcher, optional
            The functions of the checkpoint's force fields, handed back:
            a dict keyed by the field's index (0, 1, ...) or by its stored
            ``'module:qualname'``, or a list of ``@numba.njit`` functions
            matched by their own ``module:qualname``.  A dict key that names
            no stored field is a ``ValueError``; extra functions in a list
            are ignored.
        pair_forces : dict, list or numba dispatcher, optional
            The functions of the checkpoint's ``PairForce`` records, handed
            back the same way (keyed by the pair force's index or stored
            ``'module:qualname'``).  Radii, the Box, ``LennardJones`` and
            ``Contact`` are data and come back by themselves.

        Raises
        ------
        ValueError
            The file is not a valid checkpoint (the message names the file
            and the field), or a stored force field was not passed back (the
            message says how to pass it).
        TypeError
            ``fields`` is not a dict, list or ``@numba.njit`` function.
        OSError
            The file cannot be opened (missing, permissions).

        See ``docs/checkpoints.md`` for what loading guarantees.
        """
        from . import checkpoint

        return checkpoint.load(cls, path, fields=fields, pair_forces=pair_forces)

