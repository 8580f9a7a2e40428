"""Compiled fixed-step chunks (``kernels.stepping``) against the
Python-driven steps (``plan.COMPILED = False``) on the bench cloth, for rk4
and verlet: the rows of docs/performance-springs.md, "Compiled stepping"
(``python -m bench.compiled_stepping`` interleaves the same comparison)."""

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
