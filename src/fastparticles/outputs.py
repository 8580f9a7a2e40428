"""Run outputs: ``npz``, ``hdf5`` (h5py) and ``vtk`` (meshio), written atomically.

What an output path is promised (see docs/reliability.md):

* An existing output is refused before the run starts unless ``force`` is
  given; something that is not an output fastparticles wrote (a directory
  where a file goes, a link, a device, a user's file, a directory with files
  fastparticles did not write) is refused even then.  Nothing but an output
  of fastparticles is ever deleted or replaced.
* Every writer builds its output under a name of its own beside ``PATH``
  (``PATH.partial-<pid>-<random>``, see :attr:`_Writer.tmp`) and moves it to
  ``PATH`` only when the run has finished, so a failed or interrupted run
  leaves nothing under the final name.  A run that is killed (kill -9, power
  loss) leaves its partial: it is never removed by another run, since only its
  own writer can know it is abandoned.
* One writer at a time per output: a lock beside it (``.<name>.lock``, an
  ``fcntl.flock`` that dies with its process) makes a second writer fail at
  its start with :class:`OutputRefused`.  The lock file is never opened
  through a link, nor written or removed unless it is a lock file (see
  :class:`_Lock`).  Without ``force``, an output that
  appears under ``PATH`` meanwhile (written by something else) is kept, and
  the run's frames stay in its partial, named in the error.
* A write that fails (disk full, I/O error) removes the partial and raises
  :class:`OutputError`.

An HDF5 output is appended and flushed at every record (in SWMR mode), so the
partial of a run in progress can be read, up to its last record, with
``h5py.File(writer.tmp, "r", swmr=True)``.

Every output holds ``t`` (K,) [s] and ``x`` (K, N, 3) [m], ``v`` (K, N, 3)
[m/s] when asked for, ``energy`` (K, 3) [J] (kinetic, potential, total) when
asked for, ``springs`` (M, 2) (particle pairs, for pictures) and ``meta`` (a
JSON text: scene file, method, dt, steps).

A VTK output follows ParaView's convention for a time series: ``--out
run.pvd`` writes the index file ``run.pvd`` and, beside it, the folder
``run/`` of frames ``run_00000.vtu``, ... (referenced from the index by the
relative path ``run/run_00000.vtu``) plus ``meta.json``.  Both are the
output: refused, replaced (with ``force``) and published together, the
frames folder first and the index last, so an index under the final name
always has its frames.  Each frame has the point data ``id`` (int64),
``mass`` [kg] and ``radius`` [m] when given, and ``velocity`` [m/s] when
recorded.  The index gives each time with 15 significant digits (``0.12``,
not ``0.12000000000000001``); ``meta.json`` keeps the exact float64 times
(``frame_times``) and energies (``frame_energy``), which :func:`load` uses.
"""

import errno
import json
import os
import re
import shutil
import stat
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Optional

import numpy as np

try:
    import fcntl
except ImportError:  # not on POSIX: no lock, the other promises hold
    fcntl = None

__all__ = ["FORMATS", "MissingExtra", "OutputError", "OutputRefused", "Result", "format_for",
           "output_path", "frames_dir", "check_target", "lock", "open_writer", "remove_abandoned",
           "load"]

#: Format name -> file name suffix of its output (``vtk``: the ``.pvd`` index,
#: with a folder of frames beside it).
FORMATS = {"npz": ".npz", "hdf5": ".h5", "vtk": ".pvd"}
_BY_SUFFIX = {".npz": "npz", ".h5": "hdf5", ".hdf5": "hdf5", ".pvd": "vtk"}
_EXTRA = {"hdf5": ("h5py", "hdf5"), "vtk": ("meshio", "vtk")}


class MissingExtra(RuntimeError):
    """An optional library that a format or command needs is not installed."""


class OutputError(RuntimeError):
    """An output could not be written (disk full, I/O error); nothing is left
    under its final name.  The message names the path and the cause."""


