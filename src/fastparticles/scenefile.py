"""Scene files: TOML in, a checked description out, a :class:`Scene` built from it.

The schema is in ``DESIGN.md`` ("Command line contract").  :func:`load`
checks the whole file before anything is built: every unknown key, wrong type
or bad value is reported at once, each line naming the file, the key path
(``particles#2.count`` is the key ``count`` of the second ``[[particles]]``
block) and a fix.

What is checked before anything is built
----------------------------------------
:func:`load` rejects everything :func:`build` (and so ``fastparticles run``)
would reject, with the same message, so that ``fastparticles validate`` and
``run`` agree:

* the schema (keys, types, ranges) and the cross-references (pins within
  their block, spring pairs within the scene);
* sizes, in Python integers (a grid shape cannot wrap around in int64): the
  memory the scene needs (:func:`memory_needed`) must fit the machine's
  physical memory (:func:`memory_limit`), checked before anything of that
  size is allocated;
* the values in the scene's dtype, as the :class:`Scene` API checks them:
  positions, velocities and force parameters must not overflow (float32),
  masses must be > 0 with ``1/mass`` finite;
* referenced files (``kind = "file"``), header first, then contents.

Referenced files
----------------
``kind = "file"`` reads positions from ``path``, relative to the scene
file's directory.  Two NumPy formats are accepted, recognised by their first
bytes (not by the name):

* ``.npz`` (``numpy.savez``, compressed or not) with an array ``x`` of shape
  (n, 3) or (frames, n, 3) -- a ``fastparticles run`` output is one --, and
  optionally ``v`` (the shape of ``x``, or (n, 3)) and ``mass`` ((n,) or a
  scalar);
* ``.npy`` (``numpy.save``) holding ``x`` alone.

Arrays must hold real numbers (int or float), C or Fortran order, format
version 1.0 or 2.0.  Only the array headers are parsed (a literal, never
code) and the raw data read; no pickle, so loading a file never runs
anything from it.  Of a (frames, n, 3) array only the chosen frame is read.
The loaded arrays are checked here, kept in the block (``"arrays"``) and
used by :func:`build`, so the file is read once and what is built is what
was checked.
"""

import difflib
import math
import os
import reprlib
import stat
import tomllib
import zipfile
import zlib
from dataclasses import dataclass, field

import numpy as np

from . import _checks

__all__ = ["SceneFileError", "SceneSpec", "RunSettings", "load", "loads", "build", "check",
           "memory_needed", "memory_limit"]


class SceneFileError(ValueError):
    """A scene file is not valid.

    ``problems`` holds one line per problem; ``str`` shows them all, each
    prefixed with the file's name.
    """

    def __init__(self, path, problems):
        self.path = str(path)
        self.problems = list(problems)
        super().__init__("\n".join(f"{self.path}: {p}" for p in self.problems))


class _Bad(Exception):
    """A value failed its check; the message says how and how to fix it."""


# -- value checks: each returns the cleaned value or raises _Bad -------------
_REPR = reprlib.Repr()
# A bad value is quoted in the message: short, and bounded however big or
# deep the value is.
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlist = _REPR.maxdict = 6
_REPR.maxlevel = 3


def _show(v):
    return f"{type(v).__name__} {_REPR.repr(v)}" if not isinstance(v, str) else _REPR.repr(v)


def _number(low=None, low_open=False):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _Bad(f"must be a number, got {_show(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise _Bad(f"must be finite, got {v!r}")
        if low is not None and (v < low or (low_open and v == low)):
            raise _Bad(f"must be {'>' if low_open else '>='} {low:g}, got {v:g}")
        return v
    return check


def _integer(low=0):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int):
            raise _Bad(f"must be an integer, got {_show(v)}")
        if v < low:
            raise _Bad(f"must be >= {low}, got {v}")
        return v
    return check


def _text(v):
    if not isinstance(v, str):
        raise _Bad(f"must be a string, got {_show(v)}")
    return v


def _flag(v):
    if not isinstance(v, bool):
        raise _Bad(f"must be true or false, got {_show(v)}")
    return v


def _choice(*options):
    def check(v):
        if not isinstance(v, str) or v not in options:
            raise _Bad(f"must be one of {', '.join(map(repr, options))}, got {_show(v)}"
                       + _near(v, options))
        return v
    return check


def _method(v):
    from .integrators import names  # the registry decides, not this file
    return _choice(*names())(v)


def _list_of(item, length=None, name="numbers"):
    def check(v):
        if not isinstance(v, list) or (length is not None and len(v) != length):
            want = f"a list of {length} {name}" if length else f"a list of {name}"
            raise _Bad(f"must be {want}, got {_show(v)}")
        out = []
        for i, x in enumerate(v):
            try:
                out.append(item(x))
            except _Bad as e:
                raise _Bad(f"item {i}: {e}") from None
        return out
    return check


_vec3 = _list_of(_number(), 3)


