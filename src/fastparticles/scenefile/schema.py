"""The scene file's schema: sections, blocks, keys, and the checks each key runs.

Every value check is one of :mod:`fastparticles._checks` (the vocabulary the
Scene API uses), called with the key path as the field name
(``particles#2.count``), so a problem reads ``particles#2.count: must be >=
0, got -1`` and the schema adds the fix: ``; e.g. count = 1000``.
"""

import os
from dataclasses import dataclass, field

from .. import _checks
from .. import methods as _methods


class SceneFileError(ValueError):
    """A scene file is not valid.

    ``problems`` holds one line per problem; ``str`` shows them all, each
    prefixed with the file's name.
    """

    def __init__(self, path, problems):
        self.path = str(path)
        self.problems = list(problems)
        super().__init__("\n".join(f"{self.path}: {p}" for p in self.problems))


# -- value checks: check(value, key path) -> clean value, or TypeError/ValueError --
def real(low=None, low_open=False, high=None):
    """A finite number within bounds (a Python float)."""
    return lambda v, name: _checks.scalar(v, name, low, low_open, high)


def integer(low=0):
    """An integer >= ``low`` (TOML has no other integers)."""
    return lambda v, name: _checks.count(v, name, low)


def integers(low, length, what):
    return lambda v, name: _checks.sequence(v, name, integer(low), length, what)


def _normal(v, name):
    return _checks.direction(_checks.numbers3(v, name), name).tolist()


def _pair_list(v, name):
    pair = integers(0, 2, "particle numbers")
    return _checks.sequence(v, name, pair, what="[a, b] pairs of particle numbers")


_PIN_WORDS = ("none", "corners", "two_corners")


def _pin(v, name):
    if isinstance(v, str):
        return _checks.choice(v, name, _PIN_WORDS)
    if isinstance(v, list):
        return _checks.sequence(v, name, integer(0),
                                what="particle numbers (0-based, within the block)")
    raise TypeError(f'{name}: must be "none", "corners", "two_corners" or a list of particle '
                    f"numbers within the block, got {_checks.show(v)}")


def _method(v, name):
    from ..methods import names  # the registry decides, not this file
    return _checks.choice(v, name, names())


def _dtype(v, name):
    return _checks.choice(v, name, ("float64", "float32"))


vec3 = _checks.numbers3
text = _checks.text


def _periodic(v, name):
    return list(_checks.periodic_flags(v, name))

# -- the schema: key -> (check, default, example); REQUIRED has no default ---
REQUIRED = object()

SECTIONS = {
    "scene": {
        "dtype": (_dtype, "float64", '"float64"'),
        "description": (text, "", '"what this scene shows"'),
    },
    "run": {
        "method": (_method, _methods.DEFAULT, '"symplectic_euler"'),
        "dt": (real(0.0, True), 1e-3, "1e-3"),
        "t_end": (real(0.0), None, "2.0"),
        "steps": (integer(0), None, "2000"),
        "record_every": (integer(1), None, "10"),
        "record_v": (_checks.flag, False, "true"),
        # The bounds Scene.run puts on them (rtol in (0, 1], atol >= 0).
        "rtol": (real(0.0, True, 1.0), None, "1e-6"),
        "atol": (real(0.0), None, "1e-9"),
    },
    "gravity": {"g": (vec3, REQUIRED, "[0.0, 0.0, -9.81]")},
    "drag": {"k": (real(0.0), REQUIRED, "0.1")},
    # Particle interactions (fastparticles.Box, LennardJones, Contact); the
    # defaults are the records' own.  A skin left out is the stage's default.
    "box": {
        "lo": (vec3, REQUIRED, "[0.0, 0.0, 0.0]"),
        "hi": (vec3, REQUIRED, "[10.0, 10.0, 10.0]"),
        "periodic": (_periodic, [True, True, True], "[true, true, false]"),
    },
    "lennard_jones": {
        "epsilon": (real(0.0, True), 1.0, "1.0"),
        "sigma": (real(0.0, True), 1.0, "1.0"),
        "cutoff": (real(0.0, True), 2.5, "2.5"),
        "shift": (_checks.flag, False, "true"),
        "skin": (real(0.0), None, "0.3"),
    },
    "contact": {
        "stiffness": (real(0.0, True), REQUIRED, "1e4"),
        "damping": (real(0.0), 0.0, "5.0"),
        "friction": (real(0.0), 0.0, "0.5"),
        "skin": (real(0.0), None, "0.01"),
    },
}

#: Keys of every [[particles]] block; each kind adds its own (kinds.py).
COMMON = {
    "kind": (text, REQUIRED, '"box"'),
    "mass": (real(0.0, True), 1.0, "1.0"),
    "velocity": (vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, -1.0]"),
    "pin": (_pin, "none", "[0, 5]"),
    "radius": (real(0.0), 0.0, "0.05"),
}