class OutputRefused(OutputError):
    """An output cannot be started: it exists, its directory is missing or not
    writable, or another process is writing it.  Raised before the run."""


def need(module, extra, what):
    """Import ``module`` or raise :class:`MissingExtra` naming the extra to install."""
    try:
        return __import__(module)
    except ImportError:
        raise MissingExtra(f"{what} needs {module}, which is not installed; install it with "
                           f"pip install 'fastparticles[{extra}]'") from None


def format_for(path, fmt=None):
    """The format for an output ``path``: ``fmt`` if given, else from its suffix."""
    suffix = os.path.splitext(str(path))[1].lower()
    if fmt is not None:
        if fmt not in FORMATS:
            raise ValueError(f"format: must be one of {', '.join(FORMATS)}, got {fmt!r}")
        if fmt == "vtk" and suffix != ".pvd":
            raise ValueError(_pvd_hint(path))
        return fmt
    if suffix == ".vtk":
        raise ValueError(_pvd_hint(path))
    if suffix not in _BY_SUFFIX:
        raise ValueError(f"--out {path}: cannot tell the format from the suffix {suffix!r}; "
                         f"end the name with {', '.join(_BY_SUFFIX)} or pass --format")
    return _BY_SUFFIX[suffix]


def _pvd_hint(path):
    stem = os.path.splitext(str(path))[0]
    return (f"--out {path}: a VTK output is a ParaView collection: name its index "
            f"{stem}.pvd (the frames go to the folder {stem}{os.sep} beside it)")


def frames_dir(path):
    """The folder of frames of the VTK output ``path`` (``run.pvd`` -> ``run``)."""
    return os.path.splitext(str(path))[0]


def output_path(directory, stem, fmt):
    """Where batch puts a scene's output: ``DIR/<stem>.<suffix>``."""
    return os.path.join(directory, stem + FORMATS[fmt])


def _why(e):
    """The cause of an OSError (or an h5py error wrapping one), in words."""
    if isinstance(e, OSError) and e.strerror:
        return e.strerror
    text = str(e)
    m = re.search(r"errno = (\d+)", text)
    if m:
        return os.strerror(int(m.group(1)))
    return text.splitlines()[0] if text else type(e).__name__


def _vtk_names(stem):
    """What a vtk frames folder (or a vtk writer's partial) holds: frames, the
    .pvd index, meta.json."""
    frame = re.compile(re.escape(stem) + r"_\d{5,}\.vtu\Z")
    return lambda name: bool(frame.match(name)) or name in (stem + ".pvd", "meta.json")


def _foreign_files(path, stem):
    """Entries of the directory ``path`` that a vtk writer of ``stem`` would not
    write (empty when it looks like our output, or is empty)."""
    ours = _vtk_names(stem)
    return sorted(n for n in os.listdir(path)
                  if not ours(n) or not os.path.isfile(os.path.join(path, n))
                  or os.path.islink(os.path.join(path, n))
                  or (n == "meta.json" and not _our_meta(os.path.join(path, n))))


def check_target(path, fmt, force=False):
    """Refuse an output ``path`` that the run could not create, before the run.

    Raises :class:`OutputRefused` when the directory of ``path`` is missing or
    not a directory, when ``path`` exists (unless ``force``), and, even with
    ``force``, when ``path`` is not something a ``fmt`` writer writes: a
    directory where a file goes, or a frames folder holding other files than
    a vtk output's.  A vtk output is two paths, ``path`` (the ``.pvd`` index)
    and its frames folder (:func:`frames_dir`): both are checked.
    """
    path = str(path)
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        what = "is not a directory" if os.path.lexists(parent) else "does not exist"
        raise OutputRefused(f"--out {path}: the directory {parent} {what}; create it first")
    if fmt == "vtk":
        _check_vtk_target(path, force)
        return
    if not os.path.lexists(path):
        return
    if os.path.isdir(path):
        raise OutputRefused(f"--out {path}: is a directory; --out names the {fmt} file to "
                            f"write, e.g. {os.path.join(path, 'run' + FORMATS[fmt])}")
    if not force:
        raise OutputRefused(f"--out {path}: exists; pass --force to replace it, or choose "
                            "another --out")
    why = _not_ours(path, fmt)
    if why:
        raise OutputRefused(_refused_even_with_force(path, why))


