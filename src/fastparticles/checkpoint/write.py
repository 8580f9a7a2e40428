"""Writing a checkpoint: every array of the scene, atomically renamed into place."""

import contextlib
import os
import tempfile

import numpy as np

from ..scene import model_of, state_of
from .archive import FORMAT, VERSION

SUFFIX = ".npz"


def field_ref(fn):
    # A name to match the function against on load; never imported.
    mod, name = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not mod or not name:
        return ""
    return f"{mod}:{name}"


def _arrays(scene):
    m, st = model_of(scene), state_of(scene)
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
        "fields": np.array([field_ref(f.fn) for f in m.fields], dtype=str),
    }
    # The adaptive controller's next step size (NaN: none chosen yet).
    out["controller_h"] = np.float64(np.nan if st.h is None else st.h)
    out.update(_pair_arrays(m))
    hist = scene.plan().history().get("pairs")
    out["pair_x_at_sort"] = (hist["x_at_sort"][None] if hist is not None else
                             np.zeros((0, 3, st.xs.shape[1]), st.xs.dtype))
    return out


def _f8(values):
    return np.array(values, np.float64).reshape(-1)


def _skins(records):
    # NaN: no skin given (the stage picks its default).
    return _f8([np.nan if r.skin is None else r.skin for r in records])


def _pair_arrays(m):
    """The radii, the Box and the pair records (version 2): data only; a
    user's pair force is stored by ``module:qualname`` and its cutoff."""
    lj, contact, users = m.lennard_jones, m.contact, m.pair_forces
    return {
        "radius": m.radius,
        "box_lo": np.array([b.lo for b in m.box], np.float64).reshape(-1, 3),
        "box_hi": np.array([b.hi for b in m.box], np.float64).reshape(-1, 3),
        "box_periodic": np.array([b.periodic for b in m.box], bool).reshape(-1, 3),
        "lj_epsilon": _f8([r.epsilon for r in lj]), "lj_sigma": _f8([r.sigma for r in lj]),
        "lj_cutoff": _f8([r.cutoff for r in lj]),
        "lj_shift": np.array([r.shift for r in lj], bool).reshape(-1), "lj_skin": _skins(lj),
        "contact_stiffness": _f8([r.stiffness for r in contact]),
        "contact_damping": _f8([r.damping for r in contact]),
        "contact_friction": _f8([r.friction for r in contact]),
        "contact_skin": _skins(contact),
        "pair_forces": np.array([field_ref(r.fn) for r in users], dtype=str).reshape(-1),
        "pair_cutoff": _f8([r.cutoff for r in users]), "pair_skin": _skins(users),
    }


# -- saving --------------------------------------------------------------------

def _target(path):
    """The path ``save`` writes: ``.npz`` appended when there is no suffix."""
    try:
        path = os.fspath(path)
    except TypeError:
        raise TypeError(f"path: must be a str or os.PathLike, got {type(path).__name__}") from None
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    base = os.path.basename(path)
    if not base or base in (".", ".."):
        raise ValueError(f"path: {path!r} names a directory; give a file name ending in "
                         f"{SUFFIX}, e.g. {os.path.join(path, 'checkpoint.npz')!r}")
    suffix = os.path.splitext(base)[1]
    if not suffix:
        return path + SUFFIX  # as numpy.savez does, but said and returned
    if suffix.lower() != SUFFIX:
        raise ValueError(f"path: {path!r} ends in {suffix!r}; a checkpoint is always an "
                         f"{SUFFIX} archive, so the name must end in {SUFFIX} "
                         f"(e.g. {os.path.splitext(path)[0] + SUFFIX!r})")
    return path


def _write_error(exc, path):
    # The temporary file's name means nothing to the user: name their path.
    msg = f"cannot write checkpoint {path!r}: {exc.strerror or exc}"
    return OSError(exc.errno, msg) if exc.errno else OSError(msg)


def save(scene, path):
    """Write ``scene`` to ``path`` atomically; returns the path written (str).

    A name without a suffix gets ``.npz`` appended; any other suffix is a
    ``ValueError``.  The data go to a new temporary file in the same
    directory, are flushed to disk, and the file is renamed over ``path``:
    on any failure the temporary file is removed, an existing checkpoint at
    ``path`` is left as it was, and the ``OSError`` names ``path``.
    """
    path = _target(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        kind = FileNotFoundError if not os.path.exists(folder) else NotADirectoryError
        what = "does not exist" if kind is FileNotFoundError else "is not a directory"
        raise kind(f"cannot write checkpoint {path!r}: the directory {folder!r} {what}; "
                   "create it first")
    if os.path.lexists(path) and not (os.path.islink(path) or os.path.isfile(path)):
        raise ValueError(f"path: {path!r} exists and is not a regular file (a directory, "
                         "FIFO or device); refusing to replace it with a checkpoint")
    data = _arrays(scene)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)[:64]}-", suffix=".tmp",
                                   dir=folder)
    except OSError as exc:
        raise _write_error(exc, path) from exc
    replaced = False
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        replaced = True
    except OSError as exc:
        raise _write_error(exc, path) from exc
    finally:
        if not replaced:
            # Only the file mkstemp created for this call; nothing else.
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    _sync_dir(folder)
    return path


def _sync_dir(folder):
    # Makes the rename itself durable; not possible everywhere (best effort).
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
