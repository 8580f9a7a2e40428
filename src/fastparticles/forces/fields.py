"""User force fields: the record and its stage."""

from __future__ import annotations

import numpy as np
from numba.core.registry import CPUDispatcher

from ..kernels import forces as kf
from .base import Record, Stage, Stiffness

__all__ = ["ForceField"]


class ForceField(Record):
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
    fn: CPUDispatcher
    _FIELDS = ("fn",)
    KIND = "fields"

    def __init__(self, fn: CPUDispatcher) -> None:
        if not isinstance(fn, CPUDispatcher):
            raise TypeError("ForceField.fn: must be a function decorated with @numba.njit "
                            f"(got {type(fn).__name__}); decorate it and pass it again")
        self._set(fn=fn)

    def entry(self, n, xs):
        """The record itself, after one call of ``fn`` in the scene's dtype:
        compiled and called here, so that a wrong signature is a TypeError
        now and not an error in the middle of a step."""
        one = np.zeros((3, 1), xs.dtype)
        out = np.zeros((3, 1), xs.dtype)
        try:
            kf.field.serial(one, one, 0.0, self.fn, out)
        except Exception as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise TypeError("ForceField.fn: must take (x, v, t) with x and v (3,) arrays and "
                            f"return a 3-tuple of numbers; calling it failed: {msg}") from None
        return self

    def __repr__(self) -> str:
        return f"ForceField({getattr(self.fn, '__name__', 'fn')})"


class FieldsStage(Stage):
    """Every force field of the scene, one kernel launch each, in order."""

    name = "force_fields"
    may_raise = True  # user functions
    time_dependent = True
    velocity_dependent = True

    def __init__(self, fns, n):
        self.fns = fns
        self._kernel = kf.field.pick(n)
        # Derivative evaluations taken from Python: when they have cost
        # about what compiling the loops would, the chunks run compiled
        # (plan_compiled.FIELD_COMPILE_AFTER).
        self.python_evals = 0

    @classmethod
    def bind(cls, entries, model):
        return cls([f.fn for f in entries], model.n) if entries else None

    def add_forces(self, xs, vs, t, f):
        self.python_evals += 1
        for fn in self.fns:
            self._kernel(xs, vs, t, fn, f)

    def describe(self):
        return f"force fields ({len(self.fns)})"

    def stiffness(self, w, mass):
        return Stiffness(None, 0.0, "force fields may add stiffness the estimate does not see",
                         None)
