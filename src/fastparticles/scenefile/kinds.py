"""The particle kinds of ``[[particles]]`` blocks: one table, kind -> :class:`Kind`.

A kind is its keys (the schema, added to :data:`schema.COMMON`), a size
function (particles, springs and bytes read, in Python integers, before
anything is allocated) and a builder (positions, velocities, masses, springs
and pins, handed to the Scene API by :mod:`build`).  A builder also says
which key of the block each API field came from, so that a value the API
refuses is reported under the key that set it.
"""

import math
import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import _checks
from . import files
from .schema import COMMON, REQUIRED, check_table, integer, integers, real, text, vec3


@dataclass(frozen=True)
class Kind:
    """One kind of particle block."""

    #: key -> (check, default, example), as in schema.SECTIONS.
    schema: dict
    #: the key a size problem is reported under.
    size_key: str
    #: size(block, base, where, problems) -> (particles, springs, bytes read) or None.
    size: Callable
    #: build(block) -> Parts.
    build: Callable


@dataclass
class Parts:
    """What a block adds to the scene; ``keys`` maps the Scene API's field
    names (``x``, ``v``, ``mass``) to ``(key, name shown)`` in the block."""

    x: np.ndarray
    v: np.ndarray
    mass: object
    keys: dict
    springs: list | tuple = ()   # [(pairs, ks, kd, {API field: (key, shown)})]
    #: particle numbers within the block (None: the block's ``pin`` list).
    pins: object = None


def _fits(value, dtype):
    """Whether ``value`` is finite in ``dtype`` (as the API casts it)."""
    try:
        _checks.real_array(value, "", dtype, "")
    except ValueError:
        return False
    return True


def _velocity(block, dtype, n):
    v = np.asarray(block["velocity"], float)
    return np.tile(v, (n, 1)), {"v": ("velocity", "v")}


# -- box ------------------------------------------------------------------------------
def _box_size(block, base, where, problems):
    return block["count"], 0, 0


def _box(block, dtype):
    from .. import builders

    x = builders.box(block["count"], block["low"], block["high"], seed=block["seed"])
    rng = np.random.default_rng([block["seed"], 1])  # a stream apart from positions
    j = block["velocity_jitter"]
    v = np.asarray(block["velocity"], float) + j * (2.0 * rng.random(x.shape) - 1.0)
    jittered = j > 0 and _fits(block["velocity"], dtype)
    return Parts(x, v, block["mass"], {
        "x": ("high" if _fits(block["low"], dtype) else "low", "x"),
        "v": ("velocity_jitter" if jittered else "velocity", "v"), "mass": ("mass", "mass")})


# -- grid and cloth -------------------------------------------------------------------------
def _lattice_keys(block, dtype):
    where = "spacing" if _fits(block["origin"], dtype) else "origin"
    return {"x": (where, "x"), "mass": ("mass", "mass")}


def _grid_size(block, base, where, problems):
    return math.prod(block["shape"]), 0, 0


def _grid(block, dtype):
    from .. import builders

    x = builders.grid(block["shape"], block["spacing"], block["origin"])
    v, keys = _velocity(block, dtype, len(x))
    return Parts(x, v, block["mass"], {**keys, **_lattice_keys(block, dtype)})


def _cloth_size(block, base, where, problems):
    nx, ny = block["shape"]
    return nx * ny, (nx - 1) * ny + nx * (ny - 1) + 2 * (nx - 1) * (ny - 1), 0


def _cloth(block, dtype):
    from .. import builders

    x, structural, shear, corners = builders.cloth(block["shape"], block["spacing"],
                                                   block["origin"])
    v, keys = _velocity(block, dtype, len(x))
    sks, skd = (block[k] if block[k] is not None else block[k[6:]]
                for k in ("shear_ks", "shear_kd"))
    shear_keys = {"Springs.ks": "shear_ks" if block["shear_ks"] is not None else "ks",
                  "Springs.kd": "shear_kd" if block["shear_kd"] is not None else "kd"}
    springs = [(structural, block["ks"], block["kd"], {"Springs.ks": "ks", "Springs.kd": "kd"}),
               (shear, sks, skd, shear_keys)]
    pin = block["pin"]
    pins = corners if pin == "corners" else corners[:2] if pin == "two_corners" else \
        pin if isinstance(pin, list) else ()
    return Parts(x, v, block["mass"], {**keys, **_lattice_keys(block, dtype)}, springs, pins)


# -- fcc: a face-centred cubic lattice with thermal velocities ---------------------------
#: The fcc basis in units of the lattice constant (4 particles per cubic cell).
_FCC = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]])


def _fcc_size(block, base, where, problems):
    return 4 * math.prod(block["shape"]), 0, 0


def thermal(n, mass, temperature, seed):
    """Velocities (n, 3) [m/s] at ``temperature`` in units where k_B = 1
    (reduced Lennard-Jones units: T in epsilon): Gaussian, seeded, with the
    centre-of-mass velocity removed and scaled so that
    ``sum(m v^2) / (3 (n - 1)) = temperature`` exactly (as LAMMPS's
    ``velocity ... create`` does).  Zeros for n < 2 or temperature 0."""
    rng = np.random.default_rng([seed, 2])  # a stream apart from box positions
    v = rng.standard_normal((n, 3))
    if n < 2 or temperature == 0:
        return np.zeros((n, 3))
    v -= v.mean(axis=0)  # equal masses: the centre of mass stays at rest
    scale = math.sqrt(temperature * 3 * (n - 1) / (mass * float((v * v).sum())))
    return v * scale


