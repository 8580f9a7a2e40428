"""The blow-up guard's cost: rain (gravity, drag, a plane), N = 1e6,
forward Euler, time-fused, 100 steps per call, with the guard on (the
default ``check_every``) and off (``check_every=0``).  The budget is 5%.

On this path the guard runs the fused kernel itself
(``kernels.guard.fused_guarded``, one launch): per slice of 2^14 particles
(L2-sized) one thread scans and copies the slice to the snapshot, steps it,
and scans it again, so the guard's passes read cached data and only the
snapshot writes reach memory.  ``test_guard_overhead`` interleaves on and
off call by call (the fairest comparison on a shared machine; minimum
times).  ``test_guard_passes`` times whole-array passes (scan_copy + scan,
what the other paths pay per call) alone.
"""

import numpy as np
import pytest

from fastparticles import methods
from fastparticles.kernels import guard as kguard
from fastparticles.scene import state_of

from . import scenes
from .conftest import run_bench

FRAME = 100
SIZES = [pytest.param(10**4, marks=pytest.mark.quick), pytest.param(10**6)]


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("guard", ["on", "off"])
def test_guard_rain(benchmark, n, guard):
    s = scenes.rain(n)
    every = methods.CHECK_EVERY if guard == "on" else 0
    assert s.plan("euler").stages[-1] == "fused_euler"
    run_bench(benchmark, lambda: s.step(scenes.RAIN_DT, n=FRAME, method="euler",
                                        check_every=every),
              particles=n, steps=FRAME, rounds=7,
              info=dict(scene="rain", path="time-fused", method="euler", dtype="float64",
                        guard=guard, check_every=every))


@pytest.mark.parametrize("n", SIZES)
def test_guard_passes(benchmark, n):
    """The guard's own passes for one call of the fused path."""
    s = scenes.rain(n)
    st = state_of(s)
    sx, sv = np.empty_like(st.xs), np.empty_like(st.vs)
    out = np.zeros((kguard.blocks(n), 3))
    scan_copy, scan = kguard.scan_copy.pick(n), kguard.scan.pick(n)

    def go():
        scan_copy(st.xs, st.vs, sx, sv, out)
        scan(st.xs, st.vs, out)

    run_bench(benchmark, go, particles=n, steps=1, rounds=20,
              traffic=18 * 8, info=dict(scene="rain", path="guard passes", dtype="float64"))


@pytest.mark.parametrize("n", SIZES)
def test_guard_overhead(benchmark, n):
    """Guard on and off interleaved call by call (the fairest comparison on a
    shared machine): ``extra_info["overhead"]`` is min(on) / min(off) - 1."""
    import time

    on, off = scenes.rain(n), scenes.rain(n)
    go_on = lambda: on.step(scenes.RAIN_DT, n=FRAME, method="euler")  # noqa: E731
    go_off = lambda: off.step(scenes.RAIN_DT, n=FRAME, method="euler", check_every=0)  # noqa: E731
    go_on(), go_off()
    t_on, t_off = [], []
    for _ in range(15 if n >= 10**6 else 50):
        for fn, acc in ((go_on, t_on), (go_off, t_off)):
            t = time.perf_counter()
            fn()
            acc.append(time.perf_counter() - t)
    assert np.array_equal(on.x, off.x) and np.array_equal(on.v, off.v)
    run_bench(benchmark, go_on, particles=n, steps=FRAME, rounds=3,
              info=dict(scene="rain", path="time-fused", method="euler", dtype="float64",
                        guard="on"))
    benchmark.extra_info.update(min_on_s=min(t_on), min_off_s=min(t_off),
                                overhead=min(t_on) / min(t_off) - 1)
    print(f"\nN={n}: guard on {min(t_on) * 1e3:.2f} ms, off {min(t_off) * 1e3:.2f} ms, "
          f"overhead {100 * (min(t_on) / min(t_off) - 1):+.1f}%")
