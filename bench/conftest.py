"""Shared pieces of the benchmark suite.

Tiers: ``-m quick`` is the CI smoke test (small sizes, well under a minute);
without ``-m`` the full suite runs.  Each benchmark stores in ``extra_info``
the scene, N, method, dtype, ``particle_steps_per_s`` and, where a kernel's
memory traffic is known, ``fraction_of_bound`` against a triad of the same
working-set size, measured in the same run.
"""

import os
import subprocess
import time

import numba
import pytest

from . import triad

def pytest_configure(config):
    config.addinivalue_line("markers", "quick: the CI smoke tier of the benchmarks")
    config.addinivalue_line("markers", "full: sizes only the full suite runs")
    config.addinivalue_line("markers", "slow: sizes run only when asked (-m slow)")


def pytest_collection_modifyitems(config, items):
    # the slow sizes (1e7 particles) only when the marker expression names them
    if "slow" in (config.getoption("markexpr", "") or ""):
        return
    skip = pytest.mark.skip(reason="slow size: run with -m slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


def bandwidth(nbytes):
    """Triad bandwidth [B/s] for a working set of about ``nbytes`` (at least
    4 MiB), measured right now: the machine is shared, so the bound is taken
    next to the benchmark it bounds, not once per run."""
    key = max(int(nbytes), 4 << 20)
    return triad.bandwidth(n=key // 24, repeats=5 if key > 1 << 30 else 20)


def machine():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in out.splitlines()
                     if line.startswith("Model name"))
    except Exception:
        model = "unknown"
    return {"cpu": model, "cpus": os.cpu_count(), "threads": numba.get_num_threads(),
            "load_1min": os.getloadavg()[0]}


def run_bench(benchmark, fn, *, particles, steps, rounds, info, traffic=None):
    """Time ``fn()`` (one call = ``steps`` steps of ``particles``) and
    record rates; the first, untimed call (kernels compiled or loaded from
    Numba's cache, pages touched) is reported apart as ``first_call_s``.
    ``traffic``: bytes moved per particle-step, STREAM's
    counting, when known; then the triad of the same size gives the bound."""
    # A bound only where the working set is beyond the last-level cache (32
    # MiB here): below it a step is bound by launch overhead and caches.
    bounded = traffic is not None and traffic * particles >= 64 << 20
    bw_before = bandwidth(traffic * particles) if bounded else None
    t = time.perf_counter()
    fn()  # warm: loads or compiles the kernels, touches the pages
    first = time.perf_counter() - t
    benchmark.pedantic(fn, rounds=rounds, iterations=1, warmup_rounds=0)
    best = benchmark.stats.stats.min
    rate = particles * steps / best
    benchmark.extra_info.update(info)
    benchmark.extra_info.update(particles=particles, steps_per_call=steps,
                                particle_steps_per_s=rate, load_1min=os.getloadavg()[0],
                                first_call_s=first)
    if bounded:
        # Best of a triad just before and just after: the bound is the
        # machine's bandwidth, not what another process left of it.
        bw = max(bw_before, bandwidth(traffic * particles))
        benchmark.extra_info.update(bytes_per_particle_step=traffic, triad_bytes_per_s=bw,
                                    bound_particle_steps_per_s=bw / traffic,
                                    fraction_of_bound=rate * traffic / bw)
    return rate


@pytest.fixture(scope="session")
def machine_info():
    return machine()