def _pin(v):
    if isinstance(v, str):
        return _choice("none", "corners", "two_corners")(v)
    if isinstance(v, list):
        return _list_of(_integer(0), name="particle numbers (0-based, within the block)")(v)
    raise _Bad(f"must be \"none\", \"corners\", \"two_corners\" or a list of particle "
               f"numbers within the block, got {_show(v)}")


def _near(word, options):
    close = difflib.get_close_matches(str(word), list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


# -- the schema: key -> (check, default, example); REQUIRED has no default ---
REQUIRED = object()

_SECTIONS = {
    "scene": {
        "dtype": (_choice("float64", "float32"), "float64", '"float64"'),
        "description": (_text, "", '"what this scene shows"'),
    },
    "run": {
        "method": (_method, "symplectic_euler", '"symplectic_euler"'),
        "dt": (_number(0.0, True), 1e-3, "1e-3"),
        "t_end": (_number(0.0), None, "2.0"),
        "steps": (_integer(0), None, "2000"),
        "record_every": (_integer(1), None, "10"),
        "record_v": (_flag, False, "true"),
        "rtol": (_number(0.0, True), None, "1e-6"),
        "atol": (_number(0.0, True), None, "1e-9"),
    },
    "gravity": {"g": (_vec3, REQUIRED, "[0.0, 0.0, -9.81]")},
    "drag": {"k": (_number(0.0), REQUIRED, "0.1")},
}

_COMMON = {
    "kind": (_text, REQUIRED, '"box"'),
    "mass": (_number(0.0, True), 1.0, "1.0"),
    "velocity": (_vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, -1.0]"),
    "pin": (_pin, "none", "[0, 5]"),
}
_KINDS = {
    "box": {
        "count": (_integer(0), REQUIRED, "1000"),
        "low": (_vec3, REQUIRED, "[0.0, 0.0, 1.0]"),
        "high": (_vec3, REQUIRED, "[1.0, 1.0, 2.0]"),
        "seed": (_integer(0), 0, "0"),
        "velocity_jitter": (_number(0.0), 0.0, "0.5"),
    },
    "grid": {
        "shape": (_list_of(_integer(1), 3, "integers >= 1"), REQUIRED, "[10, 10, 10]"),
        "spacing": (_number(0.0, True), REQUIRED, "0.05"),
        "origin": (_vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, 1.0]"),
    },
    "cloth": {
        "shape": (_list_of(_integer(2), 2, "integers >= 2"), REQUIRED, "[50, 50]"),
        "spacing": (_number(0.0, True), REQUIRED, "0.02"),
        "origin": (_vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, 1.0]"),
        "ks": (_number(0.0), 500.0, "500.0"),
        "kd": (_number(0.0), 0.5, "0.5"),
        "shear_ks": (_number(0.0), None, "100.0"),
        "shear_kd": (_number(0.0), None, "0.1"),
    },
    "file": {
        "path": (_text, REQUIRED, '"start.npz"'),
        "frame": (_integer(-(2 ** 62)), -1, "-1"),
    },
}
_BLOCKS = {
    "springs": {
        "pairs": (_list_of(_list_of(_integer(0), 2, "particle numbers"),
                           name="[a, b] pairs of particle numbers"),
                  REQUIRED, "[[0, 1], [1, 2]]"),
        "ks": (_number(0.0), 500.0, "500.0"),
        "kd": (_number(0.0), 0.5, "0.5"),
        "rest": (_number(0.0), None, "0.1"),
    },
    "planes": {
        "point": (_vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, 0.0]"),
        "normal": (_vec3, REQUIRED, "[0.0, 0.0, 1.0]"),
        "restitution": (_number(0.0), 0.5, "0.5"),
        "friction": (_number(0.0), 0.0, "0.2"),
    },
}
_TOP = [*_SECTIONS, "particles", *_BLOCKS]

#: Most steps a run may take: beyond 2**53 the step count k and the time
#: k * dt are no longer exact in float64.
MAX_STEPS = 2 ** 53


def _too_many_steps(steps):
    return (f"t_end / dt = {steps:.3g} steps, more than {MAX_STEPS} (2**53); "
            "use a larger dt or a smaller t_end")


@dataclass
class RunSettings:
    """How to run a scene: [run] of the file, after command-line overrides."""

    method: str = "symplectic_euler"
    dt: float = 1e-3
    t_end: float = None
    steps: int = None
    record_every: int = None
    record_v: bool = False
    rtol: float = None
    atol: float = None

    def n_steps(self):
        """Fixed steps of ``dt`` from t = 0: ``steps``, or ``round(t_end / dt)``.

        Raises ``ValueError`` when ``steps`` or ``t_end / dt`` is more than
        :data:`MAX_STEPS` (or not finite), instead of an ``OverflowError``.
        """
        if self.steps is not None:
            if self.steps > MAX_STEPS:
                raise ValueError(f"steps: {self.steps} is more than {MAX_STEPS} (2**53); "
                                 "use fewer steps")
            return self.steps
        steps = (1.0 if self.t_end is None else self.t_end) / self.dt
        if not steps <= MAX_STEPS:
            raise ValueError(_too_many_steps(steps))
        return int(round(steps))

    def every(self):
        """Steps between recorded frames (default: about 100 frames)."""
        return self.record_every or max(1, round(self.n_steps() / 100))


@dataclass
class SceneSpec:
    """A checked scene file: plain values, defaults filled in.

    Each particle block also has ``size`` and ``first`` (its particle count
    and the number of its first particle); a ``kind = "file"`` block has
    ``arrays``, the checked float64 ``x`` (n, 3), ``v`` (n, 3) or None and
    ``mass`` (n,) or None read from its file.
    """

    path: str
    scene: dict
    run: RunSettings
    gravity: dict = None
    drag: dict = None
    particles: list = field(default_factory=list)
    springs: list = field(default_factory=list)
    planes: list = field(default_factory=list)

    @property
    def stem(self):
        return os.path.splitext(os.path.basename(self.path))[0]


def _check_table(table, schema, where, problems, extra=()):
    out = {}
    for key in table:
        if key not in schema and key not in extra:
            problems.append(f"{where}{key}: unknown key{_near(key, list(schema) + list(extra))}; "
                            f"valid keys here: {', '.join(schema)}")
    for key, (check, default, example) in schema.items():
        if key not in table:
            if default is REQUIRED:
                problems.append(f"{where}{key}: missing; add e.g. {key} = {example}")
            else:
                out[key] = default
            continue
        try:
            out[key] = check(table[key])
        except _Bad as e:
            problems.append(f"{where}{key}: {e}; e.g. {key} = {example}")
    return out


def _particle_block(table, where, problems):
    """The checked block, or None; a key whose value failed its check is
    absent from the block (its problem is reported), so later checks look
    each key up with ``in``/``get``."""
    kind = table.get("kind")
    if not isinstance(kind, str) or kind not in _KINDS:
        shown = "missing" if kind is None else f"unknown kind {_show(kind)}{_near(kind, _KINDS)}"
        problems.append(f"{where}kind: {shown}; use one of {', '.join(map(repr, _KINDS))}, "
                        'e.g. kind = "box"')
        return None
    block = _check_table(table, {**_COMMON, **_KINDS[kind]}, where, problems)
    pin = block.get("pin")
    if isinstance(pin, str) and pin != "none" and kind != "cloth":
        problems.append(f'{where}pin: "{pin}" is for cloth blocks; for kind '
                        f'"{kind}" give a list of particle numbers, e.g. pin = [0]')
    if kind == "box" and "low" in block and "high" in block and \
            any(h < lo for lo, h in zip(block["low"], block["high"])):
        problems.append(f"{where}high: must be >= low in every component; "
                        f"got low = {block['low']}, high = {block['high']}")
    return block


# -- referenced files (kind = "file"): headers first, then the data ------------
_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK\x03\x04"
_FILE_FIX = ("give an .npz with x (n, 3) or (frames, n, 3), optional v and mass, "
             "or an .npy of x")
# What reading a broken or hostile zip/npy can raise; anything else is a bug.
_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError,
                zlib.error)


