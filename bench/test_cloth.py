"""Cloth (springs through the CSR gather) for each method, the two-pass Numba
baseline (``baseline_twopass``), and NumPy with bincount for the same cloth."""

import numpy as np
import pytest

import fastparticles as fp

from . import baseline_numpy, baseline_twopass, scenes
from .conftest import run_bench

Q = pytest.mark.quick
F = pytest.mark.full


def _steps(n):
    return max(2, min(50, 2 * 10**6 // n))


@pytest.mark.parametrize("n", [pytest.param(10**4, marks=Q), pytest.param(10**5, marks=F),
                               pytest.param(10**6, marks=F)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("method", fp.methods())
def test_cloth(benchmark, n, dtype, method):
    if method != "symplectic_euler" and n == 10**4 and dtype == np.float32:
        pytest.skip("quick tier: float32 cloth with symplectic_euler only")
    s = scenes.cloth(n, dtype)
    steps = _steps(n)

    def go():
        s.step(scenes.CLOTH_DT, n=steps, method=method)

    try:
        go()
    except (ValueError, TypeError, NotImplementedError) as exc:  # e.g. adaptive-only
        pytest.skip(f"{method} has no fixed-step path: {exc}")
    run_bench(benchmark, go, particles=s.n, steps=steps, rounds=3 if n >= 10**6 else 5,
              info=dict(scene="cloth", path="per-step", method=method,
                        dtype=np.dtype(dtype).name))


@pytest.mark.parametrize("n", [pytest.param(10**4, marks=Q), pytest.param(10**5, marks=F),
                               pytest.param(10**6, marks=F)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
def test_cloth_numpy(benchmark, n, dtype):
    b = baseline_numpy.Cloth(n, dtype)
    steps = max(1, _steps(n) // 5)
    run_bench(benchmark, lambda: b.step(steps), particles=b.n, steps=steps,
              rounds=3 if n >= 10**6 else 5,
              info=dict(scene="cloth", path="numpy", method="symplectic_euler",
                        dtype=np.dtype(dtype).name))


@pytest.mark.parametrize("n", [pytest.param(10**4, marks=Q), pytest.param(10**5, marks=F),
                               pytest.param(10**6, marks=F)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
def test_cloth_twopass(benchmark, n, dtype):
    """The straightforward two-pass parallel Numba kernel (``baseline_twopass``):
    the goal's reference, cloth N = 1e6 >= 1.5x this row in the same run."""
    b = baseline_twopass.Cloth(n, dtype)
    steps = _steps(n)
    run_bench(benchmark, lambda: b.step(steps), particles=b.n, steps=steps,
              rounds=3 if n >= 10**6 else 5,
              info=dict(scene="cloth", path="two-pass numba", method="symplectic_euler",
                        dtype=np.dtype(dtype).name))