def _refused_even_with_force(path, why):
    return (f"--out {path}: {why}; --force replaces only an output that fastparticles "
            "wrote: remove it yourself or choose another --out")


#: The members of an npz output: those it always has, and all it may have.
_NPZ_NEEDS, _NPZ_MAY = {"t", "x", "meta"}, {"t", "x", "v", "energy", "springs", "meta"}
#: The datasets of an HDF5 output (and its attribute ``meta``).
_H5_NEEDS, _H5_MAY = {"t", "x"}, {"t", "x", "v", "energy", "springs"}


def _json_object(text):
    try:
        return isinstance(json.loads(text), dict)
    except (TypeError, ValueError):
        return False


def _not_ours(path, fmt):
    """Why the existing ``path`` is not a ``fmt`` output that fastparticles
    wrote (a str), or None if it is one.  Only reads ``path``, and only a
    regular file: a link, device or FIFO is never opened.

    An npz output is a zip of ``.npy`` members, ``t``, ``x`` and ``meta`` (a
    JSON object) and no others than ``v``, ``energy``, ``springs``; an HDF5
    output has the datasets ``t`` and ``x``, no others than those, and the
    attribute ``meta`` (a JSON object); a vtk index is a VTK collection.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    what = {"npz": "an npz output", "hdf5": "an HDF5 output", "vtk": "a ParaView collection"}
    no = f"is not {what[fmt]} of fastparticles"
    try:
        if fmt == "npz":
            import zipfile
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
            members = {n[:-4] for n in names if n.endswith(".npy")}
            if len(members) != len(names) or not _NPZ_NEEDS <= members <= _NPZ_MAY:
                return no
            with np.load(path, allow_pickle=False) as d:
                return None if _json_object(str(d["meta"])) else no
        if fmt == "hdf5":
            h5py = need("h5py", "hdf5", "--format hdf5")
            with h5py.File(path, "r") as f:
                keys = set(f.keys())
                ok = (_H5_NEEDS <= keys <= _H5_MAY
                      and _json_object(f.attrs.get("meta", None)))
            return None if ok else no
        root = ET.parse(path).getroot()
        return None if (root.tag == "VTKFile" and root.get("type") == "Collection") else no
    except MissingExtra:
        raise
    except Exception:  # not a zip, not HDF5, not XML, unreadable: not ours
        return no


def _our_meta(path):
    """Whether ``path`` is the ``meta.json`` of a vtk output: a regular file
    holding a JSON object with the list ``frame_times`` (which every vtk
    writer writes)."""
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return False
        with open(path) as fh:
            meta = json.load(fh)
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and isinstance(meta.get("frame_times"), list)


def _check_vtk_target(path, force):
    frames = frames_dir(path)
    if os.path.isdir(path):
        raise OutputRefused(f"--out {path}: is a directory; --out names the .pvd index to "
                            f"write, e.g. {os.path.join(path, 'run.pvd')}")
    existing = [p for p in (path, frames) if os.path.lexists(p)]
    if path in existing and force:
        why = _not_ours(path, "vtk")
        if why:
            raise OutputRefused(_refused_even_with_force(path, why))
    if frames in existing:
        if os.path.islink(frames) or not os.path.isdir(frames):
            raise OutputRefused(f"--out {path}: its frames folder {frames} exists and is not a "
                                "directory; remove it yourself or choose another --out")
        foreign = _foreign_files(frames, os.path.basename(frames))
        if foreign:
            raise OutputRefused(f"--out {path}: its frames folder {frames} holds files that "
                                f"fastparticles did not write ({', '.join(foreign[:3])}"
                                f"{', ...' if len(foreign) > 3 else ''}); it is not replaced, "
                                "even with --force: choose another --out")
        if force and not os.path.isfile(os.path.join(frames, "meta.json")):
            raise OutputRefused(_refused_even_with_force(
                path, f"its frames folder {frames} holds no output of fastparticles "
                      "(no meta.json)"))
    if existing and not force:
        what = "" if existing[0] == path else f" (its frames folder {frames})"
        raise OutputRefused(f"--out {path}: exists{what}; pass --force to replace it, or "
                            "choose another --out")


def remove_abandoned(path, pids):
    """Remove the partial outputs of ``path`` written by the processes ``pids``.

    Only for a caller that knows those processes have exited (a batch, of the
    workers it started and joined): their partials are then abandoned for
    sure.  Takes the lock of ``path`` first, so no writer is active on it;
    does nothing if one is.  A vtk partial loses only the files a vtk writer
    writes (then the directory, if that empties it).  Returns the names removed.
    """
    path = os.path.abspath(str(path))
    parent, base = os.path.split(path)
    mine = re.compile(re.escape(base) + r"\.partial-(\d+)-[A-Za-z0-9_]+\Z")
    ours = _vtk_names(os.path.splitext(base)[0])
    removed = []
    try:
        held = lock(path, "busy")
    except OutputRefused:
        return removed
    with held:
        for name in os.listdir(parent):
            m = mine.match(name)
            if not m or int(m.group(1)) not in pids:
                continue
            p = os.path.join(parent, name)
            try:
                if os.path.isdir(p) and not os.path.islink(p):
                    for f in os.listdir(p):
                        if ours(f) and os.path.isfile(os.path.join(p, f)):
                            os.remove(os.path.join(p, f))
                    os.rmdir(p)
                else:
                    os.remove(p)
                removed.append(name)
            except OSError:
                pass
    return removed


class _Lock:
    """An exclusive ``flock`` on ``name``, held until :meth:`release`; the
    kernel drops it when the process dies, so a killed run never blocks the
    next one.  ``busy`` is the message of the :class:`OutputRefused` raised
    when another process holds it.

    The lock file is never reached through a symbolic link, and a file under
    ``name`` is written, truncated or removed only when it is a lock file:
    one this process creates, or a regular file, with no other link, that is
    empty or holds a lock file's text (:data:`_LOCK_TEXT`, left by a run that
    was killed).  Anything else under ``name`` is refused, untouched.
    """

    def __init__(self, name, busy):
        self.name, self.fd = name, None
        if fcntl is None:
            return
        flags = os.O_RDWR | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
        while True:
            fd = self._open(flags)
            if fd is None:
                continue  # removed between two calls: try again
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                holder = _LOCK_TEXT.match(os.pread(fd, 64, 0).decode("ascii", "replace"))
                os.close(fd)
                if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise OutputRefused(busy + (f" (pid {holder.group(1)})"
                                                if holder and holder.group(1) else "")) from None
                raise OutputRefused(f"cannot lock {name}: {_why(e)}") from None
            # The holder before us removes the file when it is done: a lock on
            # that removed file would not exclude a third process, so retry.
            if self._same(fd):
                break
            os.close(fd)
        try:
            text = os.pread(fd, 64, 0).decode("ascii", "replace")
            if not _LOCK_TEXT.match(text):  # not a lock file (the holder checked too)
                raise OutputRefused(self._foreign("is not a fastparticles lock file"))
            os.ftruncate(fd, 0)
            os.write(fd, f"fastparticles lock, pid {os.getpid()}\n".encode())
        except OSError as e:  # a full disk: no run can start here
            self.fd = fd
            self.release()
            raise OutputRefused(f"cannot write {name}: {_why(e)}") from None
        except BaseException:
            os.close(fd)
            raise
        self.fd = fd

    def _foreign(self, what):
        return (f"{self.name} {what}; fastparticles keeps its lock there and does not touch "
                "it: remove or rename it yourself, or choose another --out")

    def _open(self, flags):
        """A descriptor of the lock file (created if missing), or None if it
        vanished meanwhile; OutputRefused for anything but a lock file."""
        try:
            return os.open(self.name, flags | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            pass
        except OSError as e:
            raise OutputRefused(f"cannot create {self.name}: {_why(e)}") from None
        try:
            st = os.lstat(self.name)
        except FileNotFoundError:
            return None
        if stat.S_ISLNK(st.st_mode):
            raise OutputRefused(self._foreign("is a symbolic link"))
        if not stat.S_ISREG(st.st_mode):
            raise OutputRefused(self._foreign("is not a regular file"))
        try:  # O_NONBLOCK: a FIFO swapped in since the lstat does not hang us
            fd = os.open(self.name, flags | getattr(os, "O_NONBLOCK", 0))
        except FileNotFoundError:
            return None
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise OutputRefused(self._foreign("is a symbolic link")) from None
            raise OutputRefused(f"cannot open {self.name}: {_why(e)}") from None
        st = os.fstat(fd)
        why = ("is not a regular file" if not stat.S_ISREG(st.st_mode) else
               "has other links" if st.st_nlink != 1 else
               "is not a fastparticles lock file"
               if not _LOCK_TEXT.match(os.pread(fd, 64, 0).decode("ascii", "replace"))
               else None)
        if why:
            os.close(fd)
            raise OutputRefused(self._foreign(why))
        return fd

    def _same(self, fd):
        """Whether ``fd`` is still the file under the lock's name."""
        try:
            now = os.lstat(self.name)
        except OSError:
            return False
        st = os.fstat(fd)
        return (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino)

    def release(self):
        if self.fd is not None:
            if self._same(self.fd):  # unlink while holding it (see __init__), and
                try:                 # only the file we hold, not one put there since
                    os.unlink(self.name)
                except OSError:
                    pass
            os.close(self.fd)
            self.fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


