"""Rebuilding a scene from a checkpoint through the public API, then its state bit for bit."""

import contextlib
import math
import os
from collections.abc import Mapping

import numpy as np

from .. import _checks
from ..box import Box
from ..forces import Contact, Drag, ForceField, Gravity, LennardJones, PairForce, Springs
from ..planes import Plane
from ..scene import contents_changed, model_of, state_of
from .archive import read_members
from .write import field_ref

# The public API's names for what a checkpoint field holds: its own
# messages say which one failed, so the error can name the field.
_API_NAMES = {
    "x": "xs", "v": "vs", "mass": "mass", "t": "t", "Gravity.g": "gravity", "Drag.k": "drag",
    "Springs.pairs": "spring_pairs", "Springs.ks": "spring_ks", "Springs.kd": "spring_kd",
    "Springs.rest": "spring_rest", "Plane.point": "plane_point",
    "Plane.normal": "plane_normal", "Plane.restitution": "plane_kr",
    "Plane.friction": "plane_mu", "radius": "radius", "Box.lo": "box_lo", "Box.hi": "box_hi",
    "Box.periodic": "box_periodic", "LennardJones.epsilon": "lj_epsilon",
    "LennardJones.sigma": "lj_sigma", "LennardJones.cutoff": "lj_cutoff",
    "LennardJones.skin": "lj_skin", "Contact.stiffness": "contact_stiffness",
    "Contact.damping": "contact_damping", "Contact.friction": "contact_friction",
    "Contact.skin": "contact_skin", "PairForce.cutoff": "pair_cutoff",
    "PairForce.skin": "pair_skin", "PairForce.fn": "pair_forces",
}


@contextlib.contextmanager
def _field(path, name):
    """Any check the public API makes becomes a ValueError naming the file
    and the checkpoint field (``name`` unless the message names another)."""
    try:
        yield
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        name = _API_NAMES.get(msg.split(":", 1)[0], name)
        raise ValueError(f"{path}: checkpoint field {name!r}: {msg}") from None


#: The functions a checkpoint names but never holds, handed back by argument:
#: (argument of load, a short noun, the noun, the checkpoint member).
_FIELDS = ("fields", "field", "force field", "fields")
_PAIRS = ("pair_forces", "pair force", "pair force", "pair_forces")


def _given_fields(fields, kind=_FIELDS):
    """Normalise ``fields=`` (or ``pair_forces=``) to (by_key, allowed): a
    mapping from index or ``module:qualname`` to a function, and a list of
    functions matched by their own ``module:qualname``."""
    from numba.core.registry import CPUDispatcher

    arg, short = kind[0], kind[1]
    if fields is None:
        return {}, []
    if isinstance(fields, CPUDispatcher):
        fields = [fields]
    if isinstance(fields, Mapping):
        by_key = {}
        for key, fn in fields.items():
            if isinstance(key, (bool, np.bool_)) or not isinstance(key, (int, np.integer, str)):
                raise TypeError(f"{arg}: keys must be a {short}'s index (int) or its stored "
                                f"'module:qualname' (str), got {type(key).__name__}")
            if not isinstance(fn, CPUDispatcher):
                raise TypeError(f"{arg}[{key!r}]: must be a function decorated with "
                                f"@numba.njit, got {type(fn).__name__}")
            by_key[int(key) if not isinstance(key, str) else key] = fn
        return by_key, []
    if isinstance(fields, (str, bytes)):
        raise TypeError(f"{arg}: must be a dict {{index or 'module:qualname': function}} or a "
                        "list of @numba.njit functions, got a string")
    try:
        allowed = list(fields)
    except TypeError:
        raise TypeError(f"{arg}: must be a dict {{index or 'module:qualname': function}} or a "
                        f"list of @numba.njit functions, got {type(fields).__name__}") from None
    for i, fn in enumerate(allowed):
        if not isinstance(fn, CPUDispatcher):
            raise TypeError(f"{arg}[{i}]: must be a function decorated with @numba.njit, "
                            f"got {type(fn).__name__}")
    return {}, allowed


