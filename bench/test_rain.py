"""Rain and gravity-only: independent particles (time-fused and per step),
with the NumPy baseline of the same scenes."""

import numpy as np
import pytest

from . import baseline_numpy, scenes
from .conftest import run_bench

Q = pytest.mark.quick
F = pytest.mark.full
SIZES = [pytest.param(10**4, marks=Q), pytest.param(10**5, marks=Q),
         pytest.param(10**6, marks=F), pytest.param(10**7, marks=F)]
DTYPES = [np.float64, np.float32]
FRAME = 100  # steps per call of the time-fused path (one recorded frame)


def _rounds(n):
    return 3 if n >= 10**7 else 5


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("dtype", DTYPES, ids=["f64", "f32"])
@pytest.mark.parametrize("method", ["euler", "symplectic_euler"])
def test_rain_fused(benchmark, n, dtype, method):
    s = scenes.rain(n, dtype)
    assert s.plan(method).stages[-1] == f"fused_{method}"
    run_bench(benchmark, lambda: s.step(scenes.RAIN_DT, n=FRAME, method=method),
              particles=n, steps=FRAME, rounds=_rounds(n),
              info=dict(scene="rain", path="time-fused", method=method,
                        dtype=np.dtype(dtype).name))


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("dtype", DTYPES, ids=["f64", "f32"])
@pytest.mark.parametrize("scene", ["rain", "gravity_only"])
def test_per_step(benchmark, n, dtype, scene):
    """One step per call: the kernel reads x, v, m, 1/m and writes x, v once
    (14 values per particle-step), so memory bandwidth bounds it."""
    s = getattr(scenes, scene)(n, dtype)
    steps = 10

    def go():
        for _ in range(steps):
            s.step(scenes.RAIN_DT, n=1, method="euler")

    # More rounds than elsewhere: a step is short, and a round in which the
    # other core is taken shows as a stall; the minimum is what is reported.
    run_bench(benchmark, go, particles=n, steps=steps, rounds=2 * _rounds(n),
              traffic=14 * np.dtype(dtype).itemsize,
              info=dict(scene=scene, path="per-step", method="euler",
                        dtype=np.dtype(dtype).name))


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("dtype", DTYPES, ids=["f64", "f32"])
def test_gravity_only_fused(benchmark, n, dtype):
    s = scenes.gravity_only(n, dtype)
    run_bench(benchmark, lambda: s.step(scenes.RAIN_DT, n=FRAME, method="euler"),
              particles=n, steps=FRAME, rounds=_rounds(n),
              info=dict(scene="gravity_only", path="time-fused", method="euler",
                        dtype=np.dtype(dtype).name))


@pytest.mark.parametrize("n", [pytest.param(10**4, marks=Q), pytest.param(10**6, marks=F)])
def test_rain_landed_fused(benchmark, n):
    """Every particle resting on the ground: the collision pass runs every
    step for every block (the worst case of the fused kernel)."""
    s = scenes.rain(n, landed=True)
    run_bench(benchmark, lambda: s.step(scenes.RAIN_DT, n=FRAME, method="euler"),
              particles=n, steps=FRAME, rounds=5,
              info=dict(scene="rain_landed", path="time-fused", method="euler", dtype="float64"))


# -- the NumPy baseline ----------------------------------------------------------

@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("dtype", DTYPES, ids=["f64", "f32"])
@pytest.mark.parametrize("scene", ["rain", "gravity_only", "rain_landed"])
def test_numpy(benchmark, n, dtype, scene):
    kw = dict(rain={}, gravity_only=dict(drag=False, plane=False),
              rain_landed=dict(landed=True))[scene]
    b = baseline_numpy.Rain(n, dtype, **kw)
    steps = max(1, min(20, 10**7 // n))
    run_bench(benchmark, lambda: b.step(steps), particles=n, steps=steps, rounds=_rounds(n),
              info=dict(scene=scene, path="numpy", method="euler", dtype=np.dtype(dtype).name))