def _npy_header(fh, name):
    """(shape, fortran_order, dtype) from an .npy header, leaving ``fh`` at the data."""
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise _Bad(f"array {name!r} is in .npy format version {version}, not read here; "
                   "save it with numpy.save or numpy.savez")
    if dtype.kind not in "iuf" or dtype.hasobject:
        raise _Bad(f"array {name!r} holds {dtype} values; it must hold real numbers "
                   "(int or float; object arrays are never loaded)")
    if any(d < 0 for d in shape):
        raise _Bad(f"array {name!r} has a negative dimension in its header {shape}")
    return tuple(int(d) for d in shape), bool(fortran), dtype


class _Arrays:
    """The arrays of an .npz or .npy file, opened one at a time."""

    def __init__(self, path):
        st = os.stat(path)  # FileNotFoundError, ValueError (a NUL in the path), ...
        if not stat.S_ISREG(st.st_mode):  # a FIFO or device could block or never end
            raise _Bad(f"{path!r} is not a regular file; {_FILE_FIX}")
        self.path = path
        with open(path, "rb") as fh:
            magic = fh.read(len(_NPY_MAGIC))
        if magic.startswith(_ZIP_MAGIC):
            self.format = "npz"
        elif magic == _NPY_MAGIC:
            self.format = "npy"
        else:
            raise _Bad(f"{path!r} is neither an .npz nor an .npy file (by its first bytes); "
                       f"{_FILE_FIX}")

    def _open(self, name, fn):
        with open(self.path, "rb") as fh:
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
                raise _Bad(f"array {name!r} changed while being read; try again")
            shape, fortran, dtype = header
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
                raise _Bad(f"array {name!r} is cut short ({len(buf)} of {nbytes} bytes)")
            arr = np.frombuffer(buf, dtype).reshape(shape, order="F" if fortran else "C")
            arr = arr if pick is None else arr[pick]
            with np.errstate(over="ignore", invalid="ignore"):  # float128 may overflow:
                return np.array(arr, dtype=np.float64)           # checked by the caller
        return self._open(name, read)