def _resolve_fields(path, refs, by_key, allowed, kind=_FIELDS):
    """The caller's function for each stored field (or pair force); never an import."""
    arg, _, noun, member = kind
    for key in by_key:
        if isinstance(key, str) and key not in refs:
            raise ValueError(f"{arg}: key {key!r} names no {noun} of {path} "
                             f"(it stores {refs})")
        if not isinstance(key, str) and not 0 <= key < len(refs):
            raise ValueError(f"{arg}: key {key} is not the index of a {noun} of {path} "
                             f"(it stores {len(refs)}: {refs})")
    out = []
    for i, ref in enumerate(refs):
        if i in by_key:
            out.append(by_key[i])
            continue
        if ref and ref in by_key:
            out.append(by_key[ref])
            continue
        match = {id(fn): fn for fn in allowed if ref and field_ref(fn) == ref}
        if len(match) == 1:
            out.append(next(iter(match.values())))
            continue
        if len(match) > 1:
            raise ValueError(f"{arg}: {len(match)} different functions passed are named "
                             f"{ref!r} ({noun} {i} of {path}); pass "
                             f"{arg}={{{i}: fn}} to say which")
        name = f" {ref!r}" if ref else ""
        raise ValueError(f"{path}: checkpoint field '{member}': {noun} {i}{name} was not "
                         "passed back; loading never imports code named in a file, so pass "
                         f"the function: Scene.load(path, {arg}={{{i}: fn}}) "
                         + (f"or {arg}={{{ref!r}: fn}} or {arg}=[fn]" if ref else ""))
    return out


def _skin(value):
    return None if math.isnan(value) else float(value)


def _add_pairs(scene, data, path, pair_fns):
    """The Box and the pair records, through the public API (their own
    checks; a refusal names the checkpoint field)."""
    for lo, hi, per in zip(data["box_lo"], data["box_hi"], data["box_periodic"]):
        with _field(path, "box_lo"):
            scene.add(Box(lo, hi, periodic=tuple(bool(p) for p in per)))
    for eps, sig, rc, shift, skin in zip(data["lj_epsilon"], data["lj_sigma"],
                                         data["lj_cutoff"], data["lj_shift"], data["lj_skin"]):
        with _field(path, "lj_epsilon"):
            scene.add(LennardJones(float(eps), float(sig), float(rc), shift=bool(shift),
                                   skin=_skin(skin)))
    for kn, gn, mu, skin in zip(data["contact_stiffness"], data["contact_damping"],
                                data["contact_friction"], data["contact_skin"]):
        with _field(path, "contact_stiffness"):
            scene.add(Contact(float(kn), float(gn), float(mu), skin=_skin(skin)))
    for fn, rc, skin in zip(pair_fns, data["pair_cutoff"], data["pair_skin"]):
        with _field(path, "pair_cutoff"):
            scene.add(PairForce(fn, float(rc), skin=_skin(skin)))


