"""Blow-up guard: one pass over the (3, N) state that finds its scale and
whether it is finite, optionally copying it to a snapshot in the same pass.

The blow-up guard (``guard.Guard``, through ``Plan.free_run_guarded``) calls these every K steps.  Each
pass reads x and v once (and, with the copy, writes the snapshot once), so
its cost is that of one memory pass over 6 values per particle (12 with the
copy), taken once per K steps.

Results are maxima and counts, which do not depend on the order in which
blocks are combined, so the serial and parallel copies give the same values
for any thread count.  The per-block results go to ``out`` (one row per
block, written only by that block's iteration) and are combined serially.
"""

import numpy as np

from .._jit import jit, prange, twin
from .fused import explicit_free as _free

#: Particles per block of the reduction.
BLOCK = 4096


def blocks(n):
    """Rows the ``out`` work array needs for ``n`` particles."""
    return max(1, (n + BLOCK - 1) // BLOCK)


@jit
def _combine(out, nb):
    """Maxima and the total count over the per-block rows, in block order."""
    mx = 0.0
    mv = 0.0
    bad = 0
    for b in range(nb):
        mx = out[b, 0] if out[b, 0] > mx else mx
        mv = out[b, 1] if out[b, 1] > mv else mv
        bad += int(out[b, 2])
    return mx, mv, bad


#: |x| as a bit pattern: the sign bit masked off.  For IEEE floats the
#: pattern of |x| grows with |x|, and inf's pattern is below every NaN's, so
#: an integer maximum finds max|x| and whether anything is non-finite.
_MASK64 = np.uint64(0x7FFFFFFFFFFFFFFF)
_INF64 = np.uint64(0x7FF0000000000000)
_MASK32 = np.uint32(0x7FFFFFFF)
_INF32 = np.uint32(0x7F800000)


@jit
def _umax(B, mask):
    # m has B's type (mask ^ mask): an int64 start would turn the uint maximum
    # into float64 arithmetic.
    m = mask ^ mask
    for i in range(B.shape[0]):
        m = max(m, B[i] & mask)
    return m


@jit
def _bits(X):
    """(max |x| bit pattern, inf's pattern) of a float row, both uint64."""
    if X.itemsize == 8:
        return np.uint64(_umax(X.view(np.uint64), _MASK64)), _INF64
    return np.uint64(_umax(X.view(np.uint32), _MASK32)), np.uint64(_INF32)


@jit
def _float(m, like):
    """The float of ``like``'s dtype whose bit pattern is ``m``, as float64."""
    if like.itemsize == 8:
        b = np.empty(1, np.uint64)
        b[0] = m
        return np.float64(b.view(np.float64)[0])
    b32 = np.empty(1, np.uint32)
    b32[0] = np.uint32(m)
    return np.float64(b32.view(np.float32)[0])


@jit
def _scan_rows_exact(X, Y, Z, VX, VY, VZ):
    """:func:`_scan_rows` of a slice holding a NaN or inf (the slow path)."""
    mx = 0.0
    mv = 0.0
    bad = 0
    for i in range(X.shape[0]):
        ax = max(abs(X[i]), abs(Y[i]), abs(Z[i]))
        av = max(abs(VX[i]), abs(VY[i]), abs(VZ[i]))
        # x * 0 is 0 for finite x and NaN for NaN or inf.
        z = X[i] * 0 + Y[i] * 0 + Z[i] * 0 + VX[i] * 0 + VY[i] * 0 + VZ[i] * 0
        bad += z != 0
        # A NaN compares false, so NaNs drop out of the maxima.
        mx = ax if ax > mx else mx
        mv = av if av > mv else mv
    return mx, mv, bad


@jit
def _scan_rows(X, Y, Z, VX, VY, VZ):
    """:func:`scan` of one slice, as (N,) rows (range(0, n) over row views so
    that LLVM vectorises, as in ``kernels.fused``).

    The maxima are integer maxima of the |x| bit patterns, which vectorise
    (a float maximum does not without fastmath, which would make the NaN test
    lie): one pass per row, about 5x faster than a float loop.  A slice whose
    maximum pattern is inf's or above holds a NaN or inf, and is scanned again
    by the exact float loop, which counts the bad particles.
    """
    mx, inf = _bits(X)
    mx = max(mx, _bits(Y)[0], _bits(Z)[0])
    mv = max(_bits(VX)[0], _bits(VY)[0], _bits(VZ)[0])
    if mx >= inf or mv >= inf:
        return _scan_rows_exact(X, Y, Z, VX, VY, VZ)
    return _float(mx, X), _float(mv, X), 0


@jit
def _copy_row(A, B):
    for i in range(A.shape[0]):
        B[i] = A[i]


@jit
def _rows(xs, vs, lo, hi):
    """The six (N,) rows of particles ``lo:hi`` of x and v (views)."""
    return xs[0, lo:hi], xs[1, lo:hi], xs[2, lo:hi], vs[0, lo:hi], vs[1, lo:hi], vs[2, lo:hi]


@jit
def _copy_rows(X, Y, Z, VX, VY, VZ, sx, sv, lo, hi):
    """The rows into the snapshot's particles ``lo:hi``."""
    _copy_row(X, sx[0, lo:hi])
    _copy_row(Y, sx[1, lo:hi])
    _copy_row(Z, sx[2, lo:hi])
    _copy_row(VX, sv[0, lo:hi])
    _copy_row(VY, sv[1, lo:hi])
    _copy_row(VZ, sv[2, lo:hi])


@jit
def _put(out, b, mx, mv, bad):
    """Block b's scan result into its row of ``out``."""
    out[b, 0] = mx
    out[b, 1] = mv
    out[b, 2] = bad


@twin
def scan(xs, vs, out):
    """Scale and finiteness of the state.

    Parameters
    ----------
    xs, vs : ndarray, shape (3, N)
        Positions [m] and velocities [m/s] (structure of arrays; a column
        slice of the state is fine).
    out : ndarray of float64, shape (B, 3), B >= ceil(N / BLOCK)
        Work array: per block max |x|, max |v| and the count of particles
        with a non-finite component.

    Returns
    -------
    xmax : float
        Largest |component| of x [m] (NaN ignored, inf counted).
    vmax : float
        Largest |component| of v [m/s] (NaN ignored, inf counted).
    bad : int
        Number of particles with a NaN or infinite component.
    """
    n = xs.shape[1]
    nb = (n + BLOCK - 1) // BLOCK
    for b in prange(nb):
        lo = b * BLOCK
        hi = min(lo + BLOCK, n)
        X, Y, Z, VX, VY, VZ = _rows(xs, vs, lo, hi)
        mx, mv, bad = _scan_rows(X, Y, Z, VX, VY, VZ)
        _put(out, b, mx, mv, bad)
    return _combine(out, nb)


@twin
def scan_copy(xs, vs, sx, sv, out):
    """:func:`scan`, and copy the state to the snapshot ``sx, sv`` (3, N)
    in the same pass."""
    n = xs.shape[1]
    nb = (n + BLOCK - 1) // BLOCK
    for b in prange(nb):
        lo = b * BLOCK
        hi = min(lo + BLOCK, n)
        X, Y, Z, VX, VY, VZ = _rows(xs, vs, lo, hi)
        # Copy, then scan the block while it is in L1.
        _copy_rows(X, Y, Z, VX, VY, VZ, sx, sv, lo, hi)
        mx, mv, bad = _scan_rows(X, Y, Z, VX, VY, VZ)
        _put(out, b, mx, mv, bad)
    return _combine(out, nb)


_free_serial = _free.serial


@twin
def fused_guarded(xs, vs, sx, sv, mass, inv_mass, grav_drag, planes, v_rest, dt, n_steps,
                  symplectic, slice_size, out0, out1):
    """The time-fused explicit step (``kernels.fused.explicit_free``, called
    unchanged) on slices of ``slice_size`` particles, each slice copied to the
    snapshot ``sx, sv`` and scanned before and scanned after its steps by the
    same thread while it is in cache.  One launch; slices are independent
    (the fused path is only taken when particles are).

    ``out0``/``out1`` (S, 3) float64 work rows, S >= number of slices.
    Returns ``(xmax0, vmax0, bad0, xmax1, vmax1, bad1)``: :func:`scan` of
    the state before and after.  Other arguments as for ``explicit_free``.
    """
    n = xs.shape[1]
    ns = (n + slice_size - 1) // slice_size
    for s in prange(ns):
        lo = s * slice_size
        hi = min(lo + slice_size, n)
        X, Y, Z, VX, VY, VZ = _rows(xs, vs, lo, hi)
        mx, mv, bad = _scan_rows(X, Y, Z, VX, VY, VZ)
        _copy_rows(X, Y, Z, VX, VY, VZ, sx, sv, lo, hi)
        _put(out0, s, mx, mv, bad)
        _free_serial(X, Y, Z, VX, VY, VZ, mass[lo:hi], inv_mass[lo:hi], grav_drag, planes,
                     v_rest, dt, n_steps, symplectic)
        mx, mv, bad = _scan_rows(X, Y, Z, VX, VY, VZ)
        _put(out1, s, mx, mv, bad)
    a = _combine(out0, ns)
    b = _combine(out1, ns)
    return a[0], a[1], a[2], b[0], b[1], b[2]

