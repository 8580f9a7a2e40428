"""Run outputs: ``npz``, ``hdf5`` (h5py) and ``vtk`` (meshio), written atomically.

Every writer builds its output under ``PATH.partial`` and renames it to
``PATH`` only when the run has finished, so a failed or interrupted run leaves
nothing under the final name.  An HDF5 output is appended and flushed at
every record (in SWMR mode), so ``PATH.partial`` of a run in progress can be
read, up to its last record, with ``h5py.File(p, "r", swmr=True)``.

Every output holds ``t`` (K,) [s] and ``x`` (K, N, 3) [m], ``v`` (K, N, 3)
[m/s] when asked for, ``springs`` (M, 2) (particle pairs, for pictures) and
``meta`` (a JSON text: scene file, method, dt, steps).
"""

import json
import os
import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = ["FORMATS", "MissingExtra", "Result", "format_for", "output_path", "partial_path",
           "open_writer", "load"]

#: Format name -> file name suffix of its output (``vtk`` is a directory).
FORMATS = {"npz": ".npz", "hdf5": ".h5", "vtk": ".vtk"}
_BY_SUFFIX = {".npz": "npz", ".h5": "hdf5", ".hdf5": "hdf5", ".vtk": "vtk"}
_EXTRA = {"hdf5": ("h5py", "hdf5"), "vtk": ("meshio", "vtk")}


class MissingExtra(RuntimeError):
    """An optional library that a format or command needs is not installed."""


def need(module, extra, what):
    """Import ``module`` or raise :class:`MissingExtra` naming the extra to install."""
    try:
        return __import__(module)
    except ImportError:
        raise MissingExtra(f"{what} needs {module}, which is not installed; install it with "
                           f"pip install 'fastparticles[{extra}]'") from None


def format_for(path, fmt=None):
    """The format for an output ``path``: ``fmt`` if given, else from its suffix."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise ValueError(f"format: must be one of {', '.join(FORMATS)}, got {fmt!r}")
        return fmt
    suffix = os.path.splitext(str(path))[1].lower()
    if suffix not in _BY_SUFFIX:
        raise ValueError(f"--out {path}: cannot tell the format from the suffix {suffix!r}; "
                         f"end the name with {', '.join(_BY_SUFFIX)} or pass --format")
    return _BY_SUFFIX[suffix]


def output_path(directory, stem, fmt):
    """Where batch puts a scene's output: ``DIR/<stem>.<suffix>``."""
    return os.path.join(directory, stem + FORMATS[fmt])


def partial_path(path):
    """The name an output is built under until it is complete."""
    return str(path) + ".partial"


def _remove(path):
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path)
    elif os.path.lexists(path):
        os.remove(path)


class _Writer:
    def __init__(self, path, n, dtype, record_v, springs, meta):
        self.path, self.tmp = str(path), partial_path(path)
        self.n, self.dtype, self.record_v = n, np.dtype(dtype), record_v
        self.springs = np.asarray(springs, np.int64).reshape(-1, 2)
        self.meta = json.dumps(meta or {})
        self.frames = 0
        _remove(self.tmp)  # a leftover of a run that was killed

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self.commit()
        else:
            self.abort()
        return False

    def abort(self):
        self._close()
        _remove(self.tmp)

    def commit(self):
        self._close()
        os.replace(self.tmp, self.path)

    def _close(self):
        pass


