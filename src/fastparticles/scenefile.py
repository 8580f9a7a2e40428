"""Scene files: TOML in, a checked description out, a :class:`Scene` built from it.

The schema is in ``DESIGN.md`` ("Command line contract").  :func:`load`
checks the whole file before anything is built: every unknown key, wrong type
or bad value is reported at once, each line naming the file, the key path
(``particles#2.count`` is the key ``count`` of the second ``[[particles]]``
block) and a fix.
"""

import difflib
import math
import os
import tomllib
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SceneFileError", "SceneSpec", "RunSettings", "load", "loads", "build"]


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
def _show(v):
    return f"{type(v).__name__} {v!r}" if not isinstance(v, str) else repr(v)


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
        """Fixed steps of ``dt`` from t = 0: ``steps``, or ``round(t_end / dt)``."""
        if self.steps is not None:
            return self.steps
        return int(round((1.0 if self.t_end is None else self.t_end) / self.dt))

    def every(self):
        """Steps between recorded frames (default: about 100 frames)."""
        return self.record_every or max(1, round(self.n_steps() / 100))


@dataclass
class SceneSpec:
    """A checked scene file: plain values, defaults filled in."""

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
    kind = table.get("kind")
    if kind not in _KINDS:
        shown = "missing" if kind is None else f"unknown kind {_show(kind)}{_near(kind, _KINDS)}"
        problems.append(f"{where}kind: {shown}; use one of {', '.join(map(repr, _KINDS))}, "
                        'e.g. kind = "box"')
        return None
    block = _check_table(table, {**_COMMON, **_KINDS[kind]}, where, problems)
    if isinstance(block.get("pin"), str) and block["pin"] != "none" and kind != "cloth":
        problems.append(f'{where}pin: "{block["pin"]}" is for cloth blocks; for kind '
                        f'"{kind}" give a list of particle numbers, e.g. pin = [0]')
    if kind == "box" and "low" in block and "high" in block and \
            any(h < lo for lo, h in zip(block["low"], block["high"])):
        problems.append(f"{where}high: must be >= low in every component; "
                        f"got low = {block['low']}, high = {block['high']}")
    return block


def _block_size(block, base, where, problems):
    kind = block["kind"]
    key = {"box": "count", "grid": "shape", "cloth": "shape", "file": "path"}[kind]
    if key not in block:  # already reported
        return None
    if kind == "box":
        return block["count"]
    if kind in ("grid", "cloth"):
        return int(np.prod(block["shape"]))
    path = os.path.join(base, block["path"])
    try:
        with np.load(path) as data:
            x = np.asarray(data["x"])
    except FileNotFoundError:
        problems.append(f"{where}path: no file {path!r}; paths are relative to the scene file")
    except (KeyError, ValueError, OSError) as e:
        problems.append(f"{where}path: cannot read positions 'x' from {path!r} ({e}); "
                        "give an .npz with x (n, 3) or (frames, n, 3), optional v and mass")
    else:
        if x.ndim not in (2, 3) or x.shape[-1] != 3:
            problems.append(f"{where}path: 'x' in {path!r} has shape {x.shape}; "
                            "need (n, 3) or (frames, n, 3)")
        elif x.ndim == 3 and not -x.shape[0] <= block["frame"] < x.shape[0]:
            problems.append(f"{where}frame: {block['frame']} is not a frame of {path!r}, "
                            f"which has {x.shape[0]} (valid: {-x.shape[0]}..{x.shape[0] - 1})")
        else:
            return x.shape[-2]
    return None


