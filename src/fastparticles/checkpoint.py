"""Exact checkpoints: one ``.npz`` file with everything a scene is.

Arrays are stored raw, so ``Scene.load`` rebuilds the same model and the
same plan and a resumed run gives the same bits as an uninterrupted one.
Writes go to a temporary file in the target's directory that is renamed
over the target only when complete, so a crash never leaves a half-written
checkpoint under the final name.
"""

import importlib
import math
import os
import tempfile
import zipfile

import numpy as np

from .forces import Drag, ForceField, Gravity, Springs
from .planes import Plane

__all__ = ["save", "load", "FORMAT", "VERSION"]

FORMAT = "fastparticles-checkpoint"
VERSION = 1


def _field_ref(fn):
    mod, name = getattr(fn, "__module__", None), getattr(fn, "__qualname__", "")
    if not mod or mod == "__main__" or "<" in name:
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


def save(scene, path):
    """Write ``scene`` to ``path`` atomically; returns the path."""
    path = os.fspath(path)
    data = _arrays(scene)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _resolve_field(ref, given, i):
    if i in given:
        return given[i]
    if ref and ref in given:
        return given[ref]
    if not ref:
        raise ValueError(f"checkpoint: force field {i} was defined in __main__ or inline and "
                         "cannot be re-imported; pass it as Scene.load(path, fields={...}) "
                         "keyed by its 'module:qualname' or its index")
    mod, _, name = ref.partition(":")
    try:
        obj = importlib.import_module(mod)
        for part in name.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"checkpoint: force field {ref!r} cannot be imported ({exc}); "
                         "pass it as Scene.load(path, fields={...})") from None
    return obj


def load(cls, path, fields=None):
    """Read a checkpoint written by :func:`save` into a new ``cls`` scene."""
    path = os.fspath(path)
    given = dict(fields or {})
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable fastparticles checkpoint ({exc}); "
                         "it may be truncated or another kind of file") from None
    if data.get("format", np.array("")).item() != FORMAT:
        raise ValueError(f"{path}: not a fastparticles checkpoint (no '{FORMAT}' tag)")
    if int(data["version"]) > VERSION:
        raise ValueError(f"{path}: checkpoint version {int(data['version'])} is newer than "
                         f"this fastparticles reads ({VERSION}); upgrade fastparticles")
    try:
        # Rebuilt through the public API, so a crafted file is checked like
        # any other input (no unchecked index reaches a kernel); the state
        # arrays are then copied in bit for bit.
        scene = cls(dtype=str(data["dtype"]))
        scene.add_particles(np.asarray(data["xs"]).T, v=np.asarray(data["vs"]).T,
                            mass=data["mass"])
        for g in data["gravity"]:
            scene.add(Gravity(g))
        for k in data["drag"]:
            scene.add(Drag(float(k)))
        start = 0
        for size in data["spring_sizes"]:
            sl = slice(start, start + int(size))
            scene.add(Springs(data["spring_pairs"][sl], ks=data["spring_ks"][sl],
                              kd=data["spring_kd"][sl], rest=data["spring_rest"][sl]))
            start += int(size)
        for p, n, kr, mu in zip(data["plane_point"], data["plane_normal"],
                                data["plane_kr"], data["plane_mu"]):
            plane = Plane(point=p, normal=n, restitution=float(kr), friction=float(mu))
            if np.allclose(plane.normal, n, rtol=0, atol=1e-12):
                normal = np.array(n, np.float64)  # the stored unit normal, bit for bit
                normal.setflags(write=False)
                object.__setattr__(plane, "normal", normal)  # Plane is immutable once made
            scene.add(plane)
        for i, ref in enumerate(data["fields"]):
            scene.add(ForceField(_resolve_field(str(ref), given, i)))
        pinned = np.asarray(data["pinned"], bool)
        if pinned.shape != (scene.n,):
            raise ValueError(f"{path}: checkpoint 'pinned' has shape {pinned.shape}, "
                             f"expected ({scene.n},)")
        scene.pin(np.flatnonzero(pinned))
        st = scene._state
        st.xs[...] = data["xs"]
        st.vs[...] = data["vs"]
        scene.t = float(data["t"])
        h = float(data["controller_h"])
        st.h = None if math.isnan(h) else h
    except KeyError as exc:
        raise ValueError(f"{path}: checkpoint is missing {exc}; it may be truncated") from None
    scene._changed()
    return scene
