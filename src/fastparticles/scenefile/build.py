"""Build the :class:`~fastparticles.Scene` a checked spec describes.

Every value goes through the Scene API, so the API's own checks (values in
the scene's dtype included) decide; a refusal is reported under the key
that set the value: the API names its field (``Springs.ks: ...``) and the
block's table of keys maps it (``particles#1.shear_ks``).
"""

import contextlib

import numpy as np

from .kinds import KINDS
from .schema import SceneFileError


class _Refused(Exception):
    """An API refusal, already said as a scene-file problem."""


@contextlib.contextmanager
def _keys(block, keys, dtype):
    """Turn the API's ``ValueError``/``TypeError`` into a problem naming the
    key: ``keys`` maps an API field to ``key`` or ``(key, name shown)``."""
    try:
        yield
    except (ValueError, TypeError) as e:
        msg = str(e)
        api, _, rest = msg.partition(": ")
        key = keys.get(api)
        if key is None:
            raise _Refused(f"{block}: cannot build: {msg}") from None
        key, shown = key if isinstance(key, tuple) else (key, api)
        hint = ('; use smaller values or dtype = "float64"'
                if dtype != np.float64 and "float64" not in rest else "")
        raise _Refused(f"{block}.{key}: cannot build: {shown}: {rest}{hint}") from None


def _particles(scene, spec, dtype, all_pairs):
    from ..forces import Springs

    pins = []
    for i, b in enumerate(spec.particles, start=1):
        block = f"particles#{i}"
        with _keys(block, {k: k for k in b}, dtype):  # the builders' names are the keys
            parts = KINDS[b["kind"]].build(b, dtype)
        with _keys(block, {**parts.keys, "radius": "radius"}, dtype):
            first = scene.add_particles(parts.x, v=parts.v, mass=parts.mass,
                                        radius=b["radius"])
        first = first[0] if first.size else scene.n
        for pairs, ks, kd, keys in parts.springs:
            if len(pairs):
                with _keys(block, keys, dtype):
                    scene.add(Springs(first + pairs, ks=ks, kd=kd))
                all_pairs.append(first + pairs)
        local = parts.pins if parts.pins is not None else \
            b["pin"] if isinstance(b["pin"], list) else ()
        pins.extend(first + np.asarray(local, dtype=np.int64))
    if pins:
        with _keys("particles", {}, dtype):
            scene.pin(np.asarray(pins, dtype=np.int64))


def _others(scene, spec, dtype, all_pairs):
    from ..forces import Drag, Gravity, Springs
    from ..planes import Plane

    for i, s in enumerate(spec.springs, start=1):
        pairs = np.asarray(s["pairs"], dtype=np.int64).reshape(-1, 2)
        if len(pairs):
            with _keys(f"springs#{i}", {"Springs.pairs": "pairs", "Springs.ks": "ks",
                                        "Springs.kd": "kd", "Springs.rest": "rest"}, dtype):
                scene.add(Springs(pairs, ks=s["ks"], kd=s["kd"], rest=s["rest"]))
            all_pairs.append(pairs)
    if spec.gravity is not None:
        with _keys("gravity", {"Gravity.g": "g"}, dtype):
            scene.add(Gravity(spec.gravity["g"]))
    if spec.drag is not None and spec.drag["k"] > 0:
        with _keys("drag", {"Drag.k": "k"}, dtype):
            scene.add(Drag(k=spec.drag["k"]))
    for i, p in enumerate(spec.planes, start=1):
        keys = {f"Plane.{k}": k for k in ("point", "normal", "restitution", "friction")}
        with _keys(f"planes#{i}", keys, dtype):
            scene.add(Plane(point=p["point"], normal=p["normal"],
                            restitution=p["restitution"], friction=p["friction"]))


def _pairs(scene, spec, dtype):
    """The Box and the pair records ([box], [lennard_jones], [contact])."""
    from ..box import Box
    from ..forces import Contact, LennardJones

    if spec.box is not None:
        with _keys("box", {"Box.lo": "lo", "Box.hi": "hi", "Box.periodic": "periodic"}, dtype):
            scene.add(Box(spec.box["lo"], spec.box["hi"], periodic=tuple(spec.box["periodic"])))
    if spec.lennard_jones is not None:
        t = spec.lennard_jones
        keys = {f"LennardJones.{k}": k for k in ("epsilon", "sigma", "cutoff", "shift", "skin")}
        with _keys("lennard_jones", keys, dtype):
            scene.add(LennardJones(t["epsilon"], t["sigma"], t["cutoff"], shift=t["shift"],
                                   skin=t["skin"]))
    if spec.contact is not None:
        t = spec.contact
        keys = {f"Contact.{k}": k for k in ("stiffness", "damping", "friction", "skin")}
        with _keys("contact", keys, dtype):
            scene.add(Contact(t["stiffness"], t["damping"], t["friction"], skin=t["skin"]))


def build(spec):
    """Build the :class:`Scene` a spec describes.

    Returns ``(scene, springs)``: ``springs`` is an int64 (M, 2) array of all
    spring pairs (for outputs and pictures).  A value the Scene API refuses
    (one that does not fit the scene's dtype, say), or memory running out,
    is a :class:`SceneFileError` naming the key.
    """
    from ..scene import Scene

    dtype = np.dtype(spec.scene["dtype"])
    scene = Scene(dtype=dtype)
    all_pairs = []
    try:
        _particles(scene, spec, dtype, all_pairs)
        _pairs(scene, spec, dtype)
        _others(scene, spec, dtype, all_pairs)
    except _Refused as e:
        raise SceneFileError(spec.path, [str(e)]) from None
    except MemoryError:
        raise SceneFileError(spec.path, [f"particles: not enough memory to build the scene "
                                         f"({scene.n} particles so far); use fewer "
                                         "particles"]) from None
    pairs = np.concatenate(all_pairs) if all_pairs else np.zeros((0, 2), np.int64)
    return scene, pairs
