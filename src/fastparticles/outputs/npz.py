"""The ``npz`` writer: frames kept in memory, saved at commit."""

import os

import numpy as np

from .base import _Writer


class _Npz(_Writer):
    fmt = "npz"

    def _open(self):
        self.t, self.x, self.v, self.e = [], [], [], []

    def _write(self, t, x, v=None, energy=None):
        self.t.append(float(t))
        self.x.append(np.array(x, self.dtype))
        if self.record_v:
            self.v.append(np.array(v, self.dtype))
        if self.record_energy:
            self.e.append(energy)

    def _finish(self):
        arrays = dict(t=np.array(self.t, np.float64),
                      x=np.array(self.x, self.dtype).reshape(-1, self.n, 3),
                      springs=self.springs, meta=np.array(self.meta))
        if self.record_v:
            arrays["v"] = np.array(self.v, self.dtype).reshape(-1, self.n, 3)
        if self.record_energy:
            arrays["energy"] = np.array(self.e, np.float64).reshape(-1, 3)
        if self.radius is not None:
            arrays["radius"] = self.radius
        with open(self.tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
