"""STREAM-style triad ``a = b + s c``: this machine's memory bandwidth, the
bound that a per-step kernel is compared with."""

import time

import numba
import numpy as np


@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy", boundscheck=False)
def _triad(a, b, c, s):
    for i in numba.prange(a.shape[0]):
        a[i] = b[i] + s * c[i]


def bandwidth(n=20_000_000, repeats=10):
    """Best triad bandwidth [bytes/s] over ``repeats``, STREAM's counting:
    24 bytes per element (read b and c, write a; write-allocate not
    counted).  20 M float64 elements: 480 MB, far beyond the caches."""
    a = np.zeros(n)
    b = np.ones(n)
    c = np.full(n, 2.0)
    _triad(a, b, c, 3.0)
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        _triad(a, b, c, 3.0)
        best = min(best, time.perf_counter() - t)
    return 24 * n / best


if __name__ == "__main__":
    print(f"triad {bandwidth() / 1e9:.2f} GB/s on {numba.get_num_threads()} threads")