def _fcc(block, dtype):
    cells = np.stack(np.meshgrid(*[np.arange(k) for k in block["shape"]], indexing="ij"),
                     -1).reshape(-1, 1, 3)
    x = np.asarray(block["origin"], float) + block["spacing"] * (cells + _FCC).reshape(-1, 3)
    T = block["temperature"]
    v = np.asarray(block["velocity"], float) + thermal(len(x), block["mass"], T, block["seed"])
    vkey = "temperature" if T > 0 and _fits(block["velocity"], dtype) else "velocity"
    return Parts(x, v, block["mass"], {**_lattice_keys(block, dtype), "v": (vkey, "v")})


# -- file -----------------------------------------------------------------------------------
def _file(block, dtype):
    data, name = block["arrays"], repr(os.path.basename(block["path"]))
    x = data["x"]
    keys = {"x": ("path", f"'x' in {name}")}
    if data["v"] is not None:
        v = data["v"]
        keys["v"] = ("path", f"'v' in {name}")
    else:
        v, more = _velocity(block, dtype, len(x))
        keys.update(more)
    mass = block["mass"] if data["mass"] is None else data["mass"]
    keys["mass"] = ("mass", "mass") if data["mass"] is None else ("path", f"'mass' in {name}")
    return Parts(x, v, mass, keys)


KINDS = {
    "box": Kind({
        "count": (integer(0), REQUIRED, "1000"),
        "low": (vec3, REQUIRED, "[0.0, 0.0, 1.0]"),
        "high": (vec3, REQUIRED, "[1.0, 1.0, 2.0]"),
        "seed": (integer(0), 0, "0"),
        "velocity_jitter": (real(0.0), 0.0, "0.5"),
    }, "count", _box_size, _box),
    "grid": Kind({
        "shape": (integers(1, 3, "integers >= 1"), REQUIRED, "[10, 10, 10]"),
        "spacing": (real(0.0, True), REQUIRED, "0.05"),
        "origin": (vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, 1.0]"),
    }, "shape", _grid_size, _grid),
    "cloth": Kind({
        "shape": (integers(2, 2, "integers >= 2"), REQUIRED, "[50, 50]"),
        "spacing": (real(0.0, True), REQUIRED, "0.02"),
        "origin": (vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, 1.0]"),
        "ks": (real(0.0), 500.0, "500.0"),
        "kd": (real(0.0), 0.5, "0.5"),
        "shear_ks": (real(0.0), None, "100.0"),
        "shear_kd": (real(0.0), None, "0.1"),
    }, "shape", _cloth_size, _cloth),
    "fcc": Kind({
        "shape": (integers(1, 3, "integers >= 1"), REQUIRED, "[8, 8, 8]"),
        "spacing": (real(0.0, True), REQUIRED, "1.6796"),
        "origin": (vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, 0.0]"),
        "temperature": (real(0.0), 0.0, "1.5"),
        "seed": (integer(0), 0, "0"),
    }, "shape", _fcc_size, _fcc),
    "file": Kind({
        "path": (text, REQUIRED, '"start.npz"'),
        "frame": (integer(-(2 ** 62)), -1, "-1"),
    }, "path", files.size, _file),
}


def particle_block(table, where, problems):
    """The checked block, or None; a key whose value failed its check is
    absent from the block (its problem is reported), so later checks look
    each key up with ``in``/``get``.  ``block["whole"]``: no key failed."""
    kind = table.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        shown = "missing" if kind is None else \
            f"unknown kind {_checks.show(kind)}{_checks.near(kind, KINDS)}"
        problems.append(f"{where}kind: {shown}; use one of {', '.join(map(repr, KINDS))}, "
                        'e.g. kind = "box"')
        return None
    before = len(problems)
    schema = {**COMMON, **KINDS[kind].schema}
    block = check_table(table, schema, where, problems)
    pin = block.get("pin")
    if isinstance(pin, str) and pin != "none" and kind != "cloth":
        problems.append(f'{where}pin: "{pin}" is for cloth blocks; for kind '
                        f'"{kind}" give a list of particle numbers, e.g. pin = [0]')
    if kind == "box" and "low" in block and "high" in block:
        try:
            _checks.box_bounds(block["low"], block["high"], f"{where}high")
        except ValueError as e:
            problems.append(str(e))
    block["whole"] = len(problems) == before and all(k in block for k in schema)
    return block


def block_size(block, base, where, problems):
    """(particles, springs, bytes read from a file) of a whole block, or None.

    Sizes are Python ints: a shape like [2**32, 2**32, 1] is 2**64
    particles, not 0 as its int64 product would be.
    """
    kind = KINDS[block["kind"]]
    if kind.size_key not in block:  # already reported
        return None
    found = kind.size(block, base, where, problems)
    if found is not None:
        pin = block.get("pin")
        if isinstance(pin, list) and pin and max(pin) >= found[0]:
            problems.append(f"{where}pin: particle {max(pin)} is not in this block of "
                            f"{found[0]} particles (valid: 0..{found[0] - 1})")
    return found
