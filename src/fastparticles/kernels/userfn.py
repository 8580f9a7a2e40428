"""Compiled code that takes a user's function (force fields): copies of
jitted loops without Numba's disk cache, and the force fields of a scene as
one dispatcher.

A function whose argument types hold a user's dispatcher must not be cached
on disk: its type differs in every process (the cache would grow a file per
process) and the index would pickle the user's function.  So the loops that
take one (``stepping.FIELDS``, ``adaptive_loop.FIELDS``) are compiled from
the same sources as the cached ones, with ``cache=False``.
"""

import functools
import types

import numba

from .._jit import OPTIONS
from . import forces as _kf


def uncached(names, space, extra=None, inline=()):
    """Copies of the jitted functions ``names`` of the module namespace
    ``space`` compiled without Numba's disk cache, calling each other (and
    ``extra``: name -> dispatcher) where the originals call the cached ones:
    for the loops that take a user's function.  Those named in ``inline``
    are inlined into their callers (``inline="always"``): each compiled
    function links every kernel it calls, about a second per layer.
    Returns the copies' namespace."""
    g = dict(space)
    g.update(extra or {})
    for name in names:
        py = space[name].py_func
        opts = dict(OPTIONS, cache=False, **({"inline": "always"} if name in inline else {}))
        g[name] = numba.njit(**opts)(types.FunctionType(py.__code__, g, py.__name__,
                                                        py.__defaults__, py.__closure__))
    return g


@functools.lru_cache(maxsize=64)
def field_adder(fns, parallel):
    """``add(xs, vs, t, f)``: ``forces.field`` for each user function of
    ``fns`` in turn (``FieldsStage.add_forces``); its ``parallel`` copy where
    the Python path picks it.  One dispatcher per tuple (a tuple of
    dispatchers as an argument would make Numba unify their types).  Kept
    for the next call with the same functions: the loops compiled for it are
    reused."""
    kernel = _kf.field.parallel if parallel else _kf.field.serial
    add = None
    for fn in fns:
        add = _then_field(add, kernel, fn)
    return add


def _then_field(prev, kernel, fn):
    opts = dict(OPTIONS, cache=False)
    if prev is None:
        def add(xs, vs, t, f):
            kernel(xs, vs, t, fn, f)
    else:
        def add(xs, vs, t, f):
            prev(xs, vs, t, f)
            kernel(xs, vs, t, fn, f)
    return numba.njit(**opts)(add)
