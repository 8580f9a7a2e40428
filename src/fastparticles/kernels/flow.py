"""Flow fields for tracers: the velocity of massless particles."""

from .._jit import prange, twin


@twin(cache=False)
def velocity(xs, t, fn, out):
    """``out[:, i] = fn(x_i, t)`` for a user's @njit flow field ``fn``;
    xs, out (3, N) [m], [m/s]; t [s]."""
    for i in prange(xs.shape[1]):
        gx, gy, gz = fn(xs[:, i], t)
        out[0, i] = gx
        out[1, i] = gy
        out[2, i] = gz