def _file_headers(block, base, where, problems):
    """Check a file block's headers; returns (n, {name: header}, bytes to read) or None."""
    path = os.path.join(base, block["path"])
    try:
        arrays = _Arrays(path)
        heads = {name: arrays.header(name) for name in ("x", "v", "mass")}
    except FileNotFoundError:
        problems.append(f"{where}path: no file {path!r}; paths are relative to the scene file")
        return None
    except _Bad as e:
        problems.append(f"{where}path: {e}")
        return None
    except _READ_ERRORS as e:
        problems.append(f"{where}path: cannot read {path!r} ({type(e).__name__}: {e}); "
                        f"{_FILE_FIX}")
        return None
    x, v, m = heads["x"], heads["v"], heads["mass"]
    if x is None:
        problems.append(f"{where}path: {path!r} has no array 'x'; {_FILE_FIX}")
        return None
    xs = x[0]
    if len(xs) not in (2, 3) or xs[-1] != 3:
        problems.append(f"{where}path: 'x' in {path!r} has shape {xs}; "
                        "need (n, 3) or (frames, n, 3)")
        return None
    frame = block.get("frame")
    if len(xs) == 3 and frame is not None and not -xs[0] <= frame < xs[0]:
        problems.append(f"{where}frame: {frame} is not a frame of {path!r}, "
                        f"which has {xs[0]} (valid: {-xs[0]}..{xs[0] - 1})" if xs[0] else
                        f"{where}path: 'x' in {path!r} has no frames (shape {xs})")
        return None
    n = xs[-2]
    if v is not None and v[0] not in (xs, (n, 3)):
        problems.append(f"{where}path: 'v' in {path!r} has shape {v[0]}; "
                        f"need the shape of x {xs} or ({n}, 3)")
        return None
    if m is not None and m[0] not in ((), (n,)):
        problems.append(f"{where}path: 'mass' in {path!r} has shape {m[0]}; need ({n},) or ()")
        return None
    read = sum(math.prod(h[0][-2:] if len(h[0]) == 3 else h[0]) * h[2].itemsize
               for h in heads.values() if h is not None)
    return n, heads, read


def _block_size(block, base, where, problems):
    """(particles, springs, bytes read from a file) of a block, or None.

    Sizes are Python ints: a shape like [2**32, 2**32, 1] is 2**64
    particles, not 0 as its int64 product would be.
    """
    kind = block["kind"]
    key = {"box": "count", "grid": "shape", "cloth": "shape", "file": "path"}[kind]
    if key not in block:  # already reported
        return None
    if kind == "box":
        return block["count"], 0, 0
    if kind == "grid":
        return math.prod(block["shape"]), 0, 0
    if kind == "cloth":
        nx, ny = block["shape"]
        return nx * ny, (nx - 1) * ny + nx * (ny - 1) + 2 * (nx - 1) * (ny - 1), 0
    found = _file_headers(block, base, where, problems)
    if found is None:
        return None
    n, heads, read = found
    block["headers"] = heads
    return n, 0, read


# -- memory: estimated from the sizes, before anything is allocated ----------
#: (3, N) arrays a scene may hold in its dtype: x, v, f and the work arrays of
#: the hungriest method (rk45: 7 stages of dx and dv, and an error estimate).
_STATE_ARRAYS = 3 + 16
#: float64 temporaries per particle while building: positions and velocities
#: (n, 3), index grids, and the copies Scene.add_particles makes [bytes].
_BUILD_BYTES = 112
#: bytes per spring: int64 pairs in the builder, the scene and the output
#: (several copies), float64 ks, kd, rest and their copies in the plan.
_SPRING_BYTES = 160
#: used when the machine's physical memory cannot be read [bytes].
FALLBACK_MEMORY = 16 * 2 ** 30


def memory_needed(particles, springs=0, dtype=np.float64, read=0):
    """Estimated peak memory to build and run a scene [bytes].

    Parameters
    ----------
    particles, springs : int
        Particle and spring counts (Python ints: no overflow).
    dtype : {float64, float32}
        The scene's dtype.
    read : int
        Bytes read from referenced files.

    Notes
    -----
    Per particle: :data:`_STATE_ARRAYS` 3-vectors and mass, 1/mass in the
    dtype, a pin flag, and float64 build temporaries; per spring its pairs
    and parameters (and the implicit methods' 3x3 blocks).  The estimate is
    meant to be above what a run uses, not exact.
    """
    item = np.dtype(dtype).itemsize
    per_particle = (3 * _STATE_ARRAYS + 2) * item + 1 + _BUILD_BYTES
    return particles * per_particle + springs * (_SPRING_BYTES + 9 * item) + read


