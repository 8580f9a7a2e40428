"""Scenes whose final state is stored bit for bit in ``data/golden_bits.npz``.

The stored arrays were made by the code before the redesign of the package
layout; ``test_golden_bits`` checks that every later version gives the same
bits.  Regenerate only for a deliberate change of results, with
``python tests/golden.py`` (and say why in the commit).  Parameters differ
from every default on purpose.
"""

import os

import numba
import numpy as np

import fastparticles as fp
from fastparticles import builders

HERE = os.path.dirname(os.path.abspath(__file__))
PATH = os.path.join(HERE, "data", "golden_bits.npz")


@numba.njit
def _poly_field(x, v, t):
    # No transcendental functions: libm differences must not enter the bits.
    return (0.01 * x[1] - 0.002 * v[0], -0.01 * x[0], 0.003 * t)


@numba.njit
def _swirl(x, t):
    return (-x[1] + 0.1 * t, x[0], 0.05 * x[2])


def _rain(dtype):
    rng = np.random.default_rng(7)
    x = rng.random((600, 3))
    x[:, 2] = 0.05 + 0.3 * x[:, 2]
    v = rng.normal(0.0, 0.4, (600, 3))
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, v=v, mass=rng.uniform(0.5, 2.0, 600))
    s.add(fp.Gravity((0.3, -0.2, -7.5)))
    s.add(fp.Drag(k=0.07))
    s.add(fp.Plane(point=(0.0, 0.0, 0.01), normal=(0.0, 0.0, 1.0), restitution=0.35,
                   friction=0.15))
    return s


def _cloth(dtype, plane=True, kd=0.03, drag=True, field=False):
    x, structural, shear, corners = builders.cloth((14, 12), spacing=0.03, origin=(0.1, 0.2, 0.4))
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, mass=0.02)
    s.add(fp.Springs(structural, ks=150.0, kd=kd))
    s.add(fp.Springs(shear, ks=40.0, kd=kd / 2))
    s.pin(corners[:2])
    s.add(fp.Gravity((0.0, 0.0, -9.0)))
    if drag:
        s.add(fp.Drag(k=0.0007))
    if plane:
        s.add(fp.Plane(point=(0.0, 0.0, 0.2), normal=(0.0, 0.0, 1.0), restitution=0.2,
                       friction=0.3))
    if field:
        s.add(fp.ForceField(_poly_field))
    return s


def _state(s):
    return np.concatenate([s.x.ravel(), s.v.ravel(), [s.t]]).astype(np.float64)


def cases():
    """name -> a function returning the final state as one float64 vector."""
    out = {}
    for dt_name, dtype in (("f64", np.float64), ("f32", np.float32)):
        def rain_euler(dtype=dtype):
            s = _rain(dtype)
            s.step(2e-3, n=250, method="euler")
            return _state(s)

        def rain_symplectic(dtype=dtype):
            s = _rain(dtype)
            s.run(0.4, dt=2e-3, method="symplectic_euler", record_every=30)
            return _state(s)

        out[f"rain_euler_{dt_name}"] = rain_euler
        out[f"rain_symplectic_{dt_name}"] = rain_symplectic

    def cloth_method(method, n=120, dt=2e-4, **kw):
        def f():
            s = _cloth(np.float64, **kw)
            s.step(dt, n=n, method=method)
            return _state(s)
        return f

    out["cloth_symplectic"] = cloth_method("symplectic_euler")
    out["cloth_symplectic_field"] = cloth_method("symplectic_euler", field=True)
    out["cloth_euler_field"] = cloth_method("euler", n=40, dt=5e-5, plane=False, field=True)
    out["cloth_midpoint"] = cloth_method("midpoint", plane=False)
    out["cloth_rk4"] = cloth_method("rk4", plane=False)
    out["cloth_verlet_undamped"] = cloth_method("verlet", plane=False, kd=0.0, drag=False)
    out["cloth_verlet_damped"] = cloth_method("verlet")
    out["cloth_implicit"] = cloth_method("implicit_euler", n=30, dt=2e-3)

    def cloth_rk45():
        s = _cloth(np.float64, plane=False)
        s.run(0.05, dt=1e-3, method="rk45", rtol=3e-7, atol=2e-10, record_every=10)
        return _state(s)

    def tracers_rk4():
        rng = np.random.default_rng(3)
        tr = fp.Tracers(rng.random((200, 3)), field=_swirl)
        tr.step(0.01, n=80, method="rk4")
        return np.concatenate([np.asarray(tr.x, np.float64).ravel(), [tr.t]])

    out["cloth_rk45"] = cloth_rk45
    out["tracers_rk4"] = tracers_rk4
    return out


if __name__ == "__main__":
    np.savez_compressed(PATH, **{name: fn() for name, fn in cases().items()})
    print("wrote", PATH)
