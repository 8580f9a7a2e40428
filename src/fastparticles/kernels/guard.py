"""Blow-up guard: one pass over the (3, N) state that finds its scale and
whether it is finite, optionally copying it to a snapshot in the same pass.

The integrators (``integrators.Guard``) call these every K steps.  Each
pass reads x and v once (and, with the copy, writes the snapshot once), so
its cost is that of one memory pass over 6 values per particle (12 with the
copy), taken once per K steps.

Results are maxima and counts, which do not depend on the order in which
blocks are combined, so the serial and parallel copies give the same values
for any thread count.  The per-block results go to ``out`` (one row per
block, written only by that block's iteration) and are combined serially.
"""

from .._jit import jit, prange, twin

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
        X = xs[0, lo:hi]
        Y = xs[1, lo:hi]
        Z = xs[2, lo:hi]
        VX = vs[0, lo:hi]
        VY = vs[1, lo:hi]
        VZ = vs[2, lo:hi]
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
        out[b, 0] = mx
        out[b, 1] = mv
        out[b, 2] = bad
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
        X = xs[0, lo:hi]
        Y = xs[1, lo:hi]
        Z = xs[2, lo:hi]
        VX = vs[0, lo:hi]
        VY = vs[1, lo:hi]
        VZ = vs[2, lo:hi]
        SX = sx[0, lo:hi]
        SY = sx[1, lo:hi]
        SZ = sx[2, lo:hi]
        SVX = sv[0, lo:hi]
        SVY = sv[1, lo:hi]
        SVZ = sv[2, lo:hi]
        mx = 0.0
        mv = 0.0
        bad = 0
        for i in range(X.shape[0]):
            x = X[i]
            y = Y[i]
            zz = Z[i]
            vx = VX[i]
            vy = VY[i]
            vz = VZ[i]
            SX[i] = x
            SY[i] = y
            SZ[i] = zz
            SVX[i] = vx
            SVY[i] = vy
            SVZ[i] = vz
            ax = max(abs(x), abs(y), abs(zz))
            av = max(abs(vx), abs(vy), abs(vz))
            z = x * 0 + y * 0 + zz * 0 + vx * 0 + vy * 0 + vz * 0
            bad += z != 0
            mx = ax if ax > mx else mx
            mv = av if av > mv else mv
        out[b, 0] = mx
        out[b, 1] = mv
        out[b, 2] = bad
    return _combine(out, nb)