def memory_limit():
    """The memory a scene may need: this machine's physical memory [bytes].

    ``os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")``; where that
    cannot be read, :data:`FALLBACK_MEMORY` (16 GiB).
    """
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # not a POSIX system
        return FALLBACK_MEMORY
    return total if total > 0 else FALLBACK_MEMORY


def _size_text(nbytes):
    for unit, scale in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit}"
    return f"{nbytes} bytes"


# -- values in the scene's dtype, as the Scene API checks them ---------------
def _overflows(values, dtype):
    # The cast Scene._check_fits and _checks.real_array make.
    with np.errstate(over="ignore", invalid="ignore"):
        return not np.all(np.isfinite(np.asarray(values, np.float64).astype(dtype)))


def _dtype_hint(dtype):
    return ' or dtype = "float64"' if dtype != np.float64 else ""


def _largest(dtype):
    return f"largest {np.finfo(dtype).max:.3g}"


def _check_mass(mass, where, dtype, problems):
    try:
        _checks.masses(mass, "mass", 1, dtype)
    except ValueError:
        fi = np.finfo(dtype)
        problems.append(f"{where}mass: {mass:g} kg does not fit {dtype.name}: it must be "
                        f"> 0 with 1/mass finite (between about {1 / fi.max:.3g} and "
                        f"{fi.max:.3g}); e.g. mass = 1.0{_dtype_hint(dtype)}")


def _check_positions(block, where, dtype, problems):
    """The extreme positions a builder makes, computed as it computes them."""
    kind = block["kind"]
    with np.errstate(over="ignore", invalid="ignore"):
        if kind == "box":
            lo, hi = np.array(block["low"]), np.array(block["high"])
            ends = [("low", lo), ("high", lo + (hi - lo))]  # r = 1 bounds r in [0, 1)
        else:
            o, h = np.array(block["origin"]), block["spacing"]
            far = np.array(block["shape"], dtype=np.float64) - 1.0
            if kind == "cloth":
                far = np.array([far[0], far[1], 0.0])
            ends = [("origin", o), ("spacing", o + h * far)]
    for key, x in ends:
        if _overflows(x, dtype):
            problems.append(f"{where}{key}: positions reach {_REPR.repr(x.tolist())} m, which "
                            f"overflows {dtype.name} ({_largest(dtype)}); use smaller values"
                            f"{_dtype_hint(dtype)}")
            return


def _check_velocity(block, where, dtype, problems):
    v = np.array(block["velocity"])
    if _overflows(v, dtype):
        problems.append(f"{where}velocity: {block['velocity']} overflows {dtype.name} "
                        f"({_largest(dtype)}); use smaller values{_dtype_hint(dtype)}")
    elif block["kind"] == "box" and block["velocity_jitter"] > 0:
        j = block["velocity_jitter"]
        with np.errstate(over="ignore", invalid="ignore"):
            ends = np.array([v - j, v + j])  # the jitter is in [-j, j)
        if _overflows(ends, dtype):
            problems.append(f"{where}velocity_jitter: velocity +- {j:g} overflows "
                            f"{dtype.name} ({_largest(dtype)}); use a smaller jitter"
                            f"{_dtype_hint(dtype)}")


def _check_file_arrays(block, base, where, dtype, problems):
    """Read a file block's arrays (one frame) and check them as Scene would."""
    path = os.path.join(base, block["path"])
    name = os.path.basename(path)
    frame, heads = block["frame"], block.pop("headers")
    try:
        arrays = _Arrays(path)
        got = {k: None if h is None else arrays.read(k, h, frame) for k, h in heads.items()}
    except _Bad as e:
        problems.append(f"{where}path: {e}")
        return
    except _READ_ERRORS as e:
        problems.append(f"{where}path: cannot read {path!r} ({type(e).__name__}: {e}); "
                        f"{_FILE_FIX}")
        return
    n = got["x"].shape[0]
    try:  # the checks Scene.add_particles makes, with the names of the file's arrays
        _checks.points(got["x"], f"'x' in {name!r}", dtype)
        if got["v"] is not None:
            _checks.points(got["v"], f"'v' in {name!r}", dtype, n=n)
        if got["mass"] is not None:
            _checks.masses(got["mass"], f"'mass' in {name!r}", n, dtype)
    except (ValueError, TypeError) as e:
        problems.append(f"{where}path: {e}; fix the file{_dtype_hint(dtype)}")
        return
    if got["v"] is None:
        _check_velocity(block, where, dtype, problems)
    if got["mass"] is None:
        _check_mass(block["mass"], where, dtype, problems)
    block["arrays"] = got


def _check_params(items, dtype, problems):
    """Force and plane parameters: Scene.add refuses those that overflow the dtype."""
    for where, key, value in items:
        if value is not None and _overflows(value, dtype):
            problems.append(f"{where}{key}: {value} overflows {dtype.name} ({_largest(dtype)}); "
                            f"use a smaller value{_dtype_hint(dtype)}")


