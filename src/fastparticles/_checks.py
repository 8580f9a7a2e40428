"""Input checks at the Python boundary.

Each function takes a user value and the name of the field it came from, and
returns a clean NumPy value or raises ``TypeError``/``ValueError`` naming that
field and what is allowed.  Nothing here changes any state.
"""

import numbers
import operator

import numpy as np

_NUMERIC_KINDS = "iuf"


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


def vec3(value, name, dtype=np.float64):
    """A finite 3-vector, as a float array of shape (3,)."""
    return real_array(value, name, dtype, "(3,)", ndim=1, last=3)


def scalar(value, name, low=None, low_open=False, high=None):
    """A finite real number within optional bounds, as a Python float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: must be a real number, got {type(value).__name__}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if low is not None and (v <= low if low_open else v < low):
        rel = ">" if low_open else ">="
        raise ValueError(f"{name}: must be {rel} {low}, got {value!r}")
    if high is not None and v > high:
        raise ValueError(f"{name}: must be <= {high}, got {value!r}")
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
            raise ValueError(f"{name}: must be {rel} {low}; item {i} is {out[i]!r}")
    return out


def count(value, name, low=0):
    """A Python int >= ``low`` (bools and floats rejected)."""
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: must be an integer, got bool")
    try:
        v = operator.index(value)
    except TypeError:
        raise TypeError(f"{name}: must be an integer, got {type(value).__name__}") from None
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
