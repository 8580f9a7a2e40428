"""The ``hdf5`` writer (h5py).

An HDF5 output is appended and flushed at every record (in SWMR mode), so the
partial of a run in progress can be read, up to its last record, with
``h5py.File(writer.tmp, "r", swmr=True)``.
"""

import os

import numpy as np

from .base import _Writer
from .targets import need


class _Hdf5(_Writer):
    fmt = "hdf5"

    def _open(self):
        h5py = need("h5py", "hdf5", "--format hdf5")
        self.file = None
        self.file = f = h5py.File(self.tmp, "w", libver="latest")
        # One frame per chunk (split when a frame is over ~1 MiB), so appending
        # a record writes whole chunks and a reader never sees a torn frame.
        rows = max(1, min(self.n, (1 << 20) // (3 * self.dtype.itemsize)))
        self.sets = {"t": f.create_dataset("t", (0,), np.float64, maxshape=(None,),
                                           chunks=(1024,))}
        for name in ("x", "v") if self.record_v else ("x",):
            self.sets[name] = f.create_dataset(name, (0, self.n, 3), self.dtype,
                                               maxshape=(None, self.n, 3),
                                               chunks=(1, rows, 3) if self.n else None)
        if self.record_energy:
            self.sets["energy"] = f.create_dataset("energy", (0, 3), np.float64,
                                                   maxshape=(None, 3), chunks=(1024, 3))
        f.create_dataset("springs", data=self.springs)
        if self.radius is not None:
            f.create_dataset("radius", data=self.radius)
        f.attrs["meta"] = self.meta
        f.swmr_mode = True

    def _write(self, t, x, v=None, energy=None):
        k = self.frames
        for name, value in (("x", x), ("v", v), ("energy", energy), ("t", t)):
            # t last: it counts the records
            if name in self.sets:
                ds = self.sets[name]
                ds.resize(k + 1, axis=0)
                ds[k] = value
        self.file.flush()

    def _finish(self):
        self.file.flush()  # a full disk fails here, while the file can still be closed

    def _close(self, discard=False):
        f, self.file = getattr(self, "file", None), None
        if f is None:
            return
        if discard and self.tmp is not None:
            # After a failed write (ENOSPC) HDF5's close flushes again, fails,
            # and leaves the file open in the library, which then crashes
            # (SIGSEGV) when it is closed again, at the latest at exit.  Emptying
            # our own partial first frees the space that closing needs.
            try:
                os.truncate(self.tmp, 0)
            except OSError:
                pass
        f.close()
