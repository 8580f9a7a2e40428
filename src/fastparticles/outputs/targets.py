"""Formats, output paths and the checks before a run: what ``--out`` may
name, and what ``force`` may replace (only an output fastparticles wrote)."""

import json
import os
import re
import stat
import xml.etree.ElementTree as ET

import numpy as np


#: Format name -> file name suffix of its output (``vtk``: the ``.pvd`` index,
#: with a folder of frames beside it).
FORMATS = {"npz": ".npz", "hdf5": ".h5", "vtk": ".pvd"}
_BY_SUFFIX = {".npz": "npz", ".h5": "hdf5", ".hdf5": "hdf5", ".pvd": "vtk"}
_EXTRA = {"hdf5": ("h5py", "hdf5"), "vtk": ("meshio", "vtk")}


class MissingExtra(RuntimeError):
    """An optional library that a format or command needs is not installed."""


class OutputError(RuntimeError):
    """An output could not be written (disk full, I/O error); nothing is left
    under its final name.  The message names the path and the cause."""


class OutputRefused(OutputError):
    """An output cannot be started: it exists, its directory is missing or not
    writable, or another process is writing it.  Raised before the run."""


def need(module, extra, what):
    """Import ``module`` or raise :class:`MissingExtra` naming the extra to install."""
    try:
        return __import__(module)
    except ImportError:
        raise MissingExtra(f"{what} needs {module}, which is not installed; install it with "
                           f"pip install 'fastparticles[{extra}]'") from None


def format_for(path, fmt=None):
    """The format for an output ``path``: ``fmt`` if given, else from its suffix."""
    suffix = os.path.splitext(str(path))[1].lower()
    if fmt is not None:
        if fmt not in FORMATS:
            raise ValueError(f"format: must be one of {', '.join(FORMATS)}, got {fmt!r}")
        if fmt == "vtk" and suffix != ".pvd":
            raise ValueError(_pvd_hint(path))
        return fmt
    if suffix == ".vtk":
        raise ValueError(_pvd_hint(path))
    if suffix not in _BY_SUFFIX:
        raise ValueError(f"--out {path}: cannot tell the format from the suffix {suffix!r}; "
                         f"end the name with {', '.join(_BY_SUFFIX)} or pass --format")
    return _BY_SUFFIX[suffix]


def _pvd_hint(path):
    stem = os.path.splitext(str(path))[0]
    return (f"--out {path}: a VTK output is a ParaView collection: name its index "
            f"{stem}.pvd (the frames go to the folder {stem}{os.sep} beside it)")


def frames_dir(path):
    """The folder of frames of the VTK output ``path`` (``run.pvd`` -> ``run``)."""
    return os.path.splitext(str(path))[0]


def output_path(directory, stem, fmt):
    """Where batch puts a scene's output: ``DIR/<stem>.<suffix>``."""
    return os.path.join(directory, stem + FORMATS[fmt])


def _why(e):
    """The cause of an OSError (or an h5py error wrapping one), in words."""
    if isinstance(e, OSError) and e.strerror:
        return e.strerror
    text = str(e)
    m = re.search(r"errno = (\d+)", text)
    if m:
        return os.strerror(int(m.group(1)))
    return text.splitlines()[0] if text else type(e).__name__


def _vtk_names(stem):
    """What a vtk frames folder (or a vtk writer's partial) holds: frames, the
    .pvd index, meta.json."""
    frame = re.compile(re.escape(stem) + r"_\d{5,}\.vtu\Z")
    return lambda name: bool(frame.match(name)) or name in (stem + ".pvd", "meta.json")


def _foreign_files(path, stem):
    """Entries of the directory ``path`` that a vtk writer of ``stem`` would not
    write (empty when it looks like our output, or is empty)."""
    ours = _vtk_names(stem)
    return sorted(n for n in os.listdir(path)
                  if not ours(n) or not os.path.isfile(os.path.join(path, n))
                  or os.path.islink(os.path.join(path, n))
                  or (n == "meta.json" and not _our_meta(os.path.join(path, n))))


def check_target(path, fmt, force=False):
    """Refuse an output ``path`` that the run could not create, before the run.

    Raises :class:`OutputRefused` when the directory of ``path`` is missing or
    not a directory, when ``path`` exists (unless ``force``), and, even with
    ``force``, when ``path`` is not something a ``fmt`` writer writes: a
    directory where a file goes, or a frames folder holding other files than
    a vtk output's.  A vtk output is two paths, ``path`` (the ``.pvd`` index)
    and its frames folder (:func:`frames_dir`): both are checked.
    """
    path = str(path)
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        what = "is not a directory" if os.path.lexists(parent) else "does not exist"
        raise OutputRefused(f"--out {path}: the directory {parent} {what}; create it first")
    if fmt == "vtk":
        _check_vtk_target(path, force)
        return
    if not os.path.lexists(path):
        return
    if os.path.isdir(path):
        raise OutputRefused(f"--out {path}: is a directory; --out names the {fmt} file to "
                            f"write, e.g. {os.path.join(path, 'run' + FORMATS[fmt])}")
    if not force:
        raise OutputRefused(f"--out {path}: exists; pass --force to replace it, or choose "
                            "another --out")
    why = _not_ours(path, fmt)
    if why:
        raise OutputRefused(_refused_even_with_force(path, why))


