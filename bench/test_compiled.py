"""Compiled fixed-step chunks (``kernels.stepping``) against the
Python-driven steps (``plan.COMPILED = False``) on the bench cloth, for rk4
and verlet: the rows of docs/performance-springs.md, "Compiled stepping"
(``python -m bench.compiled_stepping`` interleaves the same comparison); and
the compiled adaptive loop (``kernels.adaptive_loop``) against the Python one
for rk45 and dop853 on the N = 100 work-precision cloth; and both loops
with a force field (rk4, dop853; 1e3 particles, one field and gravity)."""

import numba
import numpy as np
import pytest

from fastparticles import plan as fplan

from . import scenes
from .conftest import run_bench

Q = pytest.mark.quick
F = pytest.mark.full


@pytest.mark.parametrize("n", [pytest.param(10**4, marks=Q), pytest.param(10**5, marks=F)])
@pytest.mark.parametrize("path", ["compiled", "python"])
@pytest.mark.parametrize("method", ["rk4", "verlet"])
def test_cloth_compiled(benchmark, monkeypatch, n, path, method):
    monkeypatch.setattr(fplan, "COMPILED", path == "compiled")
    s = scenes.cloth(n)
    steps = max(4, min(100, 2 * 10**6 // n))
    run_bench(benchmark, lambda: s.step(scenes.CLOTH_DT, n=steps, method=method),
              particles=s.n, steps=steps, rounds=5,
              info=dict(scene="cloth", path=f"{path} steps", method=method,
                        dtype=np.dtype(np.float64).name))


@pytest.mark.parametrize("path", [pytest.param("compiled", marks=Q), pytest.param("python", marks=Q)])
@pytest.mark.parametrize("method", ["rk45", "dop853"])
def test_cloth_adaptive_compiled(benchmark, monkeypatch, path, method):
    """The compiled adaptive loop (``kernels.adaptive_loop``) against the
    Python-driven one on the work-precision cloth at N = 100 (10 x 10, pinned
    at two corners, no plane: planes keep the Python loop), 0.5 s at rtol =
    1e-8, atol = 1e-10, from the same start each round."""
    from fastparticles.scene import state_of
    from fastparticles.workprecision.problems import problems

    monkeypatch.setattr(fplan, "COMPILED", path == "compiled")
    p = {q.name: q for q in problems(n=100)}["cloth"]
    s = p.build()
    x0, v0 = s.x.copy(), s.v.copy()
    steps = []

    def run():
        s.x, s.v, s.t = x0, v0, 0.0
        state_of(s).h = None  # the same starting step each round
        steps.append(s.run(p.t_end, method=method, rtol=1e-8, atol=1e-10).steps)

    run()
    run_bench(benchmark, run, particles=s.n, steps=steps[0], rounds=5,
              info=dict(scene="workprecision cloth", path=f"{path} adaptive", method=method,
                        rtol=1e-8, atol=1e-10, dtype=np.dtype(np.float64).name))
    assert len(set(steps)) == 1  # every round took the same steps


@numba.njit
def _vortex(x, v, t):
    # A swirl about z that reads x, v and t (a user field, as fp.ForceField takes).
    return (-0.8 * x[1] - 0.05 * v[0], 0.8 * x[0] - 0.05 * v[1], 0.3 * np.sin(2.0 * t) - 0.1 * v[2])


def _field_scene(n=1000):
    import fastparticles as fp

    rng = np.random.default_rng(12)
    s = fp.Scene()
    s.add_particles(rng.normal(0.0, 1.0, (n, 3)), v=rng.normal(0.0, 0.2, (n, 3)),
                    mass=rng.uniform(0.5, 1.5, n))
    s.add(fp.Gravity((0.0, 0.0, -1.6)))
    s.add(fp.ForceField(_vortex))
    return s


@pytest.mark.parametrize("path", [pytest.param(p, marks=Q) for p in ("compiled", "python")])
@pytest.mark.parametrize("method", ["rk4", "dop853"])
def test_field_compiled(benchmark, monkeypatch, path, method):
    """Compiled chunks with a force field (``stepping.FIELDS``,
    ``adaptive_loop.FIELDS``) against the Python-driven steps: 1e3
    particles, one field and gravity; rk4 200 steps of 2e-3 s, dop853 4 s
    at rtol = 1e-11, atol = 1e-13, from the same start each round."""
    from fastparticles.scene import state_of

    monkeypatch.setattr(fplan, "COMPILED", path == "compiled")
    s = _field_scene()
    x0, v0 = s.x.copy(), s.v.copy()
    steps = []

    def run():
        s.x, s.v, s.t = x0, v0, 0.0
        state_of(s).h = None  # the same starting step each round
        if method == "rk4":
            s.step(2e-3, n=200, method=method)
            steps.append(200)
        else:
            steps.append(s.run(4.0, method=method, rtol=1e-11, atol=1e-13).steps)

    run()
    run_bench(benchmark, run, particles=s.n, steps=steps[0], rounds=5,
              info=dict(scene="field + gravity", path=f"{path} steps", method=method,
                        steps=steps[0], dtype=np.dtype(np.float64).name))
    assert len(set(steps)) == 1  # every round took the same steps
