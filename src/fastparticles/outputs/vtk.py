"""The ``vtk`` writer (meshio): a ParaView time series.

A VTK output follows ParaView's convention for a time series: ``--out
run.pvd`` writes the index file ``run.pvd`` and, beside it, the folder
``run/`` of frames ``run_00000.vtu``, ... (referenced from the index by the
relative path ``run/run_00000.vtu``) plus ``meta.json``.  Both are the
output: refused, replaced (with ``force``) and published together, the
frames folder first and the index last, so an index under the final name
always has its frames.  Each frame has the point data ``id`` (int64),
``mass`` [kg] and ``radius`` [m] when given, and ``velocity`` [m/s] when
recorded.  The index gives each time with 15 significant digits (``0.12``,
not ``0.12000000000000001``); ``meta.json`` keeps the exact float64 times
(``frame_times``) and energies (``frame_energy``), which :func:`load` uses.
"""

import json
import os
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

from .base import _Writer
from .targets import OutputRefused, _our_meta, _vtk_names, check_target, frames_dir, need


class _Vtk(_Writer):
    fmt = "vtk"
    #: The partial is a directory: the frames, then meta.json and the index.
    is_dir = True

    def _open(self):
        self.meshio = need("meshio", "vtk", "--format vtk")
        self.stem = os.path.basename(frames_dir(self.path))
        self.times, self.energies = [], []
        self.cells = [("vertex", np.arange(self.n, dtype=np.int64).reshape(-1, 1))]
        if len(self.springs):
            self.cells.append(("line", self.springs))
        self.point_data = {"id": np.arange(self.n, dtype=np.int64)}
        if self.mass is not None:
            self.point_data["mass"] = self.mass
        if self.radius is not None:
            self.point_data["radius"] = self.radius

    def _write(self, t, x, v=None, energy=None):
        name = f"{self.stem}_{self.frames:05d}.vtu"
        data = dict(self.point_data)
        if self.record_v:
            data["velocity"] = np.asarray(v)
        mesh = self.meshio.Mesh(np.asarray(x), self.cells if self.n else [], point_data=data)
        self.meshio.write(os.path.join(self.tmp, name), mesh, file_format="vtu")
        self.times.append((float(t), name))
        if self.record_energy:
            self.energies.append([float(e) for e in energy])

    def _finish(self):
        # ParaView's time-series index; meshio writes frames but not this.  The
        # index is written into the partial and moved beside the frames folder
        # when published, so its paths are relative to that place.  A time is
        # written with 15 significant digits: 0.1 + 0.02 shows as 0.12.
        root = ET.Element("VTKFile", type="Collection", version="0.1")
        coll = ET.SubElement(root, "Collection")
        for t, name in self.times:
            ET.SubElement(coll, "DataSet", timestep=format(t, ".15g"), part="0",
                          file=f"{self.stem}/{name}")
        ET.ElementTree(root).write(os.path.join(self.tmp, self.stem + ".pvd"),
                                   xml_declaration=True, encoding="utf-8")
        # The exact float64 times (and energies) for load: the .vtu files
        # meshio writes hold no field data.
        meta = json.loads(self.meta)
        meta["frame_times"] = [t for t, _ in self.times]
        if self.record_energy:
            meta["frame_energy"] = self.energies
        with open(os.path.join(self.tmp, "meta.json"), "w") as fh:
            json.dump(meta, fh)

    def _unpublish(self, frames):
        """Move the frames folder just published back into the partial."""
        try:
            os.rename(frames, self.tmp)
        except OSError:
            self.tmp = frames  # the message then names where the frames are

    def _publish(self):
        frames = frames_dir(self.path)
        index = os.path.join(frames, self.stem + ".pvd")
        if not self.force:
            if os.path.lexists(self.path) or os.path.lexists(frames):
                self._appeared()
            # The frames folder first, the index last: an index under its
            # final name always has its frames.  rename(2) would replace an
            # empty directory that appeared since this check; it never
            # replaces a non-empty one, nor a file.
            try:
                os.rename(self.tmp, frames)
            except OSError:
                if os.path.lexists(frames):
                    self._appeared()
                raise
            try:
                os.link(index, self.path)  # fails if the name exists
            except FileExistsError:
                self._unpublish(frames)
                self._appeared()
            except OSError:
                if os.path.lexists(self.path):
                    self._unpublish(frames)
                    self._appeared()
                os.rename(index, self.path)
            else:
                os.remove(index)
            self.tmp = None
            return
        try:
            check_target(self.path, "vtk", force=True)  # still only our files?
        except OutputRefused:
            self._appeared()
        # A directory cannot be renamed over a full one: move the old frames
        # into a fresh directory of ours, move the new ones in, then delete the
        # old one's files by name (only those a vtk writer writes).
        parent = os.path.dirname(os.path.abspath(self.path))
        old_home = None
        if os.path.lexists(frames):
            old_home = tempfile.mkdtemp(prefix=f"{os.path.basename(self.path)}.old-"
                                               f"{os.getpid()}-", dir=parent)
            os.rename(frames, os.path.join(old_home, "old"))
        try:
            os.rename(self.tmp, frames)
        except OSError:
            if old_home is not None:  # put the old frames back where they were
                try:
                    os.rename(os.path.join(old_home, "old"), frames)
                    os.rmdir(old_home)
                except OSError:
                    pass
            raise
        try:
            os.replace(index, self.path)
        except OSError:
            self._unpublish(frames)
            raise
        self.tmp = None
        if old_home is not None:
            old = os.path.join(old_home, "old")
            ours = _vtk_names(self.stem)
            for name in os.listdir(old):
                p = os.path.join(old, name)
                if (ours(name) and os.path.isfile(p) and not os.path.islink(p)
                        and (name != "meta.json" or _our_meta(p))):
                    os.remove(p)
            try:
                os.rmdir(old)
                os.rmdir(old_home)
            except OSError:  # something else put a file there meanwhile: leave it
                pass
