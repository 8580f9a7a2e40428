"""The notes' derivative loop: clear forces, add each force, gather f/m."""

from .._jit import prange, twin


@twin
def clear(f):
    """Zero the force accumulator ``f`` (3, N)."""
    for i in prange(f.shape[1]):
        f[0, i] = 0
        f[1, i] = 0
        f[2, i] = 0


@twin
def gravity(mass, gx, gy, gz, f):
    """``f += m g``; mass (N,) [kg], g components [m/s^2], f (3, N) [N]."""
    for i in prange(f.shape[1]):
        m = mass[i]
        f[0, i] += m * gx
        f[1, i] += m * gy
        f[2, i] += m * gz


@twin
def drag(vs, k, f):
    """``f -= k v``; vs (3, N) [m/s], k [kg/s], f (3, N) [N]."""
    for i in prange(f.shape[1]):
        f[0, i] -= k * vs[0, i]
        f[1, i] -= k * vs[1, i]
        f[2, i] -= k * vs[2, i]


@twin
def spring_forces(xs, vs, a, b, ks, kd, rest, fs):
    """Force on end ``a`` of each spring, written to ``fs`` (3, M) [N].

    ``f_a = -[ks (L - r) + kd (ldot . l) / L] l / L`` with ``l = x_a - x_b``;
    zero where ``L = 0``.  Each spring writes only its own column, so the loop
    is safe to run in parallel; ``spring_gather`` then sums per particle.
    """
    for s in prange(a.shape[0]):
        i = a[s]
        j = b[s]
        lx = xs[0, i] - xs[0, j]
        ly = xs[1, i] - xs[1, j]
        lz = xs[2, i] - xs[2, j]
        length = (lx * lx + ly * ly + lz * lz) ** 0.5
        if length > 0:
            dvx = vs[0, i] - vs[0, j]
            dvy = vs[1, i] - vs[1, j]
            dvz = vs[2, i] - vs[2, j]
            mag = ks[s] * (length - rest[s]) + kd[s] * (dvx * lx + dvy * ly + dvz * lz) / length
            c = -mag / length
            fs[0, s] = c * lx
            fs[1, s] = c * ly
            fs[2, s] = c * lz
        else:
            fs[0, s] = 0
            fs[1, s] = 0
            fs[2, s] = 0


@twin
def spring_gather(fs, ptr, spring, sign, f):
    """``f_i += sum_k sign_k fs[:, spring_k]`` over particle i's CSR row.

    ``ptr`` (N+1,), ``spring`` and ``sign`` (2M,): the incidence list, in a
    fixed order, so the sums have the same bits for any thread count.
    """
    for i in prange(f.shape[1]):
        sx = f[0, i]
        sy = f[1, i]
        sz = f[2, i]
        for k in range(ptr[i], ptr[i + 1]):
            s = spring[k]
            c = sign[k]
            sx += c * fs[0, s]
            sy += c * fs[1, s]
            sz += c * fs[2, s]
        f[0, i] = sx
        f[1, i] = sy
        f[2, i] = sz


@twin(cache=False)
def field(xs, vs, t, fn, f):
    """``f_i += fn(x_i, v_i, t)`` for a user's @njit force field."""
    for i in prange(f.shape[1]):
        fx, fy, fz = fn(xs[:, i], vs[:, i], t)
        f[0, i] += fx
        f[1, i] += fy
        f[2, i] += fz


@twin
def accel(f, inv_mass, a):
    """Gather ``a = f / m`` as ``f * inv_mass`` (pinned: inv_mass = 0)."""
    for i in prange(f.shape[1]):
        w = inv_mass[i]
        a[0, i] = f[0, i] * w
        a[1, i] = f[1, i] * w
        a[2, i] = f[2, i] * w
