"""Vector updates on flattened state arrays."""

from .._jit import prange, twin


@twin
def axpy(alpha, x, y):
    """``y += alpha * x`` for 1-D arrays of one length."""
    for i in prange(y.shape[0]):
        y[i] += alpha * x[i]