#: The text of a lock file: empty (just created), this version's pid line, or
#: an earlier version's bare pid.
_LOCK_TEXT = re.compile(r"(?:(?:fastparticles lock, pid )?(\d{1,10})\n)?\Z")


def lock(path, busy):
    """Hold the lock of ``path`` (a file ``.<name>.lock`` beside it) while used
    as a context manager; :class:`OutputRefused` with ``busy`` if it is held."""
    path = os.path.abspath(str(path))
    return _Lock(os.path.join(os.path.dirname(path), "." + os.path.basename(path) + ".lock"),
                 busy)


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
        with open(self.tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())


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


class _Vtk(_Writer):
    fmt = "vtk"
    #: The partial is a directory: the frames, then meta.json and the index.
    is_dir = True

    def _open(self):
        self.meshio = need("meshio", "vtk", "--format vtk")
        self.stem = os.path.basename(frames_dir(self.path))
        self.times, self.energies = [], []
        self.cells = [("vertex", np.arange(self.n, dtype=np.int64).reshape(-1, 1))]
        if len(self.springs):
            self.cells.append(("line", self.springs))
        self.point_data = {"id": np.arange(self.n, dtype=np.int64)}
        if self.mass is not None:
            self.point_data["mass"] = self.mass
        if self.radius is not None:
            self.point_data["radius"] = self.radius

    def _write(self, t, x, v=None, energy=None):
        name = f"{self.stem}_{self.frames:05d}.vtu"
        data = dict(self.point_data)
        if self.record_v:
            data["velocity"] = np.asarray(v)
        mesh = self.meshio.Mesh(np.asarray(x), self.cells if self.n else [], point_data=data)
        self.meshio.write(os.path.join(self.tmp, name), mesh, file_format="vtu")
        self.times.append((float(t), name))
        if self.record_energy:
            self.energies.append([float(e) for e in energy])

    def _finish(self):
        # ParaView's time-series index; meshio writes frames but not this.  The
        # index is written into the partial and moved beside the frames folder
        # when published, so its paths are relative to that place.  A time is
        # written with 15 significant digits: 0.1 + 0.02 shows as 0.12.
        root = ET.Element("VTKFile", type="Collection", version="0.1")
        coll = ET.SubElement(root, "Collection")
        for t, name in self.times:
            ET.SubElement(coll, "DataSet", timestep=format(t, ".15g"), part="0",
                          file=f"{self.stem}/{name}")
        ET.ElementTree(root).write(os.path.join(self.tmp, self.stem + ".pvd"),
                                   xml_declaration=True, encoding="utf-8")
        # The exact float64 times (and energies) for load: the .vtu files
        # meshio writes hold no field data.
        meta = json.loads(self.meta)
        meta["frame_times"] = [t for t, _ in self.times]
        if self.record_energy:
            meta["frame_energy"] = self.energies
        with open(os.path.join(self.tmp, "meta.json"), "w") as fh:
            json.dump(meta, fh)

    def _unpublish(self, frames):
        """Move the frames folder just published back into the partial."""
        try:
            os.rename(frames, self.tmp)
        except OSError:
            self.tmp = frames  # the message then names where the frames are

    def _publish(self):
        frames = frames_dir(self.path)
        index = os.path.join(frames, self.stem + ".pvd")
        if not self.force:
            if os.path.lexists(self.path) or os.path.lexists(frames):
                self._appeared()
            # The frames folder first, the index last: an index under its
            # final name always has its frames.  rename(2) would replace an
            # empty directory that appeared since this check; it never
            # replaces a non-empty one, nor a file.
            try:
                os.rename(self.tmp, frames)
            except OSError:
                if os.path.lexists(frames):
                    self._appeared()
                raise
            try:
                os.link(index, self.path)  # fails if the name exists
            except FileExistsError:
                self._unpublish(frames)
                self._appeared()
            except OSError:
                if os.path.lexists(self.path):
                    self._unpublish(frames)
                    self._appeared()
                os.rename(index, self.path)
            else:
                os.remove(index)
            self.tmp = None
            return
        try:
            check_target(self.path, "vtk", force=True)  # still only our files?
        except OutputRefused:
            self._appeared()
        # A directory cannot be renamed over a full one: move the old frames
        # into a fresh directory of ours, move the new ones in, then delete the
        # old one's files by name (only those a vtk writer writes).
        parent = os.path.dirname(os.path.abspath(self.path))
        old_home = None
        if os.path.lexists(frames):
            old_home = tempfile.mkdtemp(prefix=f"{os.path.basename(self.path)}.old-"
                                               f"{os.getpid()}-", dir=parent)
            os.rename(frames, os.path.join(old_home, "old"))
        try:
            os.rename(self.tmp, frames)
        except OSError:
            if old_home is not None:  # put the old frames back where they were
                try:
                    os.rename(os.path.join(old_home, "old"), frames)
                    os.rmdir(old_home)
                except OSError:
                    pass
            raise
        try:
            os.replace(index, self.path)
        except OSError:
            self._unpublish(frames)
            raise
        self.tmp = None
        if old_home is not None:
            old = os.path.join(old_home, "old")
            ours = _vtk_names(self.stem)
            for name in os.listdir(old):
                p = os.path.join(old, name)
                if (ours(name) and os.path.isfile(p) and not os.path.islink(p)
                        and (name != "meta.json" or _our_meta(p))):
                    os.remove(p)
            try:
                os.rmdir(old)
                os.rmdir(old_home)
            except OSError:  # something else put a file there meanwhile: leave it
                pass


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


