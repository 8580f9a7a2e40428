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

import contextlib
import math
import os
import stat
import tempfile
import zipfile
from collections.abc import Mapping

import numpy as np
from numpy.lib import format as npy_format

from . import _checks
from .forces import Drag, ForceField, Gravity, Springs
from .planes import Plane

__all__ = ["save", "load", "FORMAT", "VERSION"]

FORMAT = "fastparticles-checkpoint"
VERSION = 1
SUFFIX = ".npz"


def _field_ref(fn):
    # A name to match the function against on load; never imported.
    mod, name = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not mod or not name:
        return ""
    return f"{mod}:{name}"


def _arrays(scene):
    m, st = scene._model, scene._state
    sets = m.springs
    out = {
        "format": np.array(FORMAT), "version": np.array(VERSION),
        "dtype": np.array(m.dtype.name),
        "xs": st.xs, "vs": st.vs, "t": np.array(st.t, np.float64),
        "mass": m.mass, "inv_mass": m.inv_mass, "pinned": m.pinned,
        "gravity": np.array([g.g for g in m.gravity], np.float64).reshape(-1, 3),
        "drag": np.array([d.k for d in m.drag], np.float64),
        "spring_sizes": np.array([len(p) for p, *_ in sets], np.int64),
        "spring_pairs": np.concatenate([p for p, *_ in sets]) if sets else np.zeros((0, 2), np.int64),
        "spring_ks": np.concatenate([s[1] for s in sets]) if sets else np.zeros(0),
        "spring_kd": np.concatenate([s[2] for s in sets]) if sets else np.zeros(0),
        "spring_rest": np.concatenate([s[3] for s in sets]) if sets else np.zeros(0),
        "plane_point": np.array([p.point for p in m.planes], np.float64).reshape(-1, 3),
        "plane_normal": np.array([p.normal for p in m.planes], np.float64).reshape(-1, 3),
        "plane_kr": np.array([p.restitution for p in m.planes], np.float64),
        "plane_mu": np.array([p.friction for p in m.planes], np.float64),
        "fields": np.array([_field_ref(f.fn) for f in m.fields], dtype=str),
    }
    # The adaptive controller's next step size (NaN: none chosen yet).
    out["controller_h"] = np.float64(np.nan if st.h is None else st.h)
    return out


# -- saving --------------------------------------------------------------------

def _target(path):
    """The path ``save`` writes: ``.npz`` appended when there is no suffix."""
    try:
        path = os.fspath(path)
    except TypeError:
        raise TypeError(f"path: must be a str or os.PathLike, got {type(path).__name__}") from None
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    base = os.path.basename(path)
    if not base or base in (".", ".."):
        raise ValueError(f"path: {path!r} names a directory; give a file name ending in "
                         f"{SUFFIX}, e.g. {os.path.join(path, 'checkpoint.npz')!r}")
    suffix = os.path.splitext(base)[1]
    if not suffix:
        return path + SUFFIX  # as numpy.savez does, but said and returned
    if suffix.lower() != SUFFIX:
        raise ValueError(f"path: {path!r} ends in {suffix!r}; a checkpoint is always an "
                         f"{SUFFIX} archive, so the name must end in {SUFFIX} "
                         f"(e.g. {os.path.splitext(path)[0] + SUFFIX!r})")
    return path


def _write_error(exc, path):
    # The temporary file's name means nothing to the user: name their path.
    msg = f"cannot write checkpoint {path!r}: {exc.strerror or exc}"
    return OSError(exc.errno, msg) if exc.errno else OSError(msg)