class _Npz(_Writer):
    def __init__(self, *args):
        super().__init__(*args)
        self.t, self.x, self.v = [], [], []

    def write(self, t, x, v=None):
        self.t.append(float(t))
        self.x.append(np.array(x, self.dtype))
        if self.record_v:
            self.v.append(np.array(v, self.dtype))
        self.frames += 1

    def commit(self):
        arrays = dict(t=np.array(self.t, np.float64),
                      x=np.array(self.x, self.dtype).reshape(-1, self.n, 3),
                      springs=self.springs, meta=np.array(self.meta))
        if self.record_v:
            arrays["v"] = np.array(self.v, self.dtype).reshape(-1, self.n, 3)
        with open(self.tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        super().commit()


class _Hdf5(_Writer):
    def __init__(self, *args):
        super().__init__(*args)
        h5py = need("h5py", "hdf5", "--format hdf5")
        self.file = f = h5py.File(self.tmp, "w", libver="latest")
        # One frame per chunk (split when a frame is over ~1 MiB), so appending
        # a record writes whole chunks and a reader never sees a torn frame.
        rows = max(1, min(self.n, (1 << 20) // (3 * self.dtype.itemsize)))
        self.sets = {"t": f.create_dataset("t", (0,), np.float64, maxshape=(None,),
                                           chunks=(1024,))}
        for name in ("x", "v") if self.record_v else ("x",):
            self.sets[name] = f.create_dataset(name, (0, self.n, 3), self.dtype,
                                               maxshape=(None, self.n, 3),
                                               chunks=(1, rows, 3) if self.n else None)
        f.create_dataset("springs", data=self.springs)
        f.attrs["meta"] = self.meta
        f.swmr_mode = True

    def write(self, t, x, v=None):
        k = self.frames
        for name, value in (("x", x), ("v", v), ("t", t)):  # t last: it counts the records
            if name in self.sets:
                ds = self.sets[name]
                ds.resize(k + 1, axis=0)
                ds[k] = value
        self.frames += 1
        self.file.flush()

    def _close(self):
        if self.file is not None:
            self.file.close()
            self.file = None


class _Vtk(_Writer):
    def __init__(self, *args):
        super().__init__(*args)
        self.meshio = need("meshio", "vtk", "--format vtk")
        os.makedirs(self.tmp)
        self.stem = os.path.splitext(os.path.basename(self.path))[0]
        self.times = []
        self.cells = [("vertex", np.arange(self.n, dtype=np.int64).reshape(-1, 1))]
        if len(self.springs):
            self.cells.append(("line", self.springs))

    def write(self, t, x, v=None):
        name = f"{self.stem}_{self.frames:05d}.vtu"
        data = {"velocity": np.asarray(v)} if self.record_v else {}
        mesh = self.meshio.Mesh(np.asarray(x), self.cells if self.n else [], point_data=data)
        self.meshio.write(os.path.join(self.tmp, name), mesh, file_format="vtu")
        self.times.append((float(t), name))
        self.frames += 1

    def commit(self):
        # ParaView's time-series index; meshio writes frames but not this.
        root = ET.Element("VTKFile", type="Collection", version="0.1")
        coll = ET.SubElement(root, "Collection")
        for t, name in self.times:
            ET.SubElement(coll, "DataSet", timestep=repr(t), part="0", file=name)
        ET.ElementTree(root).write(os.path.join(self.tmp, self.stem + ".pvd"),
                                   xml_declaration=True, encoding="utf-8")
        with open(os.path.join(self.tmp, "meta.json"), "w") as fh:
            fh.write(self.meta)
        if os.path.isdir(self.path):  # a directory cannot be renamed over a full one
            old = self.path + ".old"
            _remove(old)
            os.replace(self.path, old)
            os.replace(self.tmp, self.path)
            _remove(old)
        else:
            super().commit()


_WRITERS = {"npz": _Npz, "hdf5": _Hdf5, "vtk": _Vtk}


def open_writer(fmt, path, n, dtype, record_v=False, springs=(), meta=None):
    """A writer for ``n`` particles: ``write(t, x, v)`` per frame; use it as a
    context manager (commits on success, removes the partial output on error)."""
    return _WRITERS[fmt](path, n, dtype, record_v, springs, meta)


@dataclass
class Result:
    """A run output read back: ``t`` (K,), ``x`` (K, N, 3), ``v`` or None,
    ``springs`` (M, 2), ``meta`` (dict)."""

    t: np.ndarray
    x: np.ndarray
    v: Optional[np.ndarray]
    springs: np.ndarray
    meta: dict


def load(path):
    """Read an output written by ``fastparticles run`` (any format)."""
    path = str(path)
    if os.path.isdir(path):
        return _load_vtk(path)
    fmt = format_for(path)
    if fmt == "npz":
        with np.load(path) as d:
            return Result(d["t"], d["x"], d["v"] if "v" in d else None,
                          d["springs"] if "springs" in d else np.zeros((0, 2), np.int64),
                          json.loads(str(d["meta"])) if "meta" in d else {})
    h5py = need("h5py", "hdf5", "reading an HDF5 output")
    with h5py.File(path, "r", swmr=True) as f:
        k = f["t"].shape[0]  # x may be one record ahead of t while a run writes
        return Result(f["t"][:k], f["x"][:k], f["v"][:k] if "v" in f else None,
                      f["springs"][()] if "springs" in f else np.zeros((0, 2), np.int64),
                      json.loads(f.attrs.get("meta", "{}")))


def _load_vtk(path):
    meshio = need("meshio", "vtk", "reading a VTK output")
    pvd = [p for p in os.listdir(path) if p.endswith(".pvd")]
    if len(pvd) != 1:
        raise ValueError(f"{path}: expected one .pvd index in the directory, found {len(pvd)}")
    sets = ET.parse(os.path.join(path, pvd[0])).getroot().iter("DataSet")
    t, x, v, springs = [], [], [], np.zeros((0, 2), np.int64)
    for ds in sets:
        mesh = meshio.read(os.path.join(path, ds.get("file")))
        t.append(float(ds.get("timestep")))
        x.append(mesh.points)
        if "velocity" in mesh.point_data:
            v.append(mesh.point_data["velocity"])
        for block in mesh.cells:
            if block.type == "line":
                springs = block.data.astype(np.int64)
    meta_file = os.path.join(path, "meta.json")
    meta = {}
    if os.path.exists(meta_file):
        with open(meta_file) as fh:
            meta = json.load(fh)
    return Result(np.array(t), np.array(x), np.array(v) if v else None, springs, meta)
