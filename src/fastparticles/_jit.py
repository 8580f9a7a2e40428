"""The one place that sets Numba options for every kernel.

Every kernel is compiled with ``cache=True`` so a fresh process loads machine
code from disk instead of compiling; each cached kernel's name carries a hash
of the kernel sources (:func:`source_tag`), so an edit to a kernel never
loads stale code into another that inlined it.  Where the installed package
directory is read-only, Numba's cache goes to a per-user directory
(``NUMBA_CACHE_DIR``), set here before Numba is imported.  So are the threading defaults: waiting
threads sleep (``OMP_WAIT_POLICY=PASSIVE``) unless the user chose otherwise,
and ``FASTPARTICLES_THREADS`` sets the thread count (``docs/threads.md``).
"""

import hashlib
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


# -- threads -----------------------------------------------------------------------
# Set before Numba (and through it the OpenMP runtime) loads: both read these
# variables once.  A value the user set is never changed.  docs/threads.md has
# the measurements behind the defaults.

#: Variables fastparticles filled in, name -> value (for ``fastparticles info``).
ENV_SET = {}
#: Settings that came too late to take effect (for ``fastparticles info``).
ENV_NOTES = []


def _openmp_loaded():
    # An OpenMP runtime reads OMP_WAIT_POLICY once, when it is loaded (by
    # Numba's first parallel launch, or by another library).
    try:
        with open("/proc/self/maps") as f:
            maps = f.read()
    except OSError:
        return False
    return any(lib in maps for lib in ("libgomp", "libiomp", "libomp."))


def _wait_policy_default():
    # A thread of the libgomp default spins ~300000 times before it sleeps:
    # on a machine shared with other work it burns the core the other thread
    # needs (2 threads 4x to 17x slower than 1: docs/threads.md).  PASSIVE
    # sleeps at once.
    if any(os.environ.get(k) for k in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "KMP_BLOCKTIME")):
        return
    if _openmp_loaded():
        ENV_NOTES.append("an OpenMP runtime was loaded before fastparticles, so its wait "
                         "policy is its own default; set OMP_WAIT_POLICY=PASSIVE before "
                         "starting Python")
        return
    os.environ["OMP_WAIT_POLICY"] = ENV_SET["OMP_WAIT_POLICY"] = "PASSIVE"


def _bad_setting(message):
    """A bad environment setting: a ValueError for ``import fastparticles``;
    on the command line (the ``fastparticles`` script, ``python -m
    fastparticles``: ``sys.argv[0]`` is ``-m`` while the package loads) one
    line and exit status 2, like any other bad option, not a traceback."""
    arg0 = sys.argv[0] if sys.argv else ""
    if arg0 == "-m" or os.path.basename(arg0) == "fastparticles":
        sys.stderr.write(f"fastparticles: {message}\n")
        raise SystemExit(2)
    raise ValueError(message)


def _threads_wanted():
    text = os.environ.get("FASTPARTICLES_THREADS", "").strip()
    if not text:
        return None
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        _bad_setting(f"FASTPARTICLES_THREADS={text!r}: must be a whole number of "
                     "threads, at least 1 (unset it for the default: the cores "
                     "available to the process)")
    return n


_THREADS = _threads_wanted()  # a bad value stops the import before anything is set
_wait_policy_default()
_NUMBA_FIRST = "numba" in sys.modules
if _NUMBA_FIRST:
    ENV_NOTES.append("numba was imported before fastparticles: the NUMBA_* variables "
                     "were read then (FASTPARTICLES_THREADS still applies, through "
                     "numba.set_num_threads)")
elif _THREADS is not None and not os.environ.get("NUMBA_NUM_THREADS"):
    # The pool itself, for every Python thread and for child processes.
    os.environ["NUMBA_NUM_THREADS"] = ENV_SET["NUMBA_NUM_THREADS"] = str(_THREADS)
