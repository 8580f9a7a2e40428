"""Input checks: the one vocabulary of the API, scene files and the CLI.

Each function takes a user value and the name of the field it came from, and
returns a clean value or raises ``TypeError``/``ValueError`` whose message
starts with that name: ``"<name>: <what is wrong>"``.  The Scene API passes
its parameter names (``Plane.normal``), a scene file its key paths
(``planes#2.normal``), the command line its options (``--dt``); each caller
adds its own fix hint after the message.  Nothing here changes any state.
"""

import difflib
import numbers
import operator
import reprlib

import numpy as np

_NUMERIC_KINDS = "iuf"

_REPR = reprlib.Repr()
# A bad value is quoted in the message: short, and bounded however big or
# deep the value is.
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlist = _REPR.maxdict = 6
_REPR.maxlevel = 3


def show(value):
    """A bad value as a message quotes it: its type and a bounded repr."""
    return _REPR.repr(value) if isinstance(value, str) else \
        f"{type(value).__name__} {_REPR.repr(value)}"


def short(value):
    """A bounded repr of ``value`` (no type)."""
    return _REPR.repr(value)


def near(word, options):
    """`` (did you mean 'x'?)`` for a near miss among ``options``, else ``""``."""
    close = difflib.get_close_matches(str(word), list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _as_array(value, name):
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(f"{name}: cannot be read as a numeric array ({exc})") from None
    if arr.dtype.kind not in _NUMERIC_KINDS:
        raise TypeError(f"{name}: must hold real numbers (int or float), got dtype {arr.dtype}")
    return arr


def real_array(value, name, dtype, shape_desc, ndim=None, last=None):
    """A real, finite array cast to ``dtype``, optionally of a given shape."""
    arr = _as_array(value, name)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: must have shape {shape_desc}, got shape {arr.shape}")
    if last is not None and arr.shape[-1] != last:
        raise ValueError(f"{name}: must have shape {shape_desc}, got shape {arr.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.array(arr, dtype=dtype, order="C", copy=True)
    if not np.all(np.isfinite(out)):
        bad = np.argwhere(~np.isfinite(out))[0]
        where = f" at index {tuple(int(i) for i in bad)}" if out.ndim else ""
        raise ValueError(f"{name}: must be finite in {np.dtype(dtype).name}; "
                         f"found a NaN, inf or out-of-range value{where}")
    return out


def points(value, name, dtype, n=None):
    """An (n, 3) array of finite values."""
    desc = "(n, 3)" if n is None else f"({n}, 3)"
    arr = real_array(value, name, dtype, desc, ndim=2, last=3)
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name}: must have shape {desc}, got shape {arr.shape}")
    return arr


def points_t(value, name, dtype, n=None):
    """:func:`points`, returned transposed: the (3, n) structure-of-arrays
    copy the state keeps, made in one pass (no (n, 3) copy beside it)."""
    desc = "(n, 3)" if n is None else f"({n}, 3)"
    arr = _as_array(value, name)
    if arr.ndim != 2 or arr.shape[-1] != 3 or (n is not None and arr.shape[0] != n):
        raise ValueError(f"{name}: must have shape {desc}, got shape {arr.shape}")
    out = np.empty((3, arr.shape[0]), dtype)
    with np.errstate(over="ignore", invalid="ignore"):
        out[...] = arr.T
    if not np.all(np.isfinite(out)):
        d, i = np.argwhere(~np.isfinite(out))[0]
        raise ValueError(f"{name}: must be finite in {np.dtype(dtype).name}; "
                         f"found a NaN, inf or out-of-range value at index ({int(i)}, {int(d)})")
    return out


def vec3(value, name, dtype=np.float64):
    """A finite 3-vector, as a float array of shape (3,)."""
    return real_array(value, name, dtype, "(3,)", ndim=1, last=3)


def scalar(value, name, low=None, low_open=False, high=None):
    """A finite real number within optional bounds, as a Python float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: must be a real number, got {show(value)}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    below = low is not None and (v <= low if low_open else v < low)
    if below or (high is not None and v > high):
        if low is not None and high is not None:
            want = f"in {'(' if low_open else '['}{low:g}, {high:g}]"
        elif below:
            want = f"{'>' if low_open else '>='} {low:g}"
        else:
            want = f"<= {high:g}"
        raise ValueError(f"{name}: must be {want}, got {value!r}")
    return v


def per_item(value, name, count, dtype, low=None, low_open=False):
    """A scalar broadcast to ``count`` items, or an array of that length."""
    arr = _as_array(value, name)
    if arr.ndim == 0:
        arr = np.full(count, arr, dtype=arr.dtype)
    elif arr.shape != (count,):
        raise ValueError(f"{name}: must be a scalar or have shape ({count},), got shape {arr.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.array(arr, dtype=dtype, copy=True)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: must be finite in {np.dtype(dtype).name}")
    if low is not None:
        bad = out <= low if low_open else out < low
        if np.any(bad):
            rel = ">" if low_open else ">="
            i = int(np.argmax(bad))
            raise ValueError(f"{name}: must be {rel} {low:g}; item {i} is {out[i]!r}")
    return out


def count(value, name, low=0):
    """A Python int >= ``low`` (bools and floats rejected)."""
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: must be an integer, got {show(value)}")
    try:
        v = operator.index(value)
    except TypeError:
        raise TypeError(f"{name}: must be an integer, got {show(value)}") from None
    if v < low:
        raise ValueError(f"{name}: must be >= {low}, got {v}")
    return v


def indices(value, name, n, shape_desc="(k,)", ndim=1, last=None):
    """Integer indices in [0, n), no negatives, no floats; as int64."""
    try:
        arr = np.asarray(value)
    except Exception as exc:
        raise TypeError(f"{name}: cannot be read as an integer array ({exc})") from None
    if arr.size == 0 and arr.dtype.kind == "f":
        arr = arr.astype(np.int64)  # np.asarray([]) is float64; an empty list is fine
    if arr.dtype.kind not in "iu":
        raise TypeError(f"{name}: must hold integers, got dtype {arr.dtype}")
    if ndim == 1 and arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != ndim or (last is not None and arr.shape[-1] != last):
        if not (arr.size == 0 and last is not None and ndim == 2):
            raise ValueError(f"{name}: must have shape {shape_desc}, got shape {arr.shape}")
        arr = arr.reshape(0, last)
    if arr.size:
        lo, hi = arr.min(), arr.max()
        if lo < 0:
            raise ValueError(f"{name}: indices must be >= 0 (negative indices do not wrap), got {int(lo)}")
        if hi >= n:
            valid = f"valid: 0..{n - 1}" if n else "the scene has no particles yet"
            raise ValueError(f"{name}: index {int(hi)} is out of range for {n} particles "
                             f"({valid})")
    return np.array(arr, dtype=np.int64, order="C", copy=True)


def dtype_choice(value, name="dtype"):
    try:
        dt = np.dtype(value)
    except TypeError:
        raise TypeError(f"{name}: must be float64 or float32, got {value!r}") from None
    if dt not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise ValueError(f"{name}: must be float64 or float32, got {dt}")
    return dt


def masses(value, name, count, dtype):
    """Masses [kg]: finite and > 0 with ``1/mass`` finite in ``dtype``.

    Returns ``(mass, inv_mass)``, arrays of shape (count,) in ``dtype``
    (``inv_mass`` computed in float64, then cast).
    """
    dtype = np.dtype(dtype)
    m = per_item(value, name, count, dtype, low=0.0, low_open=True)
    with np.errstate(over="ignore", divide="ignore"):
        inv = (np.float64(1.0) / m).astype(dtype)
    if not np.all(np.isfinite(inv)):
        i = int(np.argmax(~np.isfinite(inv)))
        raise ValueError(f"{name}: 1/mass must be finite in {dtype.name}; item {i} is "
                         f"{m[i]!r}, too small; use a larger mass or float64")
    return m, inv


# -- plain values (scene files, options) ---------------------------------------
def text(value, name):
    """A string."""
    if not isinstance(value, str):
        raise TypeError(f"{name}: must be a string, got {show(value)}")
    return value


def flag(value, name):
    """A bool (``true`` or ``false`` in a file)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: must be true or false, got {show(value)}")
    return bool(value)


def choice(value, name, options):
    """One of the strings ``options``; a near miss is suggested."""
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{name}: must be one of {', '.join(map(repr, options))}, got "
                         f"{show(value)}{near(value, options)}")
    return value