def _refused_even_with_force(path, why):
    return (f"--out {path}: {why}; --force replaces only an output that fastparticles "
            "wrote: remove it yourself or choose another --out")


#: The members of an npz output: those it always has, and all it may have.
_NPZ_NEEDS, _NPZ_MAY = {"t", "x", "meta"}, {"t", "x", "v", "energy", "springs", "meta"}
#: The datasets of an HDF5 output (and its attribute ``meta``).
_H5_NEEDS, _H5_MAY = {"t", "x"}, {"t", "x", "v", "energy", "springs"}


def _json_object(text):
    try:
        return isinstance(json.loads(text), dict)
    except (TypeError, ValueError):
        return False


def _not_ours(path, fmt):
    """Why the existing ``path`` is not a ``fmt`` output that fastparticles
    wrote (a str), or None if it is one.  Only reads ``path``, and only a
    regular file: a link, device or FIFO is never opened.

    An npz output is a zip of ``.npy`` members, ``t``, ``x`` and ``meta`` (a
    JSON object) and no others than ``v``, ``energy``, ``springs``; an HDF5
    output has the datasets ``t`` and ``x``, no others than those, and the
    attribute ``meta`` (a JSON object); a vtk index is a VTK collection.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    what = {"npz": "an npz output", "hdf5": "an HDF5 output", "vtk": "a ParaView collection"}
    no = f"is not {what[fmt]} of fastparticles"
    try:
        if fmt == "npz":
            import zipfile
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
            members = {n[:-4] for n in names if n.endswith(".npy")}
            if len(members) != len(names) or not _NPZ_NEEDS <= members <= _NPZ_MAY:
                return no
            with np.load(path, allow_pickle=False) as d:
                return None if _json_object(str(d["meta"])) else no
        if fmt == "hdf5":
            h5py = need("h5py", "hdf5", "--format hdf5")
            with h5py.File(path, "r") as f:
                keys = set(f.keys())
                ok = (_H5_NEEDS <= keys <= _H5_MAY
                      and _json_object(f.attrs.get("meta", None)))
            return None if ok else no
        root = ET.parse(path).getroot()
        return None if (root.tag == "VTKFile" and root.get("type") == "Collection") else no
    except MissingExtra:
        raise
    except Exception:  # not a zip, not HDF5, not XML, unreadable: not ours
        return no


def _our_meta(path):
    """Whether ``path`` is the ``meta.json`` of a vtk output: a regular file
    holding a JSON object with the list ``frame_times`` (which every vtk
    writer writes)."""
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return False
        with open(path) as fh:
            meta = json.load(fh)
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and isinstance(meta.get("frame_times"), list)


def _check_vtk_target(path, force):
    frames = frames_dir(path)
    if os.path.isdir(path):
        raise OutputRefused(f"--out {path}: is a directory; --out names the .pvd index to "
                            f"write, e.g. {os.path.join(path, 'run.pvd')}")
    existing = [p for p in (path, frames) if os.path.lexists(p)]
    if path in existing and force:
        why = _not_ours(path, "vtk")
        if why:
            raise OutputRefused(_refused_even_with_force(path, why))
    if frames in existing:
        if os.path.islink(frames) or not os.path.isdir(frames):
            raise OutputRefused(f"--out {path}: its frames folder {frames} exists and is not a "
                                "directory; remove it yourself or choose another --out")
        foreign = _foreign_files(frames, os.path.basename(frames))
        if foreign:
            raise OutputRefused(f"--out {path}: its frames folder {frames} holds files that "
                                f"fastparticles did not write ({', '.join(foreign[:3])}"
                                f"{', ...' if len(foreign) > 3 else ''}); it is not replaced, "
                                "even with --force: choose another --out")
        if force and not os.path.isfile(os.path.join(frames, "meta.json")):
            raise OutputRefused(_refused_even_with_force(
                path, f"its frames folder {frames} holds no output of fastparticles "
                      "(no meta.json)"))
    if existing and not force:
        what = "" if existing[0] == path else f" (its frames folder {frames})"
        raise OutputRefused(f"--out {path}: exists{what}; pass --force to replace it, or "
                            "choose another --out")