#: OMP_WAIT_POLICY as the OpenMP runtime sees it (None: its own default).
WAIT_POLICY = os.environ.get("OMP_WAIT_POLICY")

import numba  # noqa: E402

from . import _cachelock  # noqa: E402

_cachelock.install()  # one writer at a time for the disk cache's index

if _THREADS is not None and "NUMBA_NUM_THREADS" not in ENV_SET:
    # The pool was sized by NUMBA_NUM_THREADS or by an earlier import of numba:
    # use part of it (for kernels launched from this Python thread).
    if _THREADS > numba.config.NUMBA_NUM_THREADS:
        _bad_setting(f"FASTPARTICLES_THREADS={_THREADS} is more than Numba's pool of "
                     f"{numba.config.NUMBA_NUM_THREADS} threads (NUMBA_NUM_THREADS); "
                     "lower it, or raise NUMBA_NUM_THREADS")
    numba.set_num_threads(_THREADS)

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


# -- the disk cache's key ----------------------------------------------------------
# Numba's disk cache checks the source file of the function it compiles (its
# time stamp and size), not the files of the functions compiled into it: a
# kernel of fused.py that calls collisions.corner would load its stale machine
# code from the cache after collisions.py changed.  So every cached kernel is
# named after a hash of the sources of the whole ``kernels`` package and of
# this file: any edit to any of them recompiles every kernel.  This costs
# users nothing (an installed package's files do not change) and a
# development checkout one full compile per kernel edit.
_KERNELS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "kernels")


def source_tag(kernels_dir=_KERNELS, jit_file=None):
    """A short hash of the sources every cached kernel is compiled from.

    Parameters
    ----------
    kernels_dir : str
        The ``kernels`` package directory: every ``*.py`` file in it, by
        name and content, in name order.
    jit_file : str, optional
        This module's source (default: ``_jit.py`` beside ``kernels_dir``).

    Returns
    -------
    str
        12 hex digits; ``"nosrc"`` when a source cannot be read (an install
        without sources: then nothing can change either).
    """
    if jit_file is None:
        jit_file = os.path.join(os.path.dirname(kernels_dir), "_jit.py")
    h = hashlib.sha1()
    try:
        names = sorted(n for n in os.listdir(kernels_dir) if n.endswith(".py"))
        for name, path in [("_jit.py", jit_file)] + [
                (n, os.path.join(kernels_dir, n)) for n in names]:
            with open(path, "rb") as f:
                data = f.read()
            h.update(f"{name}\0{len(data)}\0".encode())
            h.update(data)
    except OSError:
        return "nosrc"
    return h.hexdigest()[:12]


#: The tag in every cached kernel's name (:func:`source_tag` of this package).
TAG = source_tag()


def _clone(fn, suffix):
    # A copy of the function under another name: Numba keys its disk cache on
    # the qualified name, so a serial and a parallel dispatcher of one source
    # function would overwrite each other's cache entries.  The qualified name
    # also carries TAG (see source_tag); __name__ does not (it is what a
    # person or a test reads).
    g = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix,
                           fn.__defaults__, fn.__closure__)
    g.__qualname__ = f"{fn.__qualname__}{suffix}_{TAG}"
    g.__module__ = fn.__module__
    g.__doc__ = fn.__doc__
    g.__kwdefaults__ = fn.__kwdefaults__
    return g


def jit(fn):
    """A serial kernel, or a helper inlined into kernels (cached under a
    name that carries :data:`TAG`)."""
    return numba.njit(**OPTIONS)(_clone(fn, ""))


def inline(fn):
    """A per-element helper that takes arrays, inlined by Numba into its
    callers' IR (``inline="always"``).  A helper called once per particle
    with array arguments is otherwise a real call, with reference counting
    of every array argument at each call: ``kernels.implicit``'s PCG ran
    2.5x slower that way than with the same loops written inline."""
    return numba.njit(inline="always", **OPTIONS)(_clone(fn, ""))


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
