"""Reading a checkpoint's archive: only its known members, each header checked first."""

import math
import os
import stat
import zipfile

import numpy as np
from numpy.lib import format as npy_format

FORMAT = "fastparticles-checkpoint"
VERSION = 3  # 2: radius, the Box and the pair records (a version-1 file has none);
# 3: the pair stage's cell-order positions (a version-2 file resumes with a fresh order)

# Each known member: (kind, shape).  Kinds: "scene" (the scene's dtype),
# "f8", "int" (signed integers), "bool", "str".  Letters in a shape are sizes
# that every member naming them must agree on: N particles, G gravities,
# D drags, S spring sets, M springs, P planes, F force fields, B boxes (0 or 1),
# J Lennard-Jones records, C Contact records, Q user pair forces.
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
    # Version 2: particle interactions.  A skin of NaN is "not given" (None).
    "radius": ("scene", ("N",)),
    "box_lo": ("f8", ("B", 3)), "box_hi": ("f8", ("B", 3)), "box_periodic": ("bool", ("B", 3)),
    "lj_epsilon": ("f8", ("J",)), "lj_sigma": ("f8", ("J",)), "lj_cutoff": ("f8", ("J",)),
    "lj_shift": ("bool", ("J",)), "lj_skin": ("f8", ("J",)),
    "contact_stiffness": ("f8", ("C",)), "contact_damping": ("f8", ("C",)),
    "contact_friction": ("f8", ("C",)), "contact_skin": ("f8", ("C",)),
    "pair_forces": ("str", ("Q",)), "pair_cutoff": ("f8", ("Q",)), "pair_skin": ("f8", ("Q",)),
    # The pair stage's last cell-order positions (K = 1), or none (K = 0).
    "pair_x_at_sort": ("scene", ("K", 3, "N")),
}
#: The first version that has a member (absent: 1); an older file is read
#: as having none of the member's items (no radius: all 0).
_SINCE = {name: 2 for name in ("radius", "box_lo", "box_hi", "box_periodic", "lj_epsilon",
                               "lj_sigma", "lj_cutoff", "lj_shift", "lj_skin",
                               "contact_stiffness", "contact_damping", "contact_friction",
                               "contact_skin", "pair_forces", "pair_cutoff", "pair_skin")}
_SINCE["pair_x_at_sort"] = 3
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


def read_members(path):
    """Every known member of the checkpoint at ``path``, checked and read."""
    # O_NONBLOCK: a FIFO named as a checkpoint must not block the open.
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    try:  # checked before fdopen, which refuses a directory naming the descriptor, not the path
        st = os.fstat(fd)
    except BaseException:
        os.close(fd)
        raise
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        what = "a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO, device or other special file"
        raise ValueError(f"{path}: not a regular file ({what}), so not a checkpoint")
    with os.fdopen(fd, "rb") as fh:  # OS errors (missing file, permissions) stay OS errors
        try:
            with zipfile.ZipFile(fh) as zf:
                ar = _Archive(zf, st.st_size, path)
                data = {name: ar.read(name) for name in _HEAD}
                _check_head(path, data)
                ar.scene_dtype = np.dtype(str(data["dtype"]))
                version = int(data["version"])
                for name in _MEMBERS:
                    if name not in data:
                        data[name] = (ar.read(name) if version >= _SINCE.get(name, 1)
                                      else _absent(name, ar))
        except _Bad as exc:
            raise ValueError(str(exc)) from None
        except Exception as exc:  # noqa: BLE001 - any failure to parse untrusted bytes
            raise ValueError(f"{path}: not a readable fastparticles checkpoint: the zip "
                             f"directory cannot be read ({type(exc).__name__}: {exc}); it may "
                             "be truncated, corrupted or another kind of file") from None
    return data


def _absent(name, ar):
    """A member an older version does not have: no items (radius: 0)."""
    kind, template = _MEMBERS[name]
    if name == "radius":
        return np.zeros(ar.dims["N"][0], ar.scene_dtype)
    if name == "pair_x_at_sort":
        return np.zeros((0, 3, ar.dims["N"][0]), ar.scene_dtype)
    dt = {"f8": np.float64, "bool": bool, "str": str}[kind]
    return np.zeros(tuple(0 if isinstance(t, str) else t for t in template), dt)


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
