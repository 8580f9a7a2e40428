"""Cold start and compile time, each in fresh processes.

- warm cache: time from process start (before the interpreter is spawned) to
  the end of the first step of the demo scene (goal <= 0.5 s);
- empty cache: the same, and the difference is the compile time of the
  demo's kernels, reported apart from every other benchmark.
"""

import os
import statistics
import subprocess
import sys
import time

import pytest

CHILD = r"""
import sys, time
t0 = float(sys.argv[1])
import fastparticles as fp
from fastparticles.demo import DEMO_RUN, demo_scene
t1 = time.time()
s = demo_scene()
t2 = time.time()
s.step(DEMO_RUN["dt"], n=1, method=DEMO_RUN["method"])
t3 = time.time()
print(t1 - t0, t2 - t0, t3 - t0)
"""


def _start(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    t0 = time.time()
    out = subprocess.run([sys.executable, "-c", CHILD, repr(t0)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return [float(v) for v in out.split()]


@pytest.mark.quick
def test_cold_start(benchmark, tmp_path):
    empty = _start(tmp_path)              # empty cache: compiles, fills the cache
    runs = []
    benchmark.pedantic(lambda: runs.append(_start(tmp_path)), rounds=5, iterations=1)
    first_step = [r[2] for r in runs]
    benchmark.extra_info.update(
        warm_import_s=statistics.median(r[0] for r in runs),
        warm_scene_built_s=statistics.median(r[1] for r in runs),
        warm_first_step_s=statistics.median(first_step),
        warm_first_step_best_s=min(first_step),
        empty_cache_first_step_s=empty[2],
        compile_s=empty[2] - statistics.median(first_step),
        goal_first_step_s=0.5, load_1min=os.getloadavg()[0])


@pytest.mark.quick
def test_python_numba_floor(benchmark):
    """What the interpreter and ``import numba`` alone cost here: the floor
    under any cold start."""
    def go():
        subprocess.run([sys.executable, "-c", "import numba"], check=True)
    benchmark.pedantic(go, rounds=5, iterations=1)
    benchmark.extra_info.update(import_numba_s=benchmark.stats.stats.median)