@dataclass
class Result:
    """A run output read back: ``t`` (K,) [s], ``x`` (K, N, 3) [m], ``v`` or
    None, ``springs`` (M, 2), ``meta`` (dict), ``energy`` (K, 3) [J] or None."""

    t: np.ndarray
    x: np.ndarray
    v: Optional[np.ndarray]
    springs: np.ndarray
    meta: dict
    energy: Optional[np.ndarray] = None


def load(path):
    """Read an output written by ``fastparticles run`` or :meth:`Trajectory.save`.

    ``path`` is a ``.npz`` or ``.h5`` file, a ``.pvd`` index (its frames in
    the folder beside it), or a directory holding one ``.pvd`` index and its
    frames (the VTK layout of earlier versions).
    """
    path = str(path)
    if os.path.isdir(path):
        pvd = [p for p in os.listdir(path) if p.endswith(".pvd")]
        if len(pvd) != 1:
            raise ValueError(f"{path}: expected one .pvd index in the directory, found "
                             f"{len(pvd)}")
        return _load_pvd(os.path.join(path, pvd[0]), os.path.join(path, "meta.json"), path)
    fmt = format_for(path)
    if fmt == "vtk":
        index = os.path.realpath(path)  # its frames are beside the index itself
        return _load_pvd(index, os.path.join(frames_dir(index), "meta.json"),
                         frames_dir(index))
    if fmt == "npz":
        with np.load(path) as d:
            return Result(d["t"], d["x"], d["v"] if "v" in d else None,
                          d["springs"] if "springs" in d else np.zeros((0, 2), np.int64),
                          json.loads(str(d["meta"])) if "meta" in d else {},
                          d["energy"] if "energy" in d else None)
    h5py = need("h5py", "hdf5", "reading an HDF5 output")
    with h5py.File(path, "r", swmr=True) as f:
        k = f["t"].shape[0]  # x may be one record ahead of t while a run writes
        return Result(f["t"][:k], f["x"][:k], f["v"][:k] if "v" in f else None,
                      f["springs"][()] if "springs" in f else np.zeros((0, 2), np.int64),
                      json.loads(f.attrs.get("meta", "{}")),
                      f["energy"][:k] if "energy" in f else None)


