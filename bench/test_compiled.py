"""Compiled fixed-step chunks (``kernels.stepping``) against the
Python-driven steps (``plan.COMPILED = False``) on the bench cloth, for rk4
and verlet: the rows of docs/performance-springs.md, "Compiled stepping"
(``python -m bench.compiled_stepping`` interleaves the same comparison); and
the compiled adaptive loop (``kernels.adaptive_loop``) against the Python one
for rk45 and dop853 on the N = 100 work-precision cloth."""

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
