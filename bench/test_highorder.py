"""dop853 against rk45 and scipy's DOP853 (handed the same Numba derivative)
on the bench cloth to the same time at a tight tolerance; pefrl against
verlet and rk4 at one fixed step on the undamped cloth.  Rates as
particle-steps per second of each method's own steps; the work-precision
benchmark (``fastparticles bench work-precision``) is the error-against-time
comparison."""

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods
from fastparticles.scene import state_of

from . import scenes
from .conftest import run_bench

T_END = 0.02
RTOL, ATOL = 1e-9, 1e-12


def _scipy_run(n):
    from scipy.integrate import solve_ivp

    s = scenes.cloth(n)
    system, st = methods.ParticleSystem(s.plan(), state_of(s).f), state_of(s)
    y0 = np.empty((6, s.n))
    system.pack(st, y0)
    dy = np.empty_like(y0)

    def F(t, y):
        system.rhs(t, y.reshape(6, -1), dy)
        return dy.ravel().copy()

    # no planes for scipy: the cloth starts above the ground and T_END is short
    return lambda: solve_ivp(F, (0.0, T_END), y0.ravel(), method="DOP853", rtol=RTOL,
                             atol=ATOL)


@pytest.mark.parametrize("n", [pytest.param(10**3, marks=pytest.mark.quick),
                               pytest.param(10**5, marks=pytest.mark.full)])
@pytest.mark.parametrize("method", ["dop853", "rk45", "scipy-DOP853"])
def test_cloth_tight_tolerance(benchmark, n, method):
    steps = {}
    if method.startswith("scipy"):
        go_scipy = _scipy_run(n)

        def go():
            steps["n"] = go_scipy().t.size - 1
    else:
        s = scenes.cloth(n)
        s.step(1e-4, method=method)  # the plan built before the timing

        def go():
            # a fresh starting step each call, as scipy chooses one
            state_of(s).h = None
            steps["n"] = s.run(s.t + T_END, method=method, rtol=RTOL, atol=ATOL).steps
    go()
    run_bench(benchmark, go, particles=n, steps=steps["n"], rounds=3,
              info=dict(scene="cloth", path="adaptive", method=method, rtol=RTOL, atol=ATOL,
                        t_end=T_END, accepted_steps=steps["n"]))


@pytest.mark.parametrize("n", [pytest.param(10**4, marks=pytest.mark.quick),
                               pytest.param(10**6, marks=pytest.mark.full)])
@pytest.mark.parametrize("method", ["pefrl", "verlet", "rk4"])
def test_conservative_cloth_fixed_step(benchmark, n, method):
    x, structural, shear, corners = scenes.cloth_arrays(n)
    s = fp.Scene()
    s.add_particles(x, mass=0.01)
    s.add(fp.Springs(structural, ks=scenes.CLOTH_SPRINGS[0][0], kd=0.0))
    s.add(fp.Gravity(scenes.G))
    s.pin(corners[:2])
    dt = 0.5 * s.stable_dt("verlet")
    steps = 10

    def go():
        s.step(dt, n=steps, method=method)

    run_bench(benchmark, go, particles=n, steps=steps, rounds=5,
              info=dict(scene="cloth-undamped", path="method", method=method, dt=dt))