def sequence(value, name, item, length=None, what="numbers"):
    """A list (or tuple) whose items each pass ``item(x, name)``; a list back.

    An item's problem is reported as ``"<name>: item <i>: ..."``.
    """
    if not isinstance(value, (list, tuple)) or (length is not None and len(value) != length):
        want = f"a list of {length} {what}" if length else f"a list of {what}"
        raise TypeError(f"{name}: must be {want}, got {show(value)}")
    return [item(x, f"{name}: item {i}") for i, x in enumerate(value)]


def numbers3(value, name):
    """A list of 3 finite real numbers (floats)."""
    return sequence(value, name, scalar, 3)


# -- rules of the physics objects (one place, whoever asks) -------------------------
def direction(value, name, dtype=np.float64):
    """A finite, non-zero 3-vector (a plane's normal, normalised by its user)."""
    v = vec3(value, name, dtype)
    if not np.any(v):
        raise ValueError(f"{name}: must not be [0, 0, 0] (a non-zero vector: it is "
                         "normalised)")
    return v


def box_bounds(low, high, name="high"):
    """The corners of a box [m]: finite 3-vectors with ``high >= low`` and
    ``high - low`` finite in float64; returns the float64 pair.  ``name`` is
    the field a problem is reported under (``high``)."""
    lo, hi = vec3(low, "low"), vec3(high, "high")
    got = f"got low = {short(lo.tolist())}, high = {short(hi.tolist())}"
    if np.any(hi < lo):
        raise ValueError(f"{name}: must be >= low in every component, {got}")
    with np.errstate(over="ignore"):
        if not np.all(np.isfinite(hi - lo)):
            raise ValueError(f"{name}: high - low overflows float64, {got}; use a smaller box")
    return lo, hi