BLOCKS = {
    "springs": {
        "pairs": (_pair_list, REQUIRED, "[[0, 1], [1, 2]]"),
        "ks": (real(0.0), 500.0, "500.0"),
        "kd": (real(0.0), 0.5, "0.5"),
        "rest": (real(0.0), None, "0.1"),
    },
    "planes": {
        "point": (vec3, [0.0, 0.0, 0.0], "[0.0, 0.0, 0.0]"),
        "normal": (_normal, REQUIRED, "[0.0, 0.0, 1.0]"),
        "restitution": (real(0.0, high=1.0), 0.5, "0.5"),
        "friction": (real(0.0), 0.0, "0.2"),
    },
}
TOP = [*SECTIONS, "particles", *BLOCKS]


def check_table(table, schema, where, problems):
    """The checked values of ``table`` (defaults filled in); a key whose value
    failed its check is absent (its problem is in ``problems``)."""
    out = {}
    for key in table:
        if key not in schema:
            problems.append(f"{where}{key}: unknown key{_checks.near(key, schema)}; "
                            f"valid keys here: {', '.join(schema)}")
    for key, (check, default, example) in schema.items():
        if key not in table:
            if default is REQUIRED:
                problems.append(f"{where}{key}: missing; add e.g. {key} = {example}")
            else:
                out[key] = default
            continue
        try:
            out[key] = check(table[key], f"{where}{key}")
        except (TypeError, ValueError) as e:
            problems.append(f"{e}; e.g. {key} = {example}")
    return out


def defaults(section):
    return {k: d for k, (_, d, _) in SECTIONS[section].items()}


# -- [run] --------------------------------------------------------------------------
#: Most steps a whole run may take: the Scene API's cap on one call
#: (``fastparticles.methods.MAX_STEPS``), here for the whole run (the
#: runner calls ``Scene.run`` once per record interval, so each call alone
#: would pass).  A dt far too small for t_end is refused before anything runs.
MAX_STEPS = _methods.MAX_STEPS

_CAP = "fastparticles.methods.MAX_STEPS"


def _too_many_steps(steps, t_end, dt):
    return (f"t_end / dt = {t_end:g} s / {dt:g} s = {steps:.6g} steps, more than the "
            f"{_methods.MAX_STEPS} a run may take ({_CAP}); use a larger dt or a "
            "smaller t_end")


@dataclass
class RunSettings:
    """How to run a scene: [run] of the file, after command-line overrides."""

    method: str = _methods.DEFAULT
    dt: float = 1e-3
    t_end: float | None = None
    steps: int | None = None
    record_every: int | None = None
    record_v: bool = False
    rtol: float | None = None
    atol: float | None = None

    def n_steps(self):
        """Fixed steps of ``dt`` from t = 0: ``steps``, or ``round(t_end / dt)``.

        Raises ``ValueError`` when that is more than the whole run may take
        (``fastparticles.methods.MAX_STEPS``, the cap the Scene API puts
        on one call) or not finite.  The message starts with the key to
        change (``steps:`` or ``t_end / dt``).
        """
        cap = _methods.MAX_STEPS
        if self.steps is not None:
            if self.steps > cap:
                raise ValueError(f"steps: {self.steps} is more than the {cap} steps a run may "
                                 f"take ({_CAP}); use fewer steps")
            return self.steps
        t_end = 1.0 if self.t_end is None else self.t_end
        steps = t_end / self.dt
        if not steps <= cap + 0.5:  # what rounds to at most the cap (NaN and inf refused)
            raise ValueError(_too_many_steps(steps, t_end, self.dt))
        return int(round(steps))

    def every(self):
        """Steps between recorded frames (default: about 100 frames)."""
        return self.record_every or max(1, round(self.n_steps() / 100))


def run_settings(doc, checked, problems):
    """The [run] table as :class:`RunSettings`; t_end/steps problems reported."""
    run = RunSettings(**checked)
    raw = doc.get("run")
    if isinstance(raw, dict) and "t_end" in raw and "steps" in raw:
        problems.append("run.steps: give either t_end or steps, not both; delete one")
    else:
        try:
            run.n_steps()
        except ValueError as e:
            problems.append(f"run.{e}" if run.steps is not None else f"run.dt/run.t_end: {e}")
    return run


@dataclass
class SceneSpec:
    """A checked scene file: plain values, defaults filled in.

    Each particle block also has ``size`` and ``first`` (its particle count
    and the number of its first particle); a ``kind = "file"`` block has
    ``arrays``, the float64 ``x`` (n, 3), ``v`` (n, 3) or None and ``mass``
    (n,) or None read from its file (their values are checked when built).
    ``box``, ``lennard_jones`` and ``contact`` are the checked [box],
    [lennard_jones] and [contact] tables, or None when absent.
    """

    path: str
    scene: dict
    run: RunSettings
    gravity: dict | None = None
    drag: dict | None = None
    box: dict | None = None
    lennard_jones: dict | None = None
    contact: dict | None = None
    particles: list = field(default_factory=list)
    springs: list = field(default_factory=list)
    planes: list = field(default_factory=list)

    @property
    def stem(self):
        return os.path.splitext(os.path.basename(self.path))[0]