def save(scene, path):
    """Write ``scene`` to ``path`` atomically; returns the path written (str).

    A name without a suffix gets ``.npz`` appended; any other suffix is a
    ``ValueError``.  The data go to a new temporary file in the same
    directory, are flushed to disk, and the file is renamed over ``path``:
    on any failure the temporary file is removed, an existing checkpoint at
    ``path`` is left as it was, and the ``OSError`` names ``path``.
    """
    path = _target(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        kind = FileNotFoundError if not os.path.exists(folder) else NotADirectoryError
        what = "does not exist" if kind is FileNotFoundError else "is not a directory"
        raise kind(f"cannot write checkpoint {path!r}: the directory {folder!r} {what}; "
                   "create it first")
    if os.path.lexists(path) and not (os.path.islink(path) or os.path.isfile(path)):
        raise ValueError(f"path: {path!r} exists and is not a regular file (a directory, "
                         "FIFO or device); refusing to replace it with a checkpoint")
    data = _arrays(scene)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)[:64]}-", suffix=".tmp",
                                   dir=folder)
    except OSError as exc:
        raise _write_error(exc, path) from exc
    replaced = False
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        replaced = True
    except OSError as exc:
        raise _write_error(exc, path) from exc
    finally:
        if not replaced:
            # Only the file mkstemp created for this call; nothing else.
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    _sync_dir(folder)
    return path


def _sync_dir(folder):
    # Makes the rename itself durable; not possible everywhere (best effort).
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# -- reading the archive -------------------------------------------------------

# Each known member: (kind, shape).  Kinds: "scene" (the scene's dtype),
# "f8", "int" (signed integers), "bool", "str".  Letters in a shape are sizes
# that every member naming them must agree on: N particles, G gravities,
# D drags, S spring sets, M springs, P planes, F force fields.
_MEMBERS = {
    "format": ("str", ()), "version": ("int", ()), "dtype": ("str", ()),
    "xs": ("scene", (3, "N")), "vs": ("scene", (3, "N")), "t": ("f8", ()),
    "mass": ("scene", ("N",)), "inv_mass": ("scene", ("N",)), "pinned": ("bool", ("N",)),
    "gravity": ("f8", ("G", 3)), "drag": ("f8", ("D",)),
    "spring_sizes": ("int", ("S",)), "spring_pairs": ("int", ("M", 2)),
    "spring_ks": ("f8", ("M",)), "spring_kd": ("f8", ("M",)), "spring_rest": ("f8", ("M",)),
    "plane_point": ("f8", ("P", 3)), "plane_normal": ("f8", ("P", 3)),
    "plane_kr": ("f8", ("P",)), "plane_mu": ("f8", ("P",)),
    "fields": ("str", ("F",)), "controller_h": ("f8", ()),
}
_HEAD = ("format", "version", "dtype")  # read first: they say how to read the rest


class _Bad(Exception):
    """A malformed checkpoint (the message is final); becomes a ValueError."""


def _dtype_ok(dt, kind, scene_dtype):
    if dt.hasobject or dt.names is not None or dt.shape != ():
        return False
    if kind == "scene":
        return dt == scene_dtype
    if kind == "f8":
        return dt == np.dtype(np.float64)
    if kind == "int":
        return dt.kind == "i" and dt.byteorder in "=|" + ("<" if np.little_endian else ">")
    if kind == "bool":
        return dt == np.dtype(bool)
    return dt.kind == "U" and dt.byteorder in "=|" + ("<" if np.little_endian else ">")


_KIND_TEXT = {"scene": "the checkpoint's dtype", "f8": "float64", "int": "a signed integer",
              "bool": "bool", "str": "a unicode string"}


