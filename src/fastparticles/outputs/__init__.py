"""Run outputs: ``npz``, ``hdf5`` (h5py) and ``vtk`` (meshio), written atomically.

What an output path is promised (see docs/reliability.md):

* An existing output is refused before the run starts unless ``force`` is
  given; something that is not an output fastparticles wrote (a directory
  where a file goes, a link, a device, a user's file, a directory with files
  fastparticles did not write) is refused even then.  Nothing but an output
  of fastparticles is ever deleted or replaced.
* Every writer builds its output under a name of its own beside ``PATH``
  (``PATH.partial-<pid>-<random>``, see :attr:`.base._Writer.tmp`) and moves it to
  ``PATH`` only when the run has finished, so a failed or interrupted run
  leaves nothing under the final name.  A run that is killed (kill -9, power
  loss) leaves its partial: it is never removed by another run, since only its
  own writer can know it is abandoned.
* One writer at a time per output: a lock beside it (``.<name>.lock``, an
  ``fcntl.flock`` that dies with its process) makes a second writer fail at
  its start with :class:`OutputRefused`.  The lock file is never opened
  through a link, nor written or removed unless it is a lock file (see
  :class:`.locks._Lock`).  Without ``force``, an output that
  appears under ``PATH`` meanwhile (written by something else) is kept, and
  the run's frames stay in its partial, named in the error.
* A write that fails (disk full, I/O error) removes the partial and raises
  :class:`OutputError`.

Every output holds ``t`` (K,) [s] and ``x`` (K, N, 3) [m], ``v`` (K, N, 3)
[m/s] when asked for, ``energy`` (K, 3) [J] (kinetic, potential, total) when
asked for, ``springs`` (M, 2) (particle pairs, for pictures) and ``meta`` (a
JSON text: scene file, method, dt, steps).

The package's modules: :mod:`.targets` (formats, output paths, the checks
before a run and the rules of ``force``), :mod:`.locks` (one writer per
output, removing abandoned partials), :mod:`.base` (what every writer does:
the partial, commit, abort), :mod:`.npz`, :mod:`.hdf5` and :mod:`.vtk` (one
writer per format), :mod:`.writers` (:func:`open_writer`) and :mod:`.read`
(:func:`load`).
"""

from .locks import lock, remove_abandoned
from .read import Result, load
# need is not public (not in __all__), but runner, batch and render import it from here.
from .targets import (FORMATS, MissingExtra, OutputError, OutputRefused, check_target,
                      format_for, frames_dir, need, output_path)
from .writers import open_writer

__all__ = ["FORMATS", "MissingExtra", "OutputError", "OutputRefused", "Result", "format_for",
           "output_path", "frames_dir", "check_target", "lock", "open_writer", "remove_abandoned",
           "load"]
