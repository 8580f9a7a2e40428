"""Referenced particle files (``kind = "file"``): headers first, then the data.

Two NumPy formats are accepted, recognised by their first bytes (not by the
name): ``.npz`` (``numpy.savez``, compressed or not) with an array ``x`` of
shape (n, 3) or (frames, n, 3), optional ``v`` (the shape of ``x``, or (n,
3)) and ``mass`` ((n,) or a scalar); and ``.npy`` (``numpy.save``) holding
``x`` alone.  Only the array headers are parsed (a literal, never code) and
the raw data read; no pickle, so loading a file never runs anything from it.
Of a (frames, n, 3) array only the chosen frame is read.
"""

import math
import os
import stat
import zipfile
import zlib

import numpy as np

_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK\x03\x04"
FIX = ("give an .npz with x (n, 3) or (frames, n, 3), optional v and mass, "
       "or an .npy of x")
# What reading a broken or hostile zip/npy can raise; anything else is a bug.
READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError,
               zlib.error)


class FileProblem(Exception):
    """A referenced file is not usable; the message says why and how to fix it."""


def _npy_header(fh, name):
    """(shape, fortran_order, dtype) from an .npy header, leaving ``fh`` at the data."""
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise FileProblem(f"array {name!r} is in .npy format version {version}, not read "
                          "here; save it with numpy.save or numpy.savez")
    if dtype.kind not in "iuf" or dtype.hasobject:
        raise FileProblem(f"array {name!r} holds {dtype} values; it must hold real numbers "
                          "(int or float; object arrays are never loaded)")
    if any(d < 0 for d in shape):
        raise FileProblem(f"array {name!r} has a negative dimension in its header {shape}")
    return tuple(int(d) for d in shape), bool(fortran), dtype


class Arrays:
    """The arrays of an .npz or .npy file, opened one at a time."""

    def __init__(self, path):
        self.path = path
        with self._file() as fh:
            magic = fh.read(len(_NPY_MAGIC))
        if magic.startswith(_ZIP_MAGIC):
            self.format = "npz"
        elif magic == _NPY_MAGIC:
            self.format = "npy"
        else:
            raise FileProblem(f"{path!r} is neither an .npz nor an .npy file (by its first "
                              f"bytes); {FIX}")

    def _file(self):
        """The file opened for reading, refused unless it is a regular file.

        Opened without blocking and checked on the descriptor (not the path
        first, then opened): a FIFO or device put in its place between two
        opens could block or never end.
        """
        path = self.path  # FileNotFoundError, ValueError (a NUL in the path), ...
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
        try:
            regular = stat.S_ISREG(os.fstat(fd).st_mode)
        except BaseException:
            os.close(fd)
            raise
        if not regular:
            os.close(fd)
            raise FileProblem(f"{path!r} is not a regular file; {FIX}")
        return os.fdopen(fd, "rb")

    def _open(self, name, fn):
        with self._file() as fh:
            if self.format == "npy":
                return fn(fh) if name == "x" else None
            with zipfile.ZipFile(fh) as z:
                names = set(z.namelist())
                member = next((m for m in (f"{name}.npy", name) if m in names), None)
                if member is None:
                    return None
                with z.open(member) as m:
                    return fn(m)

    def header(self, name):
        """(shape, fortran_order, dtype) of array ``name``, or None if absent."""
        return self._open(name, lambda fh: _npy_header(fh, name))

    def read(self, name, header, frame=None):
        """Array ``name`` (only frame ``frame`` of a 3-d one) as float64.

        ``header`` is what :meth:`header` returned: a file changed since is refused.
        """
        def read(fh):
            if _npy_header(fh, name) != header:
                raise FileProblem(f"array {name!r} changed while being read; try again")
            shape, fortran, dtype = header
            if frame is not None and len(shape) == 3 and fortran:
                arr = _fortran_frame(fh, name, shape, dtype, frame % shape[0])
                with np.errstate(over="ignore", invalid="ignore"):
                    return np.array(arr, dtype=np.float64)
            if frame is not None and len(shape) == 3 and not fortran:
                # C order: frame k is one contiguous run of bytes
                per = shape[1] * shape[2] * dtype.itemsize
                fh.seek((frame % shape[0]) * per, 1)
                shape, pick = shape[1:], None
            else:
                pick = frame if len(shape) == 3 else None
            nbytes = math.prod(shape) * dtype.itemsize
            buf = fh.read(nbytes)
            if len(buf) != nbytes:
                raise FileProblem(f"array {name!r} is cut short ({len(buf)} of {nbytes} bytes)")
            arr = np.frombuffer(buf, dtype).reshape(shape, order="F" if fortran else "C")
            arr = arr if pick is None else arr[pick]
            with np.errstate(over="ignore", invalid="ignore"):  # float128 may overflow:
                return np.array(arr, dtype=np.float64)           # checked when built
        return self._open(name, read)