class _Archive:
    """The known members of a checkpoint, each read only after its header
    has been checked (dtype, shape, declared size)."""

    def __init__(self, zf, size, path):
        self.zf, self.size, self.path, self.dims, self.scene_dtype = zf, size, path, {}, None

    def bad(self, name, reason):
        return _Bad(f"{self.path}: checkpoint field {name!r} {reason}")

    def read(self, name):
        try:
            return self._read(name)
        except _Bad:
            raise
        except Exception as exc:  # noqa: BLE001 - any failure to parse untrusted bytes
            raise self.bad(name, f"cannot be read ({type(exc).__name__}: {exc}); the file "
                           "may be truncated or corrupted") from None

    def _read(self, name):
        kind, template = _MEMBERS[name]
        try:
            info = self.zf.getinfo(name + ".npy")
        except KeyError:
            if name == "format":
                raise _Bad(f"{self.path}: not a fastparticles checkpoint (no {FORMAT!r} "
                           "'format' field)") from None
            raise self.bad(name, "is missing; the file may be truncated or not written "
                           "by fastparticles.Scene.save") from None
        if info.flag_bits & 0x1:
            raise self.bad(name, "is encrypted; that is not part of the format")
        if info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size:
            raise self.bad(name, "is stored compressed or with inconsistent sizes; "
                           "Scene.save stores members uncompressed")
        if info.file_size > self.size:
            raise self.bad(name, f"declares {info.file_size} bytes, more than the whole "
                           f"file ({self.size} bytes)")
        with self.zf.open(info) as fh:
            version = npy_format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dt = npy_format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, fortran, dt = npy_format.read_array_header_2_0(fh)
            else:
                raise self.bad(name, f"has .npy format version {version}, not one Scene.save "
                               "writes")
            if not _dtype_ok(dt, kind, self.scene_dtype):
                want = (self.scene_dtype.name if kind == "scene" else _KIND_TEXT[kind])
                raise self.bad(name, f"has dtype {dt}, expected {want}")
            self._check_shape(name, shape, template)
            nbytes = math.prod(shape) * dt.itemsize
            if info.file_size != fh.tell() + nbytes:
                raise self.bad(name, f"declares {info.file_size} bytes in the archive, but "
                               f"its header implies {fh.tell() + nbytes} (shape {shape}, {dt})")
            raw = fh.read(nbytes)  # to the member's end, so the CRC is checked
            if len(raw) != nbytes or fh.read(1):
                raise self.bad(name, "is shorter or longer than its header says (truncated?)")
        arr = np.frombuffer(raw, dtype=dt).reshape(shape, order="F" if fortran else "C")
        if kind == "bool" and arr.size and arr.view(np.uint8).max() > 1:
            raise self.bad(name, "holds bytes other than 0 and 1 for booleans")
        return np.array(arr, order="C", copy=True)

    def _check_shape(self, name, shape, template):
        if len(shape) != len(template):
            raise self.bad(name, f"has shape {shape}, expected {self._describe(template)}")
        for got, want in zip(shape, template):
            if got < 0:
                raise self.bad(name, f"has shape {shape} with a negative size")
            if isinstance(want, str):
                have = self.dims.setdefault(want, (got, name))
                if have[0] != got:
                    raise self.bad(name, f"has shape {shape}, which disagrees with "
                                   f"{have[1]!r} ({have[0]} along that axis)")
            elif got != want:
                raise self.bad(name, f"has shape {shape}, expected {self._describe(template)}")

    def _describe(self, template):
        return "(" + ", ".join(str(t) for t in template) + ("," if len(template) == 1 else "") + ")"


def _read_members(path):
    """Every known member of the checkpoint at ``path``, checked and read."""
    # O_NONBLOCK: a FIFO named as a checkpoint must not block the open.
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    with os.fdopen(fd, "rb") as fh:  # OS errors (missing file, permissions) stay OS errors
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{path}: not a regular file, so not a checkpoint")
        try:
            with zipfile.ZipFile(fh) as zf:
                ar = _Archive(zf, st.st_size, path)
                data = {name: ar.read(name) for name in _HEAD}
                _check_head(path, data)
                ar.scene_dtype = np.dtype(str(data["dtype"]))
                for name in _MEMBERS:
                    if name not in data:
                        data[name] = ar.read(name)
        except _Bad as exc:
            raise ValueError(str(exc)) from None
        except Exception as exc:  # noqa: BLE001 - any failure to parse untrusted bytes
            raise ValueError(f"{path}: not a readable fastparticles checkpoint: the zip "
                             f"directory cannot be read ({type(exc).__name__}: {exc}); it may "
                             "be truncated, corrupted or another kind of file") from None
    return data


