"""Scene: owns the arrays, checks every input, builds the plan, calls it.

It holds no physics: forces live in ``forces`` and the kernels, methods in
``methods``.  A method name is resolved here, once per call
(``methods.get``), and the method object is passed down.
Every public method checks all of its input before changing anything, so an
error leaves the scene as it was.
"""

import numpy as np

import warnings

from . import _checks, methods, stability
from .guard import CHECK_EVERY, Guard
from .errors import StabilityWarning
from .forces import RECORDS
from .kernels import energy as ke
from .model import Model
from .methods import MAX_STEPS, ParticleSystem
from .plan import Plan
from .planes import Plane
from .state import State
from .trajectory import Energy, Trajectory

__all__ = ["Scene"]


def _tolerances(rtol, atol):
    rtol = _checks.scalar(rtol, "rtol", low=0.0, low_open=True, high=1.0)
    atol = _checks.scalar(atol, "atol", low=0.0)
    return rtol, atol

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
_ADDABLE = RECORDS + (Plane,)


class Scene:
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

    def __init__(self, dtype=np.float64):
        self._dtype = _checks.dtype_choice(dtype)
        self._model = Model(self._dtype)
        self._state = State(self._dtype)
        self._plan = None
        self._stable = {}

    # -- building ------------------------------------------------------------
    def add_particles(self, x, v=None, mass=1.0):
        """Add particles; returns their indices (int64 array).

        Parameters
        ----------
        x : array_like, shape (k, 3)
            Positions [m], finite.
        v : array_like, shape (k, 3), optional
            Velocities [m/s], finite; zeros by default.
        mass : float or array_like, shape (k,)
            Masses [kg], finite and > 0 with ``1/mass`` finite in the dtype.
        """
        dt = self._dtype
        x = _checks.points(x, "x", dt)
        k = x.shape[0]
        v = np.zeros_like(x) if v is None else _checks.points(v, "v", dt, n=k)
        m = _checks.per_item(mass, "mass", k, dt, low=0.0, low_open=True)
        with np.errstate(over="ignore", divide="ignore"):
            inv = (np.float64(1.0) / m).astype(dt)
        if not np.all(np.isfinite(inv)):
            i = int(np.argmax(~np.isfinite(inv)))
            raise ValueError(f"mass: 1/mass must be finite in {dt.name}; item {i} is "
                             f"{m[i]!r}, too small; use a larger mass or float64")
        model, n0 = self._model, self._model.n
        self._state.grow(x, v)
        model.mass = np.concatenate([model.mass, m])
        model.inv_mass = np.concatenate([model.inv_mass, inv])
        model.pinned = np.concatenate([model.pinned, np.zeros(k, bool)])
        self._changed()
        return np.arange(n0, n0 + k, dtype=np.int64)

    def add(self, item):
        """Add a force (Gravity, Drag, Springs, ForceField) or a Plane; returns it.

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
        getattr(model, item.KIND).append(item.entry(model.n, self._state.xs))
        model.items.append(item)
        self._changed()
        return item

    def remove(self, item):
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
    def forces(self):
        """The force objects in the scene (Gravity, Drag, Springs,
        ForceField), in the order added; a tuple (change it with
        :meth:`add` and :meth:`remove`)."""
        return tuple(it for it in self._model.items if not isinstance(it, Plane))

    @property
    def planes(self):
        """The Plane objects in the scene, in the order added; a tuple."""
        return tuple(it for it in self._model.items if isinstance(it, Plane))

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

    def pin(self, indices):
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
    def dtype(self):
        """Floating type of the scene's arrays."""
        return self._dtype

    @property
    def n(self):
        """Number of particles."""
        return self._model.n

    def __len__(self):
        return self._model.n

    @property
    def x(self):
        """Positions [m], (N, 3) live view."""
        return self._state.xs.T

    @x.setter
    def x(self, value):
        self._state.xs[...] = _checks.points(value, "x", self._dtype, n=self.n).T
        self._state.scan_max = None

    @property
    def v(self):
        """Velocities [m/s], (N, 3) live view."""
        return self._state.vs.T

    @v.setter
    def v(self, value):
        v = _checks.points(value, "v", self._dtype, n=self.n)
        self._state.vs[...] = v.T
        self._state.scan_max = None

    @property
    def f(self):
        """Forces [N] at the current state, (N, 3): evaluated on access."""
        st = self._state
        plan = self.plan()
        plan.derivative(st.xs, st.vs, st.t, st.f, st.scratch("a"))
        return st.f.T

    @property
    def mass(self):
        """Masses [kg], (N,) read-only view (pinning changes inv_mass only)."""
        return _read_only(self._model.mass)

    @property
    def inv_mass(self):
        """``1/mass`` [1/kg], 0 for pinned particles; (N,) read-only view."""
        return _read_only(self._model.inv_mass)

    @property
    def pinned(self):
        """Indices of pinned particles."""
        return np.flatnonzero(self._model.pinned)

    @property
    def t(self):
        """Simulated time [s]."""
        return self._state.t

    @t.setter
    def t(self, value):
        self._state.t = _checks.scalar(value, "t")

    # -- stepping ------------------------------------------------------------
    def plan(self, method=None):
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

    def stable_dt(self, method):
        """The largest stable fixed step [s] of ``method`` for this scene (an
        estimate; ``inf`` where there is no limit).

        From the stiffest spring mode, ``omega_max^2 <= max_i sum_s ks_s (1/m_i
        + 1/sqrt(m_i m_j))`` (``2 sqrt(ks/m)`` for a uniform chain), and the
        damping rate of drag and spring damping, against the method's limits
        on the imaginary and real axes: ``min(y_I / omega_max, y_R / c)``
        with ``y_I = 2`` for symplectic Euler and Verlet, ``2 sqrt 2`` for
        RK4, and ``y_R = 2`` for Euler (``k dt / m < 2``).  Forward Euler and
        midpoint are unstable on any undamped spring (0 then);
        ``implicit_euler`` has no limit (``inf``); for ``rk45`` it is the
        limit of its own steps (it chooses them, so step/run do not warn for
        it).  Force fields are not included.  See ``fastparticles.stability``.
        """
        integ = methods.get(method)
        got = self._stable.get(integ.name)
        if got is None:
            got = self._stable[integ.name] = stability.stable_dt(self.plan(), integ)
        return got

    def _warn_dt(self, integ, dt):
        if integ.adaptive:
            return
        limit = self.stable_dt(integ.name)
        if dt > limit:
            warnings.warn(f"dt = {dt:g} s is above scene.stable_dt({integ.name!r}) = "
                          f"{limit:.4g} s, the run is likely to blow up. "
                          + stability.explain(self.plan(), integ, dt),
                          StabilityWarning, stacklevel=3)

    @staticmethod
    def _check_every(value):
        return _checks.count(value, "check_every", low=0)

    def step(self, dt, n=1, method="euler", rtol=1e-6, atol=1e-9,
             check_every=CHECK_EVERY, max_steps=MAX_STEPS):
        """Advance ``n`` fixed steps of ``dt`` [s] with ``method``.

        An adaptive method (``rk45``) instead steps from ``t`` to exactly
        ``t + n dt`` with its own step sizes, controlled by ``rtol`` and
        ``atol`` (ignored by fixed-step methods).

        ``max_steps`` (default ``methods.MAX_STEPS``) caps the steps of
        the call so that every call ends: ``n`` above it is a ValueError;
        an adaptive call that needs more accepted steps raises
        :class:`~fastparticles.InstabilityError` at the last accepted one.
        After any exception (a force field that raises included) x, v and t
        are those of one step.

        Every ``check_every`` steps and at the end the state is checked for
        blow-up (non-finite values, or growth by ``guard.GROWTH`` over
        the call's starting scale); on failure the scene goes back to the last
        check that passed and :class:`~fastparticles.InstabilityError` is
        raised.  ``check_every=0`` turns the checks off.  A
        :class:`~fastparticles.StabilityWarning` is given when ``dt`` is above
        :meth:`stable_dt`.
        """
        dt = _checks.scalar(dt, "dt", low=0.0, low_open=True)
        n = _checks.count(n, "n")
        integ = methods.get(method)
        check_every = self._check_every(check_every)
        max_steps = _checks.count(max_steps, "max_steps", low=1)
        if integ.adaptive:
            rtol, atol = _tolerances(rtol, atol)
            if n and not np.isfinite(self._state.t + n * dt):
                raise ValueError(f"n: t + n * dt overflows (n={n}, dt={dt!r} s); use a "
                                 "smaller n or dt")
        elif n > max_steps:
            raise ValueError(f"n: {n} steps is above max_steps={max_steps} "
                             "(methods.MAX_STEPS by default); pass a larger max_steps "
                             "or take fewer, larger steps")
        if n:
            self._warn_dt(integ, dt)
        if integ.adaptive:
            integ.advance(self._system(), self._state, dt, n, rtol=rtol, atol=atol,
                          check_every=check_every, max_steps=max_steps)
        else:
            integ.advance(self._system(), self._state, dt, n, check_every=check_every)
        return self

    def run(self, t_end, dt=1e-3, method="euler", record_every=None, record_v=False,
            rtol=1e-6, atol=1e-9, check_every=CHECK_EVERY, max_steps=MAX_STEPS):
        """Run to the absolute time ``t_end`` [s]; returns a :class:`Trajectory`.

        Takes ``round((t_end - t) / dt)`` steps.  Frames are recorded at the
        start, every ``record_every`` steps, and at the end.

        An adaptive method (``rk45``) chooses its own steps under ``rtol`` and
        ``atol`` (relative and absolute error per step, Hairer's norm) and
        lands exactly on ``t_end`` and on each recorded time, which are those
        a fixed-step run of ``dt`` would record (``t + j record_every dt``);
        without ``record_every`` it records the start and ``t_end``.  The
        controller's step size is kept in the scene's state between runs.
        ``Trajectory.steps`` counts accepted steps.

        Blow-up checks and the dt warning as in :meth:`step`; the checks span
        the whole run (growth is judged against the state at its start).
        ``max_steps`` as in :meth:`step`: a fixed-step run (or an adaptive
        run's recording grid) of more than ``max_steps`` steps of ``dt`` is
        a ValueError naming dt, and an adaptive run stops with
        InstabilityError after that many accepted steps.
        """
        t_end = _checks.scalar(t_end, "t_end")
        dt = _checks.scalar(dt, "dt", low=0.0, low_open=True)
        integ = methods.get(method)
        if integ.adaptive:
            rtol, atol = _tolerances(rtol, atol)
        if record_every is not None:
            record_every = _checks.count(record_every, "record_every", low=1)
        if not isinstance(record_v, (bool, np.bool_)):
            raise TypeError(f"record_v: must be True or False, got {type(record_v).__name__}")
        check_every = self._check_every(check_every)
        max_steps = _checks.count(max_steps, "max_steps", low=1)
        st = self._state
        if t_end < st.t:
            raise ValueError(f"t_end: must be >= the scene's time t = {st.t!r}, got {t_end!r}")
        if integ.adaptive and record_every is None:
            n_steps = 0  # dt plays no part
        else:
            n_steps = methods.step_count(t_end - st.t, dt, max_steps)
        every = record_every or max(n_steps, 1)
        chunks = [every] * (n_steps // every) + ([n_steps % every] if n_steps % every else [])
        if integ.adaptive:
            chunks = methods.record_times(st.t, t_end, dt, record_every)
        k = len(chunks) + 1
        ts = np.empty(k)
        xs = np.empty((k, self.n, 3), self._dtype)
        vs = np.empty((k, self.n, 3), self._dtype) if record_v else None
        system = self._system()
        guard = None
        if t_end > st.t and (integ.adaptive or n_steps):
            self._warn_dt(integ, dt)
            if check_every:
                span = (t_end - st.t) if integ.adaptive else n_steps * dt
                guard = Guard(system, st, integ, None if integ.adaptive else dt, span,
                              check_every)

        def record(j):
            ts[j] = st.t
            xs[j] = st.xs.T
            if vs is not None:
                vs[j] = st.vs.T

        record(0)
        if integ.adaptive:  # chunks are the target times; land on each
            n_steps = 0
            for j, target in enumerate(chunks, start=1):
                n_steps += integ.advance_to(system, st, target, rtol, atol, check_every=0,
                                            guard=guard, max_steps=max_steps - n_steps)[0]
                record(j)
        else:
            for j, c in enumerate(chunks, start=1):
                integ.advance(system, st, dt, c, check_every=0, guard=guard)
                record(j)
        if guard is not None:
            guard.finish()
        return Trajectory(t=ts, x=xs, v=vs, steps=n_steps)

    def energy(self):
        """Kinetic, potential (gravity + springs) and total energy [J]."""
        st = self._state
        kin = ke.kinetic(st.vs, self._model.mass)
        pot = self.plan().potential_energy(st.xs)
        return Energy(kin, pot, kin + pot)

    # -- checkpoints -----------------------------------------------------------
    def save(self, path):
        """Write an exact checkpoint (one ``.npz`` file), atomically.

        Parameters
        ----------
        path : str or os.PathLike
            The file to write; must end in ``.npz`` (a name without a suffix
            gets ``.npz`` appended, any other suffix is a ``ValueError``).
            Its directory must exist.

        Returns
        -------
        str
            The path written (with the ``.npz`` that was appended, if any).

        Notes
        -----
        The data go to a temporary file in the same directory, are flushed
        to disk and renamed over ``path``: on any failure (full disk, ...)
        the temporary file is removed, a checkpoint already at ``path`` is
        left intact and the ``OSError`` names ``path``.  Force fields are
        stored by ``module:qualname`` only, as a name to match on load:
        :meth:`load` never imports them, so pass them back with ``fields=``.
        """
        from . import checkpoint

        return checkpoint.save(self, path)

    @classmethod
    def load(cls, path, fields=None):
        """A scene from a checkpoint; resuming it gives the same bits as the
        uninterrupted run.

        Parameters
        ----------
        path : str or os.PathLike
            A file written by :meth:`save`.  It is treated as untrusted:
            nothing named in it is imported or called, only the known
            members are read (sizes checked first), and every value is
            checked like input to the public API.
        fields : dict, list or numba dispatcher, optional
            The functions of the checkpoint's force fields, handed back:
            a dict keyed by the field's index (0, 1, ...) or by its stored
            ``'module:qualname'``, or a list of ``@numba.njit`` functions
            matched by their own ``module:qualname``.  A dict key that names
            no stored field is a ``ValueError``; extra functions in a list
            are ignored.

        Raises
        ------
        ValueError
            The file is not a valid checkpoint (the message names the file
            and the field), or a stored force field was not passed back (the
            message says how to pass it).
        TypeError
            ``fields`` is not a dict, list or ``@numba.njit`` function.
        OSError
            The file cannot be opened (missing, permissions).

        See ``docs/checkpoints.md`` for what loading guarantees.
        """
        from . import checkpoint

        return checkpoint.load(cls, path, fields=fields)

    def __repr__(self):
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
