"""Scene: owns the arrays, checks every input, builds the plan, calls it.

It holds no physics: forces live in ``forces`` and the kernels, methods in
``methods``.  A method name is resolved here, once per call
(``methods.get``), and the method object is passed down.
Every public method checks all of its input before changing anything, so an
error leaves the scene as it was.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import numpy.typing as npt

from . import _checks, methods
from .box import Box
from .forces import RECORDS
from .forces.pairs import check_domain
from .kernels import energy as ke
from .model import Model
from .methods import ParticleSystem
from .plan import Plan
from .planes import Plane
from .state import State
from .scene_io import Checkpoints
from .stepping import Stepping, exclusive
from .trajectory import Energy

if TYPE_CHECKING:
    from .forces import Contact, Drag, ForceField, Gravity, LennardJones, PairForce, Springs

    #: A force or plane record, as ``add`` and ``remove`` take and return it.
    Item = TypeVar("Item", Gravity, Drag, Springs, ForceField, Plane, LennardJones, Contact,
                   PairForce, Box)

__all__ = ["Scene"]


def _read_only(a):
    """A view of ``a`` that cannot be made writeable again: its base is a
    read-only buffer (``setflags(write=True)`` on a plain read-only view of a
    writeable array succeeds)."""
    if a.size == 0:
        out = a.copy()
        out.setflags(write=False)
        return out
    return np.frombuffer(memoryview(a).toreadonly(), a.dtype).reshape(a.shape)


#: What ``add`` accepts: every force kind's record, and planes.
_ADDABLE = RECORDS + (Plane, Box)


class Scene(Stepping, Checkpoints):
    """A particle system: point masses, the forces on them, collision planes.

    Parameters
    ----------
    dtype : {numpy.float64, numpy.float32}
        Floating type of every state array and of the kernels' arithmetic.

    Notes
    -----
    ``x``, ``v`` and ``f`` are (N, 3) views of structure-of-arrays storage
    (3, N): writing into them changes the scene.  They are views of the
    current arrays: ``add_particles`` reallocates, so fetch them again after
    it.
    """

    def __init__(self, dtype: npt.DTypeLike = np.float64) -> None:
        self._dtype = _checks.dtype_choice(dtype)
        self._model = Model(self._dtype)
        self._state = State(self._dtype)
        self._plan: Plan | None = None
        self._stable: dict[str, float] = {}
        self._init_busy()

    # -- building ------------------------------------------------------------
    @exclusive
    def add_particles(self, x: npt.ArrayLike, v: npt.ArrayLike | None = None,
                      mass: npt.ArrayLike = 1.0,
                      radius: npt.ArrayLike = 0.0) -> npt.NDArray[np.int64]:
        """Add particles; returns their indices (int64 array).

        Parameters
        ----------
        x : array_like, shape (k, 3)
            Positions [m], finite.
        v : array_like, shape (k, 3), optional
            Velocities [m/s], finite; zeros by default.
        mass : float or array_like, shape (k,)
            Masses [kg], finite and > 0 with ``1/mass`` finite in the dtype.
        radius : float or array_like, shape (k,)
            Sphere radii [m], finite and >= 0 (``Contact`` pairs touch at
            ``r_i + r_j``; planes stop the surface, not the centre); 0: a point.
        """
        dt = self._dtype
        # (3, k), as the state keeps them: no (k, 3) copy is held beside them.
        pos = _checks.points_t(x, "x", dt)
        k = pos.shape[1]
        vel = None if v is None else _checks.points_t(v, "v", dt, n=k)
        m, inv = _checks.masses(mass, "mass", k, dt)
        rad = _checks.radii(radius, "radius", k, dt)
        check_domain(self._model, radius_max=float(rad.max()) if k else 0.0)  # Contact's range
        model, n0 = self._model, self._model.n
        self._state.grow(pos, vel)
        # The first particles need no copy (a concatenation would hold both).
        model.mass = np.concatenate([model.mass, m]) if n0 else m
        model.inv_mass = np.concatenate([model.inv_mass, inv]) if n0 else inv
        model.pinned = np.concatenate([model.pinned, np.zeros(k, bool)])
        model.radius = np.concatenate([model.radius, rad]) if n0 else rad
        self._changed()
        return np.arange(n0, n0 + k, dtype=np.int64)

    @exclusive
    def add(self, item: Item) -> Item:
        """Add a force (Gravity, Drag, Springs, ForceField, LennardJones,
        Contact, PairForce), a Plane or the Box; returns it.

        Force and plane objects are immutable, so one object may be added to
        several scenes, but only once to each (``ValueError``): add a second
        object, ``item.replace()``, to count a force twice.  Springs made
        with ``rest=None`` take their rest lengths from the positions at the
        moment they are added.
        """
        model = self._model
        if not isinstance(item, _ADDABLE):
            names = ", ".join(c.__name__ for c in _ADDABLE)
            raise TypeError(f"add: expected one of {names}, got {type(item).__name__}")
        if any(it is item for it in model.items):
            raise ValueError(f"add: {item!r} is already in the scene (each object is added "
                             "once, so that remove(item) is unambiguous); to add it twice, "
                             "add a copy: scene.add(item.replace())")
        self._check_fits(item)
        check = getattr(item, "check_model", None)  # the domain rules (Box, pair forces)
        if check is not None:
            check(model)
        getattr(model, item.KIND).append(item.entry(model.n, self._state.xs))
        model.items.append(item)
        self._changed()
        return item

    @exclusive
    def remove(self, item: Item) -> Item:
        """Remove a force or plane added earlier; returns it.

        Parameters
        ----------
        item : Gravity, Drag, Springs, ForceField or Plane
            That very object (found by identity, not by equal parameters).

        Returns
        -------
        item
            The object removed, unchanged (it can be added again).

        Raises
        ------
        ValueError
            If ``item`` is not in the scene (never added, or removed already);
            nothing changes.

        Notes
        -----
        Removing Springs drops those springs.  Adding an object back puts it
        last, as any add does: the scene then runs exactly as a fresh scene
        with the same objects added in that order (Springs with
        ``rest=None`` take their rest lengths again from the current
        positions).
        """
        model = self._model
        if not isinstance(item, _ADDABLE):
            names = ", ".join(c.__name__ for c in _ADDABLE)
            raise TypeError(f"remove: expected one of {names}, got {type(item).__name__}")
        where = next((i for i, it in enumerate(model.items) if it is item), None)
        if where is None:
            raise ValueError(f"remove: {item!r} is not in this scene (never added, or removed "
                             "already; an equal object is not the same one); scene.forces "
                             "and scene.planes list what is")
        # Each kind's list is in the order of its records in model.items.
        kind = type(item)
        del getattr(model, item.KIND)[sum(type(it) is kind for it in model.items[:where])]
        del model.items[where]
        self._changed()
        return item

    @property
    def forces(self) -> tuple[Gravity | Drag | Springs | ForceField | LennardJones | Contact
                              | PairForce, ...]:
        """The force objects in the scene (Gravity, Drag, Springs,
        ForceField, LennardJones, Contact, PairForce), in the order added; a
        tuple (change it with :meth:`add` and :meth:`remove`)."""
        return tuple(it for it in self._model.items if not isinstance(it, (Plane, Box)))

    @property
    def planes(self) -> tuple[Plane, ...]:
        """The Plane objects in the scene, in the order added; a tuple."""
        return tuple(it for it in self._model.items if isinstance(it, Plane))

    @property
    def box(self) -> Box | None:
        """The scene's :class:`~fastparticles.box.Box`, or None."""
        return self._model.box[0] if self._model.box else None

    def _check_fits(self, item):
        # A float64 parameter that is finite may still overflow a float32 scene.
        for name in item.FITS:
            value = getattr(item, name)
            if value is None:
                continue
            with np.errstate(over="ignore"):
                cast = np.asarray(value, dtype=np.float64).astype(self._dtype)
            if not np.all(np.isfinite(cast)):
                raise ValueError(f"{type(item).__name__}.{name}: overflows the scene's dtype "
                                 f"{self._dtype.name} (largest {np.finfo(self._dtype).max:.3g}); "
                                 "use smaller values or a float64 scene")

    @exclusive
    def pin(self, indices: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Pin particles: they keep their position whatever the forces."""
        idx = _checks.indices(indices, "pin indices", self._model.n)
        self._model.pinned[idx] = True
        self._model.inv_mass[idx] = 0
        self._state.vs[:, idx] = 0
        self._changed()
        return idx

    def _changed(self):
        self._plan = None
        self._stable.clear()

    # -- state ---------------------------------------------------------------
    @property
    def dtype(self) -> np.dtype[np.floating[Any]]:
        """Floating type of the scene's arrays."""
        return self._dtype

    @property
    def n(self) -> int:
        """Number of particles."""
        return self._model.n

    def __len__(self) -> int:
        return self._model.n

    @property
    def x(self) -> npt.NDArray[np.floating[Any]]:
        """Positions [m], (N, 3) live view."""
        return self._state.xs.T

    @x.setter
    def x(self, value: npt.ArrayLike) -> None:
        self._state.xs[...] = _checks.points(value, "x", self._dtype, n=self.n).T
        self._state.scan_max = None

    @property
    def v(self) -> npt.NDArray[np.floating[Any]]:
        """Velocities [m/s], (N, 3) live view."""
        return self._state.vs.T

    @v.setter
    def v(self, value: npt.ArrayLike) -> None:
        v = _checks.points(value, "v", self._dtype, n=self.n)
        self._state.vs[...] = v.T
        self._state.scan_max = None

    @property
    def f(self) -> npt.NDArray[np.floating[Any]]:
        """Forces [N] at the current state, (N, 3): evaluated on access."""
        st = self._state
        plan = self.plan()
        plan.derivative(st.xs, st.vs, st.t, st.f, st.scratch("a"))
        return st.f.T

    @property
    def mass(self) -> npt.NDArray[np.floating[Any]]:
        """Masses [kg], (N,) read-only view (pinning changes inv_mass only)."""
        return _read_only(self._model.mass)

    @property
    def inv_mass(self) -> npt.NDArray[np.floating[Any]]:
        """``1/mass`` [1/kg], 0 for pinned particles; (N,) read-only view."""
        return _read_only(self._model.inv_mass)

    @property
    def radius(self) -> npt.NDArray[np.floating[Any]]:
        """Sphere radii [m], (N,) read-only view."""
        return _read_only(self._model.radius)

    @property
    def pinned(self) -> npt.NDArray[np.intp]:
        """Indices of pinned particles."""
        return np.flatnonzero(self._model.pinned)

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._state.t

    @t.setter
    def t(self, value: float) -> None:
        self._state.t = _checks.scalar(value, "t")

    # -- stepping ------------------------------------------------------------
    def plan(self, method: str | None = None) -> Plan:
        """The stages this scene runs each step (for ``method``, if given).

        One :class:`~fastparticles.plan.Plan` per scene contents: with a
        ``method`` the same plan is returned as that method sees it (its
        ``str`` and ``stages`` are the method's)."""
        integ = None if method is None else methods.get(method)
        plan = self._plan
        if plan is None:
            plan = self._plan = Plan(self._model, methods.get("euler"))
        return plan if integ is None else plan.view(integ)

    def _system(self):
        """The plan as the methods step it."""
        return ParticleSystem(self.plan(), self._state.f)

    def energy(self) -> Energy:
        """Kinetic, potential (gravity, springs, Lennard-Jones pairs, the
        contact springs) and total energy [J]."""
        st = self._state
        kin = ke.kinetic(st.vs, self._model.mass)
        pot = self.plan().potential_energy(st.xs)
        return Energy(kin, pot, kin + pot)

    def __repr__(self) -> str:
        m = self._model
        return (f"Scene({self.n} particles, {self._dtype.name}, t={self.t:g}, "
                f"{len(self.forces)} forces, {len(self.planes)} planes, "
                f"{int(m.pinned.sum())} pinned)")


# -- the internal interface (checkpoints, the CLI, tests and bench; not the
# user's API): what other modules may know of a scene's insides.
def model_of(scene):
    """The scene's static :class:`~fastparticles.model.Model` (masses, pins,
    forces, planes)."""
    return scene._model


def state_of(scene):
    """The scene's per-step :class:`~fastparticles.state.State` (x, v, t, the
    adaptive step, work arrays)."""
    return scene._state


def contents_changed(scene):
    """Tell the scene that its model was changed from outside (a checkpoint
    load): plans and estimates are rebuilt."""
    scene._changed()