def _check_head(path, data):
    if str(data["format"]) != FORMAT:
        raise _Bad(f"{path}: not a fastparticles checkpoint (field 'format' is "
                   f"{str(data['format'])[:40]!r}, not {FORMAT!r})")
    version = int(data["version"])
    if version > VERSION:
        raise _Bad(f"{path}: checkpoint field 'version' is {version}: written by a newer "
                   f"fastparticles (this one reads version {VERSION}); upgrade "
                   "fastparticles to load it")
    if version < 1:
        raise _Bad(f"{path}: checkpoint field 'version' is {version}, not a version "
                   f"fastparticles has written (1..{VERSION})")
    if str(data["dtype"]) not in ("float64", "float32"):
        raise _Bad(f"{path}: checkpoint field 'dtype' is {str(data['dtype'])[:40]!r}; "
                   "must be 'float64' or 'float32'")


# -- rebuilding the scene --------------------------------------------------------

# The public API's names for what a checkpoint field holds: its own
# messages say which one failed, so the error can name the field.
_API_NAMES = {
    "x": "xs", "v": "vs", "mass": "mass", "t": "t", "Gravity.g": "gravity", "Drag.k": "drag",
    "Springs.pairs": "spring_pairs", "Springs.ks": "spring_ks", "Springs.kd": "spring_kd",
    "Springs.rest": "spring_rest", "Plane.point": "plane_point",
    "Plane.normal": "plane_normal", "Plane.restitution": "plane_kr",
    "Plane.friction": "plane_mu",
}


@contextlib.contextmanager
def _field(path, name):
    """Any check the public API makes becomes a ValueError naming the file
    and the checkpoint field (``name`` unless the message names another)."""
    try:
        yield
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        name = _API_NAMES.get(msg.split(":", 1)[0], name)
        raise ValueError(f"{path}: checkpoint field {name!r}: {msg}") from None


def _given_fields(fields):
    """Normalise ``fields=`` to (by_key, allowed): a mapping from index or
    ``module:qualname`` to a function, and a list of functions matched by
    their own ``module:qualname``."""
    from numba.core.registry import CPUDispatcher

    if fields is None:
        return {}, []
    if isinstance(fields, CPUDispatcher):
        fields = [fields]
    if isinstance(fields, Mapping):
        by_key = {}
        for key, fn in fields.items():
            if isinstance(key, (bool, np.bool_)) or not isinstance(key, (int, np.integer, str)):
                raise TypeError(f"fields: keys must be a field's index (int) or its stored "
                                f"'module:qualname' (str), got {type(key).__name__}")
            if not isinstance(fn, CPUDispatcher):
                raise TypeError(f"fields[{key!r}]: must be a function decorated with "
                                f"@numba.njit, got {type(fn).__name__}")
            by_key[int(key) if not isinstance(key, str) else key] = fn
        return by_key, []
    if isinstance(fields, (str, bytes)):
        raise TypeError("fields: must be a dict {index or 'module:qualname': function} or a "
                        "list of @numba.njit functions, got a string")
    try:
        allowed = list(fields)
    except TypeError:
        raise TypeError("fields: must be a dict {index or 'module:qualname': function} or a "
                        f"list of @numba.njit functions, got {type(fields).__name__}") from None
    for i, fn in enumerate(allowed):
        if not isinstance(fn, CPUDispatcher):
            raise TypeError(f"fields[{i}]: must be a function decorated with @numba.njit, "
                            f"got {type(fn).__name__}")
    return {}, allowed


def _resolve_fields(path, refs, by_key, allowed):
    """The caller's function for each stored field; never an import."""
    for key in by_key:
        if isinstance(key, str) and key not in refs:
            raise ValueError(f"fields: key {key!r} names no force field of {path} "
                             f"(it stores {refs})")
        if not isinstance(key, str) and not 0 <= key < len(refs):
            raise ValueError(f"fields: key {key} is not the index of a force field of {path} "
                             f"(it stores {len(refs)}: {refs})")
    out = []
    for i, ref in enumerate(refs):
        if i in by_key:
            out.append(by_key[i])
            continue
        if ref and ref in by_key:
            out.append(by_key[ref])
            continue
        match = {id(fn): fn for fn in allowed if ref and _field_ref(fn) == ref}
        if len(match) == 1:
            out.append(next(iter(match.values())))
            continue
        if len(match) > 1:
            raise ValueError(f"fields: {len(match)} different functions passed are named "
                             f"{ref!r} (force field {i} of {path}); pass "
                             f"fields={{{i}: fn}} to say which")
        name = f" {ref!r}" if ref else ""
        raise ValueError(f"{path}: checkpoint field 'fields': force field {i}{name} was not "
                         "passed back; loading never imports code named in a file, so pass "
                         f"the function: Scene.load(path, fields={{{i}: fn}}) "
                         + (f"or fields={{{ref!r}: fn}} or fields=[fn]" if ref else ""))
    return out


