"""Force objects: validated parameters, no loops.

Each force is a small immutable object: its parameters are checked when it
is made and cannot be assigned afterwards (``AttributeError``), its arrays are
read-only copies of what was passed, and ``replace(**changes)`` makes a new,
checked object.  To change a force in a scene, ``scene.remove(old)`` and
``scene.add(old.replace(...))``.  ``Scene.add`` checks it against the scene
(particle indices, dtype) and the plan launches one kernel per kind of force
present; a kind that is absent costs nothing.
"""

import numpy as np

from . import _checks

__all__ = ["Gravity", "Drag", "Springs", "ForceField"]


def _frozen(arr):
    # A read-only view of a read-only array: ``setflags(write=True)`` on the
    # view then fails too (on an array that owns its data it would succeed).
    arr.setflags(write=False)
    view = arr.view()
    view.setflags(write=False)
    return view


class _Immutable:
    """Base of the force and plane objects: attributes fixed once made.

    ``_FIELDS`` names the constructor's parameters in order; ``_args()``
    gives their values as passed (checked), for ``replace`` and pickling.
    """

    __slots__ = ()
    _FIELDS = ()

    def _set(self, **fields):
        # The only way attributes are written: from __init__.
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    def _refuse(self, name):
        cls = type(self).__name__
        what = f"{cls}.{name}" if name in self._FIELDS or hasattr(self, name) else \
            f"{cls} has no attribute {name!r} and"
        field = name if name in self._FIELDS else self._FIELDS[0]
        raise AttributeError(
            f"{what} cannot be set: {cls} is immutable once made; to change it, "
            f"scene.remove(old) and scene.add(old.replace({field}=...)) "
            f"(or a new fp.{cls}(...))")

    def __setattr__(self, name, value):
        self._refuse(name)

    def __delattr__(self, name):
        self._refuse(name)

    def _args(self):
        return {name: getattr(self, name) for name in self._FIELDS}

    def replace(self, **changes):
        """A new object with the given parameters changed, checked like the
        constructor's (the object itself is not changed).

        Parameters
        ----------
        **changes
            Constructor parameters to change; the others keep their values.

        Returns
        -------
        object
            A new object of the same class; ``replace()`` with no changes
            gives an equal copy (another object, so it can be added to a
            scene that holds this one).
        """
        cls = type(self).__name__
        for name in changes:
            if name not in self._FIELDS:
                raise TypeError(f"{cls}.replace: unknown parameter {name!r}; "
                                f"{cls} has {', '.join(self._FIELDS)}")
        return type(self)(**{**self._args(), **changes})

    def __reduce__(self):
        # Rebuilt through the constructor: checked, and read-only again.
        return (type(self), tuple(self._args().values()))


class Gravity(_Immutable):
    """Uniform gravity, ``f_i += m_i g``.

    Immutable once made (see the module's notes); ``g`` is a read-only copy.

    Parameters
    ----------
    g : array_like, shape (3,)
        Gravitational acceleration [m/s^2]; default ``(0, 0, -9.81)``.
    """

    __slots__ = ("g",)
    _FIELDS = ("g",)

    def __init__(self, g=(0.0, 0.0, -9.81)):
        self._set(g=_frozen(_checks.vec3(g, "Gravity.g")))

    def __repr__(self):
        return f"Gravity(g={tuple(float(c) for c in self.g)})"


class Drag(_Immutable):
    """Viscous drag, ``f_i -= k v_i``.

    Immutable once made (see the module's notes).

    Parameters
    ----------
    k : float
        Drag coefficient [kg/s], ``k >= 0``.
    """

    __slots__ = ("k",)
    _FIELDS = ("k",)

    def __init__(self, k=0.1):
        self._set(k=_checks.scalar(k, "Drag.k", low=0.0))

    def __repr__(self):
        return f"Drag(k={self.k})"


class Springs(_Immutable):
    """A set of damped springs (Hooke's law with damping, as in the notes).

    For a spring between particles a and b, ``l = x_a - x_b``:
    ``f_a = -[ks (|l| - r) + kd (ldot . l) / |l|] l / |l|``, ``f_b = -f_a``,
    and no force while ``|l| = 0``.

    Parameters
    ----------
    pairs : array_like of int, shape (n_springs, 2)
        Particle indices (a, b) of each spring; checked against the scene when
        added (no negatives, no self-springs).
    ks : float or array_like, shape (n_springs,)
        Spring stiffness [N/m], ``>= 0``.
    kd : float or array_like, shape (n_springs,)
        Spring damping [N s/m], ``>= 0``.
    rest : None, float or array_like, shape (n_springs,)
        Rest length [m], ``>= 0``; ``None`` takes the lengths at the moment the
        springs are added to a scene (each time they are added).

    Notes
    -----
    Immutable once made (see the module's notes): ``pairs``, ``ks``, ``kd``
    and ``rest`` are read-only copies of the arrays passed, ``ks`` and ``kd``
    broadcast to shape (n_springs,).
    """

    __slots__ = ("pairs", "ks", "kd", "rest")
    _FIELDS = ("pairs", "ks", "kd", "rest")

    def __init__(self, pairs, ks=500.0, kd=0.5, rest=None):
        p = _checks.indices(pairs, "Springs.pairs", n=np.iinfo(np.int64).max,
                            shape_desc="(n_springs, 2)", ndim=2, last=2)
        if p.size and np.any(p[:, 0] == p[:, 1]):
            i = int(np.argmax(p[:, 0] == p[:, 1]))
            raise ValueError(f"Springs.pairs: spring {i} joins particle {int(p[i, 0])} "
                             "to itself; each spring needs two different particles")
        m = p.shape[0]
        self._set(
            pairs=_frozen(p),
            ks=_frozen(_checks.per_item(ks, "Springs.ks", m, np.float64, low=0.0)),
            kd=_frozen(_checks.per_item(kd, "Springs.kd", m, np.float64, low=0.0)),
            rest=None if rest is None else _frozen(
                _checks.per_item(rest, "Springs.rest", m, np.float64, low=0.0)))

    def __len__(self):
        return self.pairs.shape[0]

    def __repr__(self):
        return f"Springs({len(self)} springs)"


class ForceField(_Immutable):
    """A user's force field ``fn(x, v, t) -> (fx, fy, fz)``.

    Immutable once made (see the module's notes).

    Parameters
    ----------
    fn : numba dispatcher
        An ``@numba.njit`` function taking a particle's position [m] and
        velocity [m/s] (each a (3,) array view) and the time [s], and returning
        the force [N] on that particle as a 3-tuple.  It is called once per
        particle per derivative evaluation, possibly from several threads, so
        it must not write to shared state.
    """

    __slots__ = ("fn",)
    _FIELDS = ("fn",)

    def __init__(self, fn):
        from numba.core.registry import CPUDispatcher

        if not isinstance(fn, CPUDispatcher):
            raise TypeError("ForceField.fn: must be a function decorated with @numba.njit "
                            f"(got {type(fn).__name__}); decorate it and pass it again")
        self._set(fn=fn)

    def __repr__(self):
        return f"ForceField({getattr(self.fn, '__name__', 'fn')})"
