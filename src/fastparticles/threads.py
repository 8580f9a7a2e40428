"""How many threads the parallel kernels use, and how waiting threads wait.

The defaults, and the environment variables that change them, are described
in ``docs/threads.md``; ``fastparticles info`` prints what is in use.
"""

from __future__ import annotations

import operator
import os
from typing import Any

import numba

from . import _jit

__all__ = ["set_threads", "get_threads", "thread_info", "report_line"]


def get_threads() -> int:
    """The number of threads a parallel kernel launched from this thread uses.

    Returns
    -------
    int
        ``numba.get_num_threads()``.
    """
    return numba.get_num_threads()


def set_threads(n: int) -> int:
    """Set how many threads the parallel kernels use (from this thread on).

    Results do not depend on it: every parallel loop writes only its own
    index.  Like ``numba.set_num_threads``, which it wraps, the setting holds
    for kernels launched from the calling Python thread.

    Parameters
    ----------
    n : int
        Threads, ``1 <= n <= numba.config.NUMBA_NUM_THREADS`` (the size of
        Numba's thread pool, fixed when Numba loads: the cores available to
        the process unless ``NUMBA_NUM_THREADS`` is set).

    Returns
    -------
    int
        The previous count, so that it can be restored.

    Raises
    ------
    TypeError
        If ``n`` is not an integer.
    ValueError
        If ``n`` is outside ``1 .. NUMBA_NUM_THREADS``.
    """
    if isinstance(n, bool):
        raise TypeError("set_threads: n must be an integer, got bool")
    try:
        n = operator.index(n)
    except TypeError:
        raise TypeError(f"set_threads: n must be an integer, got {type(n).__name__}") from None
    pool = numba.config.NUMBA_NUM_THREADS
    if not 1 <= n <= pool:
        raise ValueError(f"set_threads: n={n} is outside 1..{pool} (Numba's thread pool, "
                         "NUMBA_NUM_THREADS; set that variable before fastparticles is "
                         "imported for a larger pool)")
    old = numba.get_num_threads()
    numba.set_num_threads(n)
    return old


def _layer():
    # The layer is chosen at the first parallel launch; launch a one-element
    # kernel so the answer is the layer the kernels will use.
    from .kernels.linalg import axpy
    import numpy as np

    axpy.parallel(1.0, np.zeros(1), np.zeros(1))
    return numba.threading_layer()


def thread_info() -> dict[str, Any]:
    """What the parallel kernels run on, and where each setting came from.

    Returns
    -------
    dict
        ``threads`` (int, ``numba.get_num_threads()``), ``pool`` (int,
        ``NUMBA_NUM_THREADS``), ``cores`` (int, cores available to the
        process), ``layer`` (str, the threading layer in use),
        ``layer_requested`` (str), ``wait_policy`` (str, ``OMP_WAIT_POLICY``
        as the OpenMP runtime saw it, or ``"unset"``), ``set_by_fastparticles``
        (dict of the variables fastparticles filled in) and ``notes`` (list
        of str: settings that came too late to take effect).
    """
    layer = _layer()
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return dict(threads=numba.get_num_threads(), pool=numba.config.NUMBA_NUM_THREADS,
                cores=cores, layer=layer, layer_requested=numba.config.THREADING_LAYER,
                wait_policy=_jit.WAIT_POLICY or "unset",
                set_by_fastparticles=dict(_jit.ENV_SET), notes=list(_jit.ENV_NOTES))


def report_line() -> str:
    """One line for a run report: thread count, layer, how to change it."""
    layer = _layer()
    wait = f", OMP_WAIT_POLICY={_jit.WAIT_POLICY}" if layer == "omp" and _jit.WAIT_POLICY else ""
    return (f"threads            {numba.get_num_threads()} ({layer} layer{wait}; "
            "set NUMBA_NUM_THREADS or FASTPARTICLES_THREADS to change)")