def pairs(value, name, n=None, numbering="", shape_desc="(m, 2)"):
    """Spring pairs: an (m, 2) int64 array of two different particles each,
    below ``n`` when given (``numbering`` says how particles are numbered).
    The one rule for the API's ``Springs`` and scene files' ``[[springs]]``."""
    p = indices(value, name, n=np.iinfo(np.int64).max, shape_desc=shape_desc, ndim=2, last=2)
    same = p[:, 0] == p[:, 1]
    beyond = p.max(axis=1) >= n if n is not None and p.size else np.zeros(len(p), bool)
    if np.any(same | beyond):
        i = int(np.argmax(same | beyond))
        of = "" if n is None else (f" of the scene's {n}" if n else " of the scene's 0 particles")
        valid = f" (valid: 0..{n - 1}{numbering})" if n else \
            (" (there are none yet)" if n == 0 else "")
        why = (f"spring {i} joins particle {int(p[i, 0])} to itself" if same[i] else
               f"particle {int(p[i].max())} is out of range: add the particles first")
        raise ValueError(f"{name}: pair {p[i].tolist()} is not two different "
                         f"particles{of}{valid}, at item {i} ({why})")
    return p


# -- particle interactions (radii, the periodic box) ----------------------------
def radii(value, name, count, dtype):
    """Sphere radii [m]: a scalar or (count,) array, finite in ``dtype`` and
    ``>= 0``; returned as (count,) in ``dtype``."""
    return per_item(value, name, count, np.dtype(dtype), low=0.0)


def periodic_flags(value, name):
    """Three booleans, one per axis (``(True, False, True)``), as a tuple."""
    if isinstance(value, np.ndarray) and value.dtype == bool and value.shape == (3,):
        value = value.tolist()
    return tuple(sequence(value, name, flag, length=3, what="booleans (one per axis)"))


def open_box(low, high, name):
    """Box corners [m]: finite 3-vectors with ``high > low`` on every axis
    (a box with volume) and ``high - low`` finite; the float64 pair.  The
    fields are reported as ``<name>.lo`` and ``<name>.hi``."""
    lo, hi = vec3(low, f"{name}.lo"), vec3(high, f"{name}.hi")
    got = f"got lo = {short(lo.tolist())}, hi = {short(hi.tolist())}"
    if np.any(hi <= lo):
        raise ValueError(f"{name}.hi: must be > lo in every component, {got}")
    with np.errstate(over="ignore"):
        if not np.all(np.isfinite(hi - lo)):
            raise ValueError(f"{name}.hi: hi - lo overflows float64, {got}; use a smaller box")
    return lo, hi
