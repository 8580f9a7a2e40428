"""What every writer does: its partial beside the output, the lock, writing
frames, commit (publish under the final name) and abort."""

import json
import os
import shutil
import tempfile

import numpy as np

from .locks import lock
from .targets import OutputError, OutputRefused, _not_ours, _why, check_target


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


class _Writer:
    #: The output is a directory (vtk) rather than a file.
    is_dir = False

    def __init__(self, path, n, dtype, record_v, springs, meta, force=False,
                 record_energy=False, mass=None, radius=None):
        self.path, self.force = str(path), force
        self.n, self.dtype, self.record_v = n, np.dtype(dtype), record_v
        self.record_energy = record_energy
        self.mass = None if mass is None else self._per_particle(mass, "mass")
        self.radius = None if radius is None else self._per_particle(radius, "radius")
        self.springs = np.asarray(springs, np.int64).reshape(-1, 2)
        self.meta = json.dumps(meta or {})
        self.frames = 0
        self.tmp = None
        check_target(self.path, self.fmt, force)
        self.lock = lock(self.path, f"--out {self.path}: another fastparticles process is "
                                    "writing it; wait for it to end or choose another --out")
        try:
            check_target(self.path, self.fmt, force)  # again, now that it is ours
            parent = os.path.dirname(os.path.abspath(self.path))
            prefix = f"{os.path.basename(self.path)}.partial-{os.getpid()}-"
            try:
                if self.is_dir:
                    self.tmp = tempfile.mkdtemp(prefix=prefix, dir=parent)
                    os.chmod(self.tmp, 0o777 & ~_umask())
                else:
                    fd, self.tmp = tempfile.mkstemp(prefix=prefix, dir=parent)
                    os.fchmod(fd, 0o666 & ~_umask())
                    os.close(fd)
            except OSError as e:
                raise OutputRefused(f"--out {self.path}: cannot create a file in {parent}: "
                                    f"{_why(e)}") from None
            self._open()
        except BaseException:
            self.abort()
            raise

    def _per_particle(self, value, name):
        a = np.array(np.broadcast_to(np.asarray(value, np.float64), (self.n,)))
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"{name}: must be finite and >= 0 for each of the {self.n} "
                             "particles")
        return a

    def _open(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self.commit()
        else:
            self.abort()
        return False

    def _failed(self, e, when):
        """Discard the partial and raise OutputError for ``e`` (raised ``when``)."""
        self.abort()
        raise OutputError(f"--out {self.path}: {when} failed: {_why(e)}; nothing was written "
                          "under that name") from e

    def write(self, t, x, v=None, energy=None):
        """Record a frame at time ``t`` [s]: ``x`` (N, 3) [m], ``v`` (N, 3) [m/s]
        (used when the writer records velocities), ``energy`` (3,) [J]: kinetic,
        potential, total (needed when it records energies)."""
        if self.record_energy:
            if energy is None:
                raise ValueError("energy: this writer records energies; pass the frame's "
                                 "(kinetic, potential, total)")
            energy = np.asarray(energy, np.float64).reshape(3)
        try:
            self._write(t, x, v, energy)
        except Exception as e:
            self._failed(e, f"writing frame {self.frames}")
        self.frames += 1

    def abort(self):
        """Drop the partial output (only this writer's own) and the lock."""
        try:
            self._close(discard=True)
        except Exception:
            pass  # the partial is removed below all the same
        finally:
            tmp, self.tmp = self.tmp, None
            if tmp is not None:
                if self.is_dir:
                    shutil.rmtree(tmp, ignore_errors=True)  # our mkdtemp's, and only that
                else:
                    try:
                        os.remove(tmp)
                    except OSError:
                        pass
            self.lock.release()

    def commit(self):
        """Finish the output and move it to its final name."""
        if self.tmp is None:
            raise OutputError(f"--out {self.path}: the writer was closed")
        try:
            self._finish()
            self._close()
        except Exception as e:
            self._failed(e, "finishing the output")
        try:
            self._publish()
        except OSError as e:  # e.g. a directory appeared under the name meanwhile
            tmp, self.tmp = self.tmp, None
            raise OutputError(f"--out {self.path}: cannot move the output into place: "
                              f"{_why(e)}" + (f"; this run's output is at {tmp}" if tmp else "")
                              ) from e
        finally:
            self.lock.release()

    def _appeared(self):
        tmp, self.tmp = self.tmp, None  # the run's frames: kept, the user's
        raise OutputError(f"--out {self.path}: appeared while the run wrote it (not by "
                          f"fastparticles) and is kept; this run's output is at {tmp}")

    def _publish(self):
        if self.force:
            if not os.path.isdir(self.path) and _not_ours(self.path, self.fmt):
                self._appeared()  # not ours (any more): kept
            os.replace(self.tmp, self.path)
            self.tmp = None
            return
        # A hard link fails if the name exists: nothing that appeared meanwhile
        # is replaced.  Where links are not supported, check, then rename.
        try:
            os.link(self.tmp, self.path)
        except FileExistsError:
            self._appeared()
        except OSError:
            if os.path.lexists(self.path):
                self._appeared()
            os.rename(self.tmp, self.path)
        else:
            os.remove(self.tmp)
        self.tmp = None

    def _finish(self):
        pass

    def _close(self, discard=False):
        pass