def load(cls, path, fields=None):
    """Read a checkpoint written by :func:`save` into a new ``cls`` scene.

    ``fields`` hands back the force fields' functions: a dict keyed by the
    field's index or its stored ``module:qualname``, or a list of functions
    matched by their ``module:qualname``.  Nothing named in the file is ever
    imported or called.  A malformed file is a ``ValueError`` that names
    the file and the field.
    """
    by_key, allowed = _given_fields(fields)
    path = os.fspath(path)
    data = _read_members(path)
    refs = [str(r) for r in data["fields"]]
    fns = _resolve_fields(path, refs, by_key, allowed)
    # Rebuilt through the public API, so the file is checked by the same
    # code as any other input (no unchecked index reaches a kernel); the
    # state arrays are then copied in bit for bit.
    scene = cls(dtype=str(data["dtype"]))
    with _field(path, "xs"):
        scene.add_particles(data["xs"].T, v=data["vs"].T, mass=data["mass"])
    for g in data["gravity"]:
        with _field(path, "gravity"):
            scene.add(Gravity(g))
    for k in data["drag"]:
        with _field(path, "drag"):
            scene.add(Drag(k))
    sizes, m = data["spring_sizes"].tolist(), len(data["spring_pairs"])
    if any(size < 0 for size in sizes) or sum(sizes) != m:
        raise ValueError(f"{path}: checkpoint field 'spring_sizes': must be >= 0 and sum to "
                         f"the {m} springs stored, got {sizes[:8]}"
                         + (" ..." if len(sizes) > 8 else ""))
    start = 0
    for size in sizes:
        sl = slice(start, start + size)
        with _field(path, "spring_pairs"):
            scene.add(Springs(data["spring_pairs"][sl], ks=data["spring_ks"][sl],
                              kd=data["spring_kd"][sl], rest=data["spring_rest"][sl]))
        start += size
    for p, n, kr, mu in zip(data["plane_point"], data["plane_normal"],
                            data["plane_kr"], data["plane_mu"]):
        with _field(path, "plane_point"):
            plane = Plane(point=p, normal=n, restitution=kr, friction=mu)
            if not np.allclose(plane.normal, n, rtol=0, atol=1e-12):
                raise ValueError(f"Plane.normal: {n.tolist()} is not a unit vector "
                                 "(Scene.save stores the normalised normal)")
            normal = np.array(n, np.float64)  # the stored unit normal, bit for bit
            normal.setflags(write=False)
            object.__setattr__(plane, "normal", normal)  # Plane is immutable once made
            scene.add(plane)
    for fn in fns:
        scene.add(ForceField(fn))
    scene.pin(np.flatnonzero(data["pinned"]))
    inv = scene._model.inv_mass
    if not np.array_equal(inv, data["inv_mass"]):
        i = int(np.argmax(inv != data["inv_mass"]))
        raise ValueError(f"{path}: checkpoint field 'inv_mass': item {i} is "
                         f"{data['inv_mass'][i]!r}, but 1/mass (0 where pinned) is {inv[i]!r}")
    with _field(path, "t"):
        t = _checks.scalar(data["t"][()], "t")
    h = float(data["controller_h"])
    if not math.isnan(h):  # NaN: no step size chosen yet
        with _field(path, "controller_h"):
            h = _checks.scalar(h, "controller_h", low=0.0, low_open=True)
    st = scene._state
    st.xs[...] = data["xs"]
    st.vs[...] = data["vs"]
    st.t = t
    st.h = None if math.isnan(h) else h
    scene._changed()
    return scene