def _load_pvd(index, meta_file, folder):
    """Read the frames the ``.pvd`` ``index`` names; each must lie in
    ``folder`` once links are resolved (ValueError otherwise)."""
    meshio = need("meshio", "vtk", "reading a VTK output")
    base = os.path.dirname(os.path.abspath(index))
    folder = os.path.realpath(folder)
    sets = ET.parse(index).getroot().iter("DataSet")
    t, x, v, springs = [], [], [], np.zeros((0, 2), np.int64)
    for ds in sets:
        name = ds.get("file") or ""
        if os.path.isabs(name) or ".." in re.split(r"[/\\]", name):
            raise ValueError(f"{index}: the frame {name!r} is outside the output's folder")
        real = os.path.realpath(os.path.join(base, name))
        if os.path.commonpath([real, folder]) != folder:  # e.g. through a symbolic link
            raise ValueError(f"{index}: the frame {name!r} is outside the output's folder "
                             f"{folder} (it resolves to {real}); not read")
        mesh = meshio.read(real)
        t.append(float(ds.get("timestep")))
        x.append(mesh.points)
        if "velocity" in mesh.point_data:
            v.append(mesh.point_data["velocity"])
        for block in mesh.cells:
            if block.type == "line":
                springs = block.data.astype(np.int64)
    meta = {}
    if os.path.exists(meta_file):
        with open(meta_file) as fh:
            meta = json.load(fh)
    exact = meta.pop("frame_times", None)
    if exact is not None and len(exact) == len(t) and np.allclose(exact, t, rtol=1e-14,
                                                                  atol=0):
        t = exact  # the index's times are rounded to 15 digits
    energy = meta.pop("frame_energy", None)
    energy = np.array(energy, np.float64).reshape(-1, 3) if energy is not None else None
    return Result(np.array(t, np.float64), np.array(x), np.array(v) if v else None, springs,
                  meta, energy)
