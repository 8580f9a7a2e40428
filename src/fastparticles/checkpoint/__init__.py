"""Exact checkpoints: one ``.npz`` file with everything a scene is.

Arrays are stored raw, so ``Scene.load`` rebuilds the same model and the
same plan and a resumed run gives the same bits as an uninterrupted one.
Writes go to a temporary file in the target's directory that is renamed
over the target only when complete, so a crash never leaves a half-written
checkpoint under the final name.

A checkpoint is untrusted input.  Loading one never imports a module and
never calls a function the caller did not pass in: force fields are stored
by name only, and come back through ``fields=``.  Only the known members of
the archive are read, each after its ``.npy`` header has been checked
against the sizes the other members imply, and every value is checked by
the same code that checks the public API.  Whatever is wrong with the
file, the error is a ``ValueError`` that names the file and the field.
"""

from .archive import FORMAT, VERSION
from .read import load
from .write import SUFFIX, save

__all__ = ["save", "load", "FORMAT", "VERSION", "SUFFIX"]