#: Bytes read at a time from a Fortran-ordered (frames, n, 3) array.
_CHUNK = 16 * 2 ** 20


def _fortran_frame(fh, name, shape, dtype, k):
    """Frame ``k`` of a Fortran-ordered (frames, n, 3) array read from ``fh``.

    Its values are strided (element ``k + frames * j``, j the Fortran-order
    index in (n, 3)), so the data is read through in chunks, keeping only the
    frame: the memory is one frame, as the memory check counts it.
    """
    frames, count, item = shape[0], shape[1] * shape[2], dtype.itemsize
    total, out, got, pos = frames * count, np.empty(count, dtype), 0, 0
    step = max(1, _CHUNK // item)
    while pos < total:
        m = min(step, total - pos)
        buf = fh.read(m * item)
        if len(buf) != m * item:
            raise FileProblem(f"array {name!r} is cut short ({pos * item + len(buf)} of "
                              f"{total * item} bytes)")
        picked = np.frombuffer(buf, dtype)[(k - pos) % frames::frames]
        out[got:got + len(picked)] = picked
        got, pos = got + len(picked), pos + m
    return out.reshape(shape[1:], order="F")


def _opened(path, where, problems, fn):
    """``fn(Arrays(path))``, or None with the problem reported under ``path``."""
    try:
        return fn(Arrays(path))
    except FileNotFoundError:
        problems.append(f"{where}path: no file {path!r}; paths are relative to the scene file")
    except FileProblem as e:
        problems.append(f"{where}path: {e}")
    except READ_ERRORS as e:
        problems.append(f"{where}path: cannot read {path!r} ({type(e).__name__}: {e}); {FIX}")
    return None


def _shape_problem(path, heads, frame):
    """What is wrong with the arrays' shapes (a message naming the key), or None."""
    x, v, m = heads["x"], heads["v"], heads["mass"]
    if x is None:
        return f"path: {path!r} has no array 'x'; {FIX}"
    xs = x[0]
    if len(xs) not in (2, 3) or xs[-1] != 3:
        return f"path: 'x' in {path!r} has shape {xs}; need (n, 3) or (frames, n, 3)"
    if len(xs) == 3 and frame is not None and not -xs[0] <= frame < xs[0]:
        return (f"frame: {frame} is not a frame of {path!r}, which has {xs[0]} "
                f"(valid: {-xs[0]}..{xs[0] - 1})" if xs[0] else
                f"path: 'x' in {path!r} has no frames (shape {xs})")
    n = xs[-2]
    if v is not None and v[0] not in (xs, (n, 3)):
        return f"path: 'v' in {path!r} has shape {v[0]}; need the shape of x {xs} or ({n}, 3)"
    if m is not None and m[0] not in ((), (n,)):
        return f"path: 'mass' in {path!r} has shape {m[0]}; need ({n},) or ()"
    return None


def size(block, base, where, problems):
    """(particles, 0 springs, bytes to read) of a file block from its headers,
    or None; the headers are kept in the block for :func:`read`."""
    path = os.path.join(base, block["path"])
    heads = _opened(path, where, problems,
                    lambda arrays: {name: arrays.header(name) for name in ("x", "v", "mass")})
    if heads is None:
        return None
    bad = _shape_problem(path, heads, block.get("frame"))
    if bad is not None:
        problems.append(where + bad)
        return None
    block["headers"] = heads
    read = sum(math.prod(h[0][-2:] if len(h[0]) == 3 else h[0]) * h[2].itemsize
               for h in heads.values() if h is not None)
    return heads["x"][0][-2], 0, read


def read(block, base, where, problems):
    """Read a sized file block's arrays (one frame) into ``block["arrays"]``."""
    path = os.path.join(base, block["path"])
    heads = block.pop("headers")
    got = _opened(path, where, problems, lambda arrays: {
        k: None if h is None else arrays.read(k, h, block["frame"]) for k, h in heads.items()})
    if got is not None:
        block["arrays"] = got
