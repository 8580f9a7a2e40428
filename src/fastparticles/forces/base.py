"""What every force kind shares: the immutable, validated parameter record
and the stage protocol.

A force kind is one module of this package holding

- its *record*: a small immutable object (a subclass of :class:`Record`)
  whose parameters are checked when it is made and cannot be assigned
  afterwards (``AttributeError``); its arrays are read-only copies of what
  was passed, and ``replace(**changes)`` makes a new, checked object.  To
  change a force in a scene, ``scene.remove(old)`` and
  ``scene.add(old.replace(...))``;
- its *stage*: the evaluator the Plan runs, bound once per scene contents
  from every record of the kind in the scene (``Stage.bind``); a kind that
  is absent has no stage and costs nothing.

The stage protocol (:class:`Stage`):

``bind(entries, model) -> stage or None``
    classmethod: the stage for the model's entries of this kind (what
    ``Record.entry`` stored), None when they add nothing.
``name``
    the stage's name in ``plan.stages``.
``lane``
    which part of the one-pass / time-fused kernels carries this force
    (``"gravity"``, ``"drag"``, ``"springs"``), or None: the Plan then runs
    the derivative stage by stage (``add_forces``).
``couples``, ``time_dependent``, ``velocity_dependent``
    whether the force couples particles, reads t, reads v (the Plan derives
    ``independent`` and the Verlet flag from these).
``add_forces(xs, vs, t, f)``
    add this force into the (3, N) accumulator ``f`` [N].
``describe()``
    one phrase for ``str(plan)``.
``energy(xs, mass)``
    its potential energy [J], or None when it has none (drag, fields).
``stiffness(w, mass)``
    a :class:`Stiffness` for ``stable_dt`` and the blow-up message, or None.

See docs/design.md, "Adding a force kind".
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any, ClassVar, Self

import numpy as np

__all__ = ["Record", "Stage", "Stiffness", "frozen"]

#: A stage's contribution to the stable-step estimate (``stability``):
#: ``rows`` (N,) Gershgorin row sums bounding omega^2 [1/s^2] (or None),
#: ``rate`` a damping rate [1/s] (0.0 for none), ``cause`` a phrase for the
#: blow-up message (or None), ``detail`` a dict of where the stiffest mode
#: sits (``particle``, ``spring``, ``ks``, ``kd``, ``pair``, ``mass``) or None.
Stiffness = namedtuple("Stiffness", "rows rate cause detail")


def frozen(arr):
    # A read-only view of a read-only array: ``setflags(write=True)`` on the
    # view then fails too (on an array that owns its data it would succeed).
    arr.setflags(write=False)
    view = arr.view()
    view.setflags(write=False)
    return view


class Record:
    """Base of the force and plane records: attributes fixed once made.

    ``_FIELDS`` names the constructor's parameters in order; ``_args()``
    gives their values as passed (checked), for ``replace`` and pickling.
    """

    __slots__ = ()
    _FIELDS: ClassVar[tuple[str, ...]] = ()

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

    def __setattr__(self, name: str, value: object) -> None:
        self._refuse(name)

    def __delattr__(self, name: str) -> None:
        self._refuse(name)

    def _args(self):
        return {name: getattr(self, name) for name in self._FIELDS}

    def replace(self, **changes: Any) -> Self:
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

    #: The model's list this kind's entries go to (``Model``), set by each kind.
    KIND: ClassVar[str | None] = None
    #: Parameters that must stay finite in the scene's dtype (``Scene.add``).
    FITS: ClassVar[tuple[str, ...]] = ()

    def entry(self, n, xs):
        """What the model stores for this record in a scene of ``n``
        particles at positions ``xs`` (3, N): the record itself, unless a
        kind resolves something against the scene (ValueError naming the
        field when it does not fit)."""
        return self


class Stage:
    """Base of the stages: the defaults of the protocol (see the module)."""

    name = ""
    lane: str | None = None
    couples = False
    time_dependent = False
    velocity_dependent = False
    #: Whether evaluating the force may raise (it calls user code, or
    #: allocates as it goes): methods then keep the state whole until the
    #: step's last evaluation (Verlet writes to scratch arrays first).
    may_raise = False
    #: Whether implicit Euler's operator (``Plan.implicit_operator``) carries
    #: this force's Jacobian; the others it takes explicitly, through f0, and
    #: their stiffness then limits its step (``stability``).
    implicit = False

    @classmethod
    def bind(cls, entries, model):  # pragma: no cover - abstract
        raise NotImplementedError

    def add_forces(self, xs, vs, t, f):  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self):
        return self.name

    def energy(self, xs, mass):
        return None

    def stiffness(self, w, mass):
        return None

    def history(self):
        """Arrays the stage's future results depend on beyond the state
        (``{name: array}``), for checkpoints; None: nothing."""
        return None

    def restore_history(self, arrays):  # pragma: no cover - stages with a history override
        """Take back what :meth:`history` gave (a loaded checkpoint)."""
        raise NotImplementedError
