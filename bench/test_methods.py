"""Rain through every registered method (methods without a fused kernel run
the generic derivative path)."""

import numpy as np
import pytest

import fastparticles as fp

from . import scenes
from .conftest import run_bench


@pytest.mark.parametrize("n", [pytest.param(10**4, marks=pytest.mark.quick),
                               pytest.param(10**6, marks=pytest.mark.full)])
@pytest.mark.parametrize("method", fp.methods())
def test_rain_method(benchmark, n, method):
    s = scenes.rain(n)
    steps = 20

    def go():
        s.step(scenes.RAIN_DT, n=steps, method=method)

    try:
        go()
    except (ValueError, TypeError, NotImplementedError) as exc:
        pytest.skip(f"{method} has no fixed-step path: {exc}")
    run_bench(benchmark, go, particles=n, steps=steps, rounds=5,
              info=dict(scene="rain", path="method", method=method, dtype="float64",
                        fused=s.plan(method).stages[-1].startswith("fused")))
