"""Reading an output back (:func:`load`); the frames a ``.pvd`` index names
must lie in its frames folder."""

import json
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .targets import format_for, frames_dir, need


@dataclass
class Result:
    """A run output read back: ``t`` (K,) [s], ``x`` (K, N, 3) [m], ``v`` or
    None, ``springs`` (M, 2), ``meta`` (dict), ``energy`` (K, 3) [J] or None,
    ``radius`` (N,) [m] or None (written when the scene's particles have radii)."""

    t: np.ndarray
    x: np.ndarray
    v: Optional[np.ndarray]
    springs: np.ndarray
    meta: dict
    energy: Optional[np.ndarray] = None
    radius: Optional[np.ndarray] = None


def _radius(r, n, path):
    """A stored radius array, checked: (N,) finite reals >= 0 (an output is
    read back by render and by users: a bad one is refused, not drawn)."""
    if r is None:
        return None
    r = np.asarray(r)
    if r.dtype.kind != "f" or r.shape != (n,) or not np.all(np.isfinite(r)) or np.any(r < 0):
        raise ValueError(f"{path}: 'radius' must be ({n},) finite reals >= 0, got "
                         f"{r.dtype} {r.shape}")
    return r


def load(path):
    """Read an output written by ``fastparticles run`` or :meth:`Trajectory.save`.

    ``path`` is a ``.npz`` or ``.h5`` file, a ``.pvd`` index (its frames in
    the folder beside it), or a directory holding one ``.pvd`` index and its
    frames (the VTK layout of earlier versions).
    """
    path = str(path)
    if os.path.isdir(path):
        pvd = [p for p in os.listdir(path) if p.endswith(".pvd")]
        if len(pvd) != 1:
            raise ValueError(f"{path}: expected one .pvd index in the directory, found "
                             f"{len(pvd)}")
        return _load_pvd(os.path.join(path, pvd[0]), os.path.join(path, "meta.json"), path)
    fmt = format_for(path)
    if fmt == "vtk":
        index = os.path.realpath(path)  # its frames are beside the index itself
        return _load_pvd(index, os.path.join(frames_dir(index), "meta.json"),
                         frames_dir(index))
    if fmt == "npz":
        with np.load(path) as d:
            x = d["x"]
            return Result(d["t"], x, d["v"] if "v" in d else None,
                          d["springs"] if "springs" in d else np.zeros((0, 2), np.int64),
                          json.loads(str(d["meta"])) if "meta" in d else {},
                          d["energy"] if "energy" in d else None,
                          _radius(d["radius"] if "radius" in d else None, x.shape[1], path))
    h5py = need("h5py", "hdf5", "reading an HDF5 output")
    with h5py.File(path, "r", swmr=True) as f:
        k = f["t"].shape[0]  # x may be one record ahead of t while a run writes
        return Result(f["t"][:k], f["x"][:k], f["v"][:k] if "v" in f else None,
                      f["springs"][()] if "springs" in f else np.zeros((0, 2), np.int64),
                      json.loads(f.attrs.get("meta", "{}")),
                      f["energy"][:k] if "energy" in f else None,
                      _radius(f["radius"][()] if "radius" in f else None, f["x"].shape[1],
                              path))


def _load_pvd(index, meta_file, folder):
    """Read the frames the ``.pvd`` ``index`` names; each must lie in
    ``folder`` once links are resolved (ValueError otherwise)."""
    meshio = need("meshio", "vtk", "reading a VTK output")
    base = os.path.dirname(os.path.abspath(index))
    folder = os.path.realpath(folder)
    sets = ET.parse(index).getroot().iter("DataSet")
    t, x, v, springs, radius = [], [], [], np.zeros((0, 2), np.int64), None
    for ds in sets:
        name = ds.get("file") or ""
        if os.path.isabs(name) or ".." in re.split(r"[/\\]", name):
            raise ValueError(f"{index}: the frame {name!r} is outside the output's folder")
        real = os.path.realpath(os.path.join(base, name))
        if os.path.commonpath([real, folder]) != folder:  # e.g. through a symbolic link
            raise ValueError(f"{index}: the frame {name!r} is outside the output's folder "
                             f"{folder} (it resolves to {real}); not read")
        mesh = meshio.read(real)
        t.append(float(ds.get("timestep")))
        x.append(mesh.points)
        if "velocity" in mesh.point_data:
            v.append(mesh.point_data["velocity"])
        if radius is None and "radius" in mesh.point_data:
            radius = _radius(mesh.point_data["radius"], len(mesh.points), index)
        for block in mesh.cells:
            if block.type == "line":
                springs = block.data.astype(np.int64)
    meta = {}
    if os.path.exists(meta_file):
        with open(meta_file) as fh:
            meta = json.load(fh)
    exact = meta.pop("frame_times", None)
    if exact is not None and len(exact) == len(t) and np.allclose(exact, t, rtol=1e-14,
                                                                  atol=0):
        t = exact  # the index's times are rounded to 15 digits
    energy = meta.pop("frame_energy", None)
    energy = np.array(energy, np.float64).reshape(-1, 3) if energy is not None else None
    return Result(np.array(t, np.float64), np.array(x), np.array(v) if v else None, springs,
                  meta, energy, radius)