def _blocks_are_whole(block, kind):
    return all(k in block for k in (*_COMMON, *_KINDS[kind]))


def loads(text, path="<scene>"):
    """Check a scene file's text; returns a :class:`SceneSpec`.

    Raises :class:`SceneFileError` listing every problem found: everything
    that :func:`build` would refuse, so that a spec returned here builds
    (see the module's notes).  Referenced files are read here, after the
    memory check; their arrays are kept in the spec for :func:`build`.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneFileError(path, [f"not valid TOML: {e}"]) from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise SceneFileError(path, ["not a scene file: arrays or tables nested hundreds of "
                                    "levels deep; a scene file needs at most 3 levels"]) from None
    problems = []
    for key in doc:
        if key not in _TOP:
            problems.append(f"{key}: unknown section{_near(key, _TOP)}; "
                            f"valid sections: {', '.join(_TOP)}")
    sections = {}
    for name, schema in _SECTIONS.items():
        if name in doc:
            if not isinstance(doc[name], dict):
                problems.append(f"{name}: must be a table [{name}], got {_show(doc[name])}")
                continue
            sections[name] = _check_table(doc[name], schema, f"{name}.", problems)
    run = RunSettings(**sections.get("run", {}))
    if "run" in doc and isinstance(doc["run"], dict) and \
            "t_end" in doc["run"] and "steps" in doc["run"]:
        problems.append("run.steps: give either t_end or steps, not both; delete one")
    elif run.steps is not None and run.steps > MAX_STEPS:
        problems.append(f"run.steps: {run.steps} is more than {MAX_STEPS} (2**53); "
                        "use fewer steps")
    elif run.steps is None and not (ratio := (1.0 if run.t_end is None else run.t_end)
                                    / run.dt) <= MAX_STEPS:
        problems.append(f"run.t_end: {_too_many_steps(ratio)}")
    blocks, whole = {}, []
    for name in ("particles", *_BLOCKS):
        raw = doc.get(name, [])
        if not isinstance(raw, list) or not all(isinstance(b, dict) for b in raw):
            problems.append(f"{name}: must be [[{name}]] blocks (an array of tables), "
                            f"write [[{name}]] instead of [{name}]")
            raw = []
        blocks[name] = []
        for i, table in enumerate(raw, start=1):
            where = f"{name}#{i}."
            before = len(problems)
            if name == "particles":
                b = _particle_block(table, where, problems)
            else:
                b = _check_table(table, _BLOCKS[name], where, problems)
            if b is not None:
                blocks[name].append(b)
                if name == "particles":
                    whole.append(len(problems) == before and _blocks_are_whole(b, b["kind"]))
    for i, p in enumerate(blocks["planes"], start=1):
        if "normal" in p and not any(p["normal"]):
            problems.append(f"planes#{i}.normal: must not be [0, 0, 0]; "
                            "e.g. normal = [0.0, 0.0, 1.0]")
        if p.get("restitution", 0.0) > 1.0:
            problems.append(f"planes#{i}.restitution: must be in [0, 1], "
                            f"got {p['restitution']:g}; e.g. restitution = 0.5")
    dtype = np.dtype(sections.get("scene", {}).get("dtype", "float64"))
    base = os.path.dirname(os.path.abspath(path))
    n = n_springs = read = 0
    sized = []
    for i, b in enumerate(blocks["particles"], start=1):
        where = f"particles#{i}."
        size = _block_size(b, base, where, problems)
        if size is None:
            whole[i - 1] = False
            continue
        size, springs, nbytes = size
        pin = b.get("pin")
        if isinstance(pin, list) and pin and max(pin) >= size:
            problems.append(f"{where}pin: particle {max(pin)} is not in this block of "
                            f"{size} particles (valid: 0..{size - 1})")
        b["size"], b["first"] = size, n
        n, n_springs, read = n + size, n_springs + springs, read + nbytes
        sized.append((size, where, b, whole[i - 1]))
    for i, s in enumerate(blocks["springs"], start=1):
        n_springs += len(s.get("pairs", []))
        bad = [ab for ab in s.get("pairs", []) if max(ab) >= n or ab[0] == ab[1]]
        if bad:
            problems.append(f"springs#{i}.pairs: pair {bad[0]} is not two different particles "
                            f"of the scene's {n} (valid: 0..{n - 1}, numbered across "
                            "[[particles]] blocks in file order)")
    need, limit = memory_needed(n, n_springs, dtype, read), memory_limit()
    if need > limit:
        size, where, b, _ = max(sized, key=lambda t: t[0], default=(0, "springs", None, 0))
        key = {"box": "count", "grid": "shape", "cloth": "shape", "file": "path"}[
            b["kind"]] if b is not None else ""
        problems.append(f"{where}{key}: the scene needs about {_size_text(need)} of memory "
                        f"({n} particles, {n_springs} springs; this block has {size}), more "
                        f"than this machine's {_size_text(limit)}; use fewer particles")
    else:
        # Only now, with the sizes known to fit: the values in the dtype and
        # the contents of referenced files.
        for size, where, b, ok in sized:
            if not ok:  # a key is missing or bad: already reported
                continue
            if b["kind"] == "file":
                _check_file_arrays(b, base, where, dtype, problems)
                continue
            _check_positions(b, where, dtype, problems)
            _check_velocity(b, where, dtype, problems)
            _check_mass(b["mass"], where, dtype, problems)
            if b["kind"] == "cloth":
                _check_params([(where, k, b[k]) for k in ("ks", "kd", "shear_ks", "shear_kd")],
                              dtype, problems)
    params = [(f"springs#{i}.", k, s.get(k)) for i, s in enumerate(blocks["springs"], start=1)
              for k in ("ks", "kd", "rest")]
    params += [(f"planes#{i}.", k, p.get(k)) for i, p in enumerate(blocks["planes"], start=1)
               for k in ("point", "restitution", "friction")]
    params += [("gravity.", "g", sections.get("gravity", {}).get("g")),
               ("drag.", "k", sections.get("drag", {}).get("k"))]
    _check_params(params, dtype, problems)
    for b in blocks["particles"]:
        b.pop("headers", None)
    if problems:
        raise SceneFileError(path, problems)
    return SceneSpec(path=str(path), scene=sections.get("scene", _defaults("scene")), run=run,
                     gravity=sections.get("gravity"), drag=sections.get("drag"),
                     particles=blocks["particles"], springs=blocks["springs"],
                     planes=blocks["planes"])


def _defaults(section):
    return {k: d for k, (_, d, _) in _SECTIONS[section].items()}


#: Largest scene file read [bytes]: a path to /dev/zero or a huge file is
#: refused instead of filling the memory.
MAX_FILE_BYTES = 256 * 2 ** 20


def load(path):
    """Read and check the scene file at ``path``; returns a :class:`SceneSpec`.

    Raises :class:`SceneFileError` for everything :func:`build` would refuse.
    """
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise SceneFileError(path, [f"cannot read the file: {e.strerror}"]) from None
    if len(raw) > MAX_FILE_BYTES:
        raise SceneFileError(path, [f"larger than {_size_text(MAX_FILE_BYTES)}; not a scene "
                                    "file (put large data in a kind = \"file\" block)"])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneFileError(path, [f"not UTF-8 text ({e}); save it as UTF-8"]) from None
    return loads(text, path)


def check(path):
    """Everything ``fastparticles run`` checks, without stepping; returns the spec.

    :func:`load` already refuses everything :func:`build` would; this also
    builds the scene (once the memory check has passed, so it is affordable),
    so that no disagreement between the two is possible: ``validate`` that
    calls it says "ok" only for files that ``run`` builds.  Raises
    :class:`SceneFileError`.
    """
    spec = load(path)
    build(spec)
    return spec


# -- building ----------------------------------------------------------------
def _cloth_pins(pin, shape, corners):
    if pin == "corners":
        return corners
    if pin == "two_corners":
        return corners[:2]
    return np.asarray(pin if isinstance(pin, list) else [], dtype=np.int64)


def build(spec):
    """Build the :class:`Scene` a spec describes.

    Returns ``(scene, springs)``: ``springs`` is an int64 (M, 2) array of all
    spring pairs (for outputs and pictures).  A spec from :func:`load` builds;
    should the Scene API still refuse a value, or memory run out, that is a
    :class:`SceneFileError` naming the block.
    """
    from . import builders
    from .forces import Drag, Gravity, Springs
    from .planes import Plane
    from .scene import Scene

    dtype = np.dtype(spec.scene["dtype"])
    scene = Scene(dtype=dtype)
    all_pairs, pins = [], []
    where = "scene:"
    try:
        for i, b in enumerate(spec.particles, start=1):
            where = f"particles#{i}:"
            kind, v, mass = b["kind"], np.asarray(b["velocity"], float), b["mass"]
            springs, local_pins = [], b["pin"] if isinstance(b["pin"], list) else []
            if kind == "box":
                x = builders.box(b["count"], b["low"], b["high"], seed=b["seed"])
                rng = np.random.default_rng([b["seed"], 1])  # a stream apart from positions
                vel = v + b["velocity_jitter"] * (2.0 * rng.random(x.shape) - 1.0)
            elif kind == "grid":
                x = builders.grid(b["shape"], b["spacing"], b["origin"])
                vel = np.tile(v, (x.shape[0], 1))
            elif kind == "cloth":
                x, structural, shear, corners = builders.cloth(b["shape"], b["spacing"],
                                                               b["origin"])
                vel = np.tile(v, (x.shape[0], 1))
                sks = b["ks"] if b["shear_ks"] is None else b["shear_ks"]
                skd = b["kd"] if b["shear_kd"] is None else b["shear_kd"]
                springs = [(structural, b["ks"], b["kd"]), (shear, sks, skd)]
                local_pins = _cloth_pins(b["pin"], b["shape"], corners)
            else:  # read and checked by load
                data = b["arrays"]
                x = data["x"]
                vel = data["v"] if data["v"] is not None else np.tile(v, (len(x), 1))
                if data["mass"] is not None:
                    mass = data["mass"]
            first = scene.add_particles(x, v=vel, mass=mass)
            first = first[0] if first.size else scene.n
            for pairs, ks, kd in springs:
                if len(pairs):
                    scene.add(Springs(first + pairs, ks=ks, kd=kd))
                    all_pairs.append(first + pairs)
            pins.extend(first + np.asarray(local_pins, dtype=np.int64))
        for i, s in enumerate(spec.springs, start=1):
            where = f"springs#{i}:"
            pairs = np.asarray(s["pairs"], dtype=np.int64).reshape(-1, 2)
            if len(pairs):
                scene.add(Springs(pairs, ks=s["ks"], kd=s["kd"], rest=s["rest"]))
                all_pairs.append(pairs)
        where = "particles:"
        if pins:
            scene.pin(np.asarray(pins, dtype=np.int64))
        where = "gravity:"
        if spec.gravity is not None:
            scene.add(Gravity(spec.gravity["g"]))
        where = "drag:"
        if spec.drag is not None and spec.drag["k"] > 0:
            scene.add(Drag(k=spec.drag["k"]))
        for i, p in enumerate(spec.planes, start=1):
            where = f"planes#{i}:"
            scene.add(Plane(point=p["point"], normal=p["normal"], restitution=p["restitution"],
                            friction=p["friction"]))
        where = "springs:"
        pairs = np.concatenate(all_pairs) if all_pairs else np.zeros((0, 2), np.int64)
    except (ValueError, TypeError) as e:  # the Scene API's documented input errors
        raise SceneFileError(spec.path, [f"{where} cannot build: {e}"]) from None
    except MemoryError:
        raise SceneFileError(spec.path, [f"{where} not enough memory to build the scene "
                                         f"({scene.n} particles so far); use fewer "
                                         "particles"]) from None
    return scene, pairs


# -- Python access to what `fastparticles run` builds --------------------------
@dataclass(frozen=True)
class LoadedScene:
    """A scene file as ``fastparticles run`` builds it; unpacks as ``scene,
    settings = load_scene(path)``.

    Attributes
    ----------
    scene : Scene
        The built scene, at t = 0.
    settings : RunSettings
        The file's [run] table (with any overrides): method, dt, t_end or
        steps, record_every, record_v, rtol, atol.
    """

    scene: object
    settings: RunSettings

    def __iter__(self):
        return iter((self.scene, self.settings))

    def run(self):
        """Run the scene as ``fastparticles run`` does; returns a :class:`Trajectory`.

        Takes ``settings.n_steps()`` steps of ``settings.dt`` with
        ``settings.method`` and records the frames the command writes (the
        start, every ``settings.every()`` steps and the end; velocities when
        ``settings.record_v``).  ``settings.rtol``/``atol`` go to an adaptive
        method when set.
        """
        s, scene = self.settings, self.scene
        tol = {k: getattr(s, k) for k in ("rtol", "atol") if getattr(s, k) is not None}
        return scene.run(scene.t + s.n_steps() * s.dt, dt=s.dt, method=s.method,
                         record_every=s.every(), record_v=bool(s.record_v), **tol)


def load_scene(path, **overrides):
    """Read, check and build the scene file ``path`` as ``fastparticles run`` does.

    Parameters
    ----------
    path : str or os.PathLike
        A scene file (TOML).
    **overrides
        Values replacing the file's [run] ones, as the command's options do:
        ``method``, ``dt``, ``t_end``, ``steps`` (one of ``t_end``/``steps``
        replaces the other), ``record_every``, ``record_v``.  None keeps
        the file's value.

    Returns
    -------
    LoadedScene
        ``(scene, settings)``; ``.run()`` runs it as the command would.

    Raises
    ------
    SceneFileError
        The file is invalid (every problem named, with its key and a fix),
        or the scene cannot be built.
    TypeError
        An unknown override.
    """
    from .runner import with_overrides

    known = ("method", "dt", "t_end", "steps", "record_every", "record_v")
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise TypeError(f"load_scene: unknown override {unknown[0]!r}; use one of "
                        f"{', '.join(known)}")
    spec = load(path)
    settings = with_overrides(spec.run, **overrides)
    settings.n_steps()  # a ValueError for too many steps now, not at run
    try:
        scene, _ = build(spec)
    except SceneFileError:
        raise
    except (ValueError, TypeError) as e:
        raise SceneFileError(path, [f"cannot build the scene: {e}"]) from None
    return LoadedScene(scene, settings)