def load(cls, path, fields=None, pair_forces=None):
    """Read a checkpoint written by :func:`save` into a new ``cls`` scene.

    ``fields`` hands back the force fields' functions: a dict keyed by the
    field's index or its stored ``module:qualname``, or a list of functions
    matched by their ``module:qualname``; ``pair_forces`` hands back the
    functions of the user's pair forces (``PairForce``) the same way.
    Nothing named in the file is ever imported or called.  A malformed file is a ``ValueError`` that names
    the file and the field.
    """
    by_key, allowed = _given_fields(fields)
    pair_given = _given_fields(pair_forces, _PAIRS)
    path = os.fspath(path)
    data = read_members(path)
    refs = [str(r) for r in data["fields"]]
    fns = _resolve_fields(path, refs, by_key, allowed)
    pair_fns = _resolve_fields(path, [str(r) for r in data["pair_forces"]], *pair_given, _PAIRS)
    # Rebuilt through the public API, so the file is checked by the same
    # code as any other input (no unchecked index reaches a kernel); the
    # state arrays are then copied in bit for bit.
    scene = cls(dtype=str(data["dtype"]))
    with _field(path, "xs"):
        scene.add_particles(data["xs"].T, v=data["vs"].T, mass=data["mass"],
                            radius=data["radius"])
    for g in data["gravity"]:
        with _field(path, "gravity"):
            scene.add(Gravity(g))
    for k in data["drag"]:
        with _field(path, "drag"):
            scene.add(Drag(k))
    sizes, m = data["spring_sizes"].tolist(), len(data["spring_pairs"])
    if any(size < 0 for size in sizes) or sum(sizes) != m:
        raise ValueError(f"{path}: checkpoint field 'spring_sizes': must be >= 0 and sum to "
                         f"the {m} springs stored, got {sizes[:8]}"
                         + (" ..." if len(sizes) > 8 else ""))
    start = 0
    for size in sizes:
        sl = slice(start, start + size)
        with _field(path, "spring_pairs"):
            scene.add(Springs(data["spring_pairs"][sl], ks=data["spring_ks"][sl],
                              kd=data["spring_kd"][sl], rest=data["spring_rest"][sl]))
        start += size
    for p, n, kr, mu in zip(data["plane_point"], data["plane_normal"],
                            data["plane_kr"], data["plane_mu"]):
        with _field(path, "plane_point"):
            plane = Plane(point=p, normal=n, restitution=kr, friction=mu)
            if not np.allclose(plane.normal, n, rtol=0, atol=1e-12):
                raise ValueError(f"Plane.normal: {n.tolist()} is not a unit vector "
                                 "(Scene.save stores the normalised normal)")
            normal = np.array(n, np.float64)  # the stored unit normal, bit for bit
            normal.setflags(write=False)
            object.__setattr__(plane, "normal", normal)  # Plane is immutable once made
            scene.add(plane)
    for fn in fns:
        scene.add(ForceField(fn))
    _add_pairs(scene, data, path, pair_fns)
    scene.pin(np.flatnonzero(data["pinned"]))
    inv = model_of(scene).inv_mass
    if not np.array_equal(inv, data["inv_mass"]):
        i = int(np.argmax(inv != data["inv_mass"]))
        raise ValueError(f"{path}: checkpoint field 'inv_mass': item {i} is "
                         f"{data['inv_mass'][i]!r}, but 1/mass (0 where pinned) is {inv[i]!r}")
    with _field(path, "t"):
        t = _checks.scalar(data["t"][()], "t")
    h = float(data["controller_h"])
    if not math.isnan(h):  # NaN: no step size chosen yet
        with _field(path, "controller_h"):
            h = _checks.scalar(h, "controller_h", low=0.0, low_open=True)
    st = state_of(scene)
    st.xs[...] = data["xs"]
    st.vs[...] = data["vs"]
    st.t = t
    st.h = None if math.isnan(h) else h
    contents_changed(scene)
    _restore_pair_order(scene, data["pair_x_at_sort"], path)
    return scene


def _restore_pair_order(scene, sort_x, path):
    """Give the pair stage the positions of its last cell-order renewal
    (version 3), so the resumed run sums its pairs in the same order."""
    if sort_x.shape[0] > 1:
        raise ValueError(f"{path}: checkpoint field 'pair_x_at_sort' holds "
                         f"{sort_x.shape[0]} position sets; at most 1")
    if sort_x.shape[0] == 1:
        if "pairs" not in [s.name for s in scene.plan().forces]:
            raise ValueError(f"{path}: checkpoint field 'pair_x_at_sort' is given, but the "
                             "scene has no pair forces")
        try:
            scene.plan().restore_history({"pairs": {"x_at_sort": sort_x[0]}})
        except ValueError as exc:
            raise ValueError(f"{path}: checkpoint field 'pair_x_at_sort': {exc}") from None
