"""Time-fused explicit steps for particles that no force couples.

With only gravity, drag and planes, each particle's run of ``n`` steps is
independent of every other particle's, so it is done in registers: one read
and one write of x and v per call instead of per step.  The arithmetic is the
generic path's, operation for operation, so the results are the same bits
(tests/test_fused.py).
"""

from .._jit import prange, twin
from .collisions import collide_all


@twin
def explicit_free(xs, vs, mass, inv_mass, gx, gy, gz, k, pp, pn, kr, mu, v_rest,
                  dt, n_steps, symplectic):
    """Advance every free particle ``n_steps`` steps of size ``dt``.

    Forward Euler (``symplectic=False``): ``x += dt v; v += dt a``, both from
    the start-of-step state.  Symplectic Euler: ``v += dt a; x += dt v``.
    ``a = (m g - k v) / m``; then the planes, as in ``collisions.planes``.
    Pinned particles (inv_mass = 0, v = 0) do not move and are skipped.
    """
    n_planes = pp.shape[0]
    for i in prange(xs.shape[1]):
        w = inv_mass[i]
        if w == 0:
            continue
        m = mass[i]
        x = xs[0, i]
        y = xs[1, i]
        z = xs[2, i]
        vx = vs[0, i]
        vy = vs[1, i]
        vz = vs[2, i]
        for _ in range(n_steps):
            ax = (m * gx - k * vx) * w
            ay = (m * gy - k * vy) * w
            az = (m * gz - k * vz) * w
            if symplectic:
                vx += dt * ax
                vy += dt * ay
                vz += dt * az
                x += dt * vx
                y += dt * vy
                z += dt * vz
            else:
                x += dt * vx
                y += dt * vy
                z += dt * vz
                vx += dt * ax
                vy += dt * ay
                vz += dt * az
            if n_planes:
                x, y, z, vx, vy, vz = collide_all(x, y, z, vx, vy, vz, pp, pn, kr, mu, v_rest)
        xs[0, i] = x
        xs[1, i] = y
        xs[2, i] = z
        vs[0, i] = vx
        vs[1, i] = vy
        vs[2, i] = vz
