"""The one place that sets Numba options for every kernel.

Every kernel is compiled with ``cache=True`` so a fresh process loads machine
code from disk instead of compiling.  Where the installed package directory is
read-only, Numba's cache goes to a per-user directory (``NUMBA_CACHE_DIR``),
set here before Numba is imported.
"""

import os
import sys
import types


def _cache_dir_needed():
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    here = os.path.dirname(os.path.abspath(__file__))
    if os.access(here, os.W_OK):
        return None  # Numba writes next to the sources, in __pycache__
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "fastparticles", "numba")


_dir = _cache_dir_needed()
if _dir is not None:
    if "numba" in sys.modules:  # too late for the environment: tell numba directly
        import numba.core.config as _cfg

        _cfg.CACHE_DIR = _dir
    os.environ["NUMBA_CACHE_DIR"] = _dir

import numba  # noqa: E402

#: Options shared by every kernel.  No ``fastmath``: it lets LLVM assume no
#: NaN/inf, so ``isnan`` checks would lie, and it reorders sums so the fused
#: and generic paths would stop agreeing bit for bit.
OPTIONS = dict(cache=True, nogil=True, error_model="numpy", boundscheck=False)

#: Particle count from which the parallel variant of a kernel is launched,
#: unless the kernel sets its own (``twin(parallel_min=...)``).  Below it,
#: thread start-up costs more than the work: ``python -m bench.threshold``
#: measures each kernel's crossover.
PARALLEL_MIN = 20_000

#: Tests set this to "serial" or "parallel" to force one copy everywhere.
FORCE = None


def jit(fn):
    """A serial kernel, or a helper inlined into kernels."""
    return numba.njit(**OPTIONS)(fn)


def _clone(fn, suffix):
    # A copy of the function under another name: Numba keys its disk cache on
    # the qualified name, so a serial and a parallel dispatcher of one source
    # function would overwrite each other's cache entries.
    g = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix,
                           fn.__defaults__, fn.__closure__)
    g.__qualname__ = fn.__qualname__ + suffix
    g.__module__ = fn.__module__
    g.__doc__ = fn.__doc__
    return g


class Twin:
    """A kernel compiled twice from one source: serial and ``parallel=True``.

    ``prange`` runs as ``range`` in the serial copy.  Call ``pick(n)`` for the
    copy suited to ``n`` particles, or call the twin itself (serial when
    small).  Only loops that write their own index may use ``prange``.
    """

    def __init__(self, fn, cache=True, parallel_min=None):
        opts = dict(OPTIONS, cache=cache)
        self.parallel_min = parallel_min
        self.py_func = fn
        self.serial = numba.njit(**opts)(_clone(fn, "_serial"))
        self.parallel = numba.njit(parallel=True, **opts)(_clone(fn, "_parallel"))
        self.__doc__ = fn.__doc__
        self.__name__ = fn.__name__

    def pick(self, n):
        if FORCE is not None:
            return self.parallel if FORCE == "parallel" else self.serial
        limit = PARALLEL_MIN if self.parallel_min is None else self.parallel_min
        return self.parallel if n >= limit else self.serial

    def __call__(self, *args):
        return self.serial(*args)

    @property
    def dispatchers(self):
        return (self.serial, self.parallel)


def twin(fn=None, *, cache=True, parallel_min=None):
    """Decorator: compile ``fn`` as a :class:`Twin` (serial + parallel).

    ``cache=False`` is for kernels that take a user's function as an argument:
    their type differs in every process, so a disk cache would only grow.
    ``parallel_min``: this kernel's measured crossover (default
    :data:`PARALLEL_MIN`).
    """
    if fn is None:
        return lambda f: Twin(f, cache=cache, parallel_min=parallel_min)
    return Twin(fn, cache=cache, parallel_min=parallel_min)


prange = numba.prange