def loads(text, path="<scene>"):
    """Check a scene file's text; returns a :class:`SceneSpec`.

    Raises :class:`SceneFileError` listing every problem found.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneFileError(path, [f"not valid TOML: {e}"]) from None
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
    blocks = {}
    for name in ("particles", *_BLOCKS):
        raw = doc.get(name, [])
        if not isinstance(raw, list) or not all(isinstance(b, dict) for b in raw):
            problems.append(f"{name}: must be [[{name}]] blocks (an array of tables), "
                            f"write [[{name}]] instead of [{name}]")
            raw = []
        blocks[name] = []
        for i, table in enumerate(raw, start=1):
            where = f"{name}#{i}."
            if name == "particles":
                b = _particle_block(table, where, problems)
            else:
                b = _check_table(table, _BLOCKS[name], where, problems)
            if b is not None:
                blocks[name].append(b)
    for i, p in enumerate(blocks["planes"], start=1):
        if "normal" in p and not any(p["normal"]):
            problems.append(f"planes#{i}.normal: must not be [0, 0, 0]; "
                            "e.g. normal = [0.0, 0.0, 1.0]")
        if p.get("restitution", 0.0) > 1.0:
            problems.append(f"planes#{i}.restitution: must be in [0, 1], "
                            f"got {p['restitution']:g}; e.g. restitution = 0.5")
    base = os.path.dirname(os.path.abspath(path))
    n = 0
    for i, b in enumerate(blocks["particles"], start=1):
        where = f"particles#{i}."
        size = _block_size(b, base, where, problems)
        if size is None:
            continue
        if isinstance(b["pin"], list) and b["pin"] and max(b["pin"]) >= size:
            problems.append(f"{where}pin: particle {max(b['pin'])} is not in this block of "
                            f"{size} particles (valid: 0..{size - 1})")
        b["size"], b["first"] = size, n
        n += size
    for i, s in enumerate(blocks["springs"], start=1):
        bad = [ab for ab in s.get("pairs", []) if max(ab) >= n or ab[0] == ab[1]]
        if bad:
            problems.append(f"springs#{i}.pairs: pair {bad[0]} is not two different particles "
                            f"of the scene's {n} (valid: 0..{n - 1}, numbered across "
                            "[[particles]] blocks in file order)")
    if problems:
        raise SceneFileError(path, problems)
    return SceneSpec(path=str(path), scene=sections.get("scene", _defaults("scene")), run=run,
                     gravity=sections.get("gravity"), drag=sections.get("drag"),
                     particles=blocks["particles"], springs=blocks["springs"],
                     planes=blocks["planes"])


def _defaults(section):
    return {k: d for k, (_, d, _) in _SECTIONS[section].items()}


def load(path):
    """Read and check the scene file at ``path``; returns a :class:`SceneSpec`."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as e:
        raise SceneFileError(path, [f"cannot read the file: {e.strerror}"]) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneFileError(path, [f"not UTF-8 text ({e}); save it as UTF-8"]) from None
    return loads(text, path)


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
    spring pairs (for outputs and pictures).
    """
    from . import builders
    from .forces import Drag, Gravity, Springs
    from .planes import Plane
    from .scene import Scene

    dtype = np.dtype(spec.scene["dtype"])
    scene = Scene(dtype=dtype)
    base = os.path.dirname(os.path.abspath(spec.path))
    all_pairs, pins = [], []
    for b in spec.particles:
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
            x, structural, shear, corners = builders.cloth(b["shape"], b["spacing"], b["origin"])
            vel = np.tile(v, (x.shape[0], 1))
            sks = b["ks"] if b["shear_ks"] is None else b["shear_ks"]
            skd = b["kd"] if b["shear_kd"] is None else b["shear_kd"]
            springs = [(structural, b["ks"], b["kd"]), (shear, sks, skd)]
            local_pins = _cloth_pins(b["pin"], b["shape"], corners)
        else:
            with np.load(os.path.join(base, b["path"])) as data:
                x = np.asarray(data["x"], float)
                x = x[b["frame"]] if x.ndim == 3 else x
                vel = np.asarray(data["v"], float) if "v" in data else np.tile(v, (len(x), 1))
                vel = vel[b["frame"]] if vel.ndim == 3 else vel
                if "mass" in data:
                    mass = np.asarray(data["mass"], float)
        first = scene.add_particles(x, v=vel, mass=mass)
        first = first[0] if first.size else scene.n
        for pairs, ks, kd in springs:
            if len(pairs):
                scene.add(Springs(first + pairs, ks=ks, kd=kd))
                all_pairs.append(first + pairs)
        pins.extend(first + np.asarray(local_pins, dtype=np.int64))
    for s in spec.springs:
        pairs = np.asarray(s["pairs"], dtype=np.int64).reshape(-1, 2)
        if len(pairs):
            scene.add(Springs(pairs, ks=s["ks"], kd=s["kd"], rest=s["rest"]))
            all_pairs.append(pairs)
    if pins:
        scene.pin(np.asarray(pins, dtype=np.int64))
    if spec.gravity is not None:
        scene.add(Gravity(spec.gravity["g"]))
    if spec.drag is not None and spec.drag["k"] > 0:
        scene.add(Drag(k=spec.drag["k"]))
    for p in spec.planes:
        scene.add(Plane(point=p["point"], normal=p["normal"], restitution=p["restitution"],
                        friction=p["friction"]))
    pairs = np.concatenate(all_pairs) if all_pairs else np.zeros((0, 2), np.int64)
    return scene, pairs
