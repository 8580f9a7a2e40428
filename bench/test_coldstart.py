"""Cold start and compile time, each in fresh processes.

- warm cache: time from process start (taken in the parent just before the
  interpreter is spawned) to the end of the first step of the demo scene
  (goal <= 0.5 s);
- empty cache: the same, and the difference is the compile time of the
  demo's kernels, reported apart from every other benchmark;
- the floor: a fresh interpreter that imports Numba and calls one trivial
  cached ``@njit`` function.  Numba's first call in a process loads its
  typing and lowering registries (which import ``scipy.linalg`` for BLAS
  when SciPy is installed), so no Numba package starts faster than this on
  the same machine; ``over_floor_s`` is what fastparticles adds to it.

The children get the environment of an ordinary install: Python's bytecode
cache on (``PYTHONDONTWRITEBYTECODE`` removed, so the empty-cache run writes
the ``.pyc`` files that an installed package has), Numba's cache in a fresh
directory.
"""

import os
import statistics
import subprocess
import sys
import time

import pytest

from .coldstart import CHILD, FLOOR, _env, _start  # noqa: F401


def _floor(tmp_path, rounds):
    # The trivial kernel's cache is keyed on its file: run it from a file.
    path = tmp_path / "floor.py"
    path.write_text(FLOOR)
    env = _env(tmp_path / "floor_cache")
    runs = []
    for i in range(rounds + 1):
        t0 = time.time()
        out = subprocess.run([sys.executable, str(path), repr(t0)], env=env, check=True,
                             capture_output=True, text=True).stdout
        if i:  # the first run fills the cache
            runs.append([float(v) for v in out.split()])
    return runs


@pytest.mark.quick
def test_cold_start(benchmark, tmp_path):
    empty = _start(CHILD, tmp_path)          # empty cache: compiles, fills the cache
    runs = []
    benchmark.pedantic(lambda: runs.append(_start(CHILD, tmp_path)), rounds=5, iterations=1)
    floor = _floor(tmp_path, 5)
    first_step = [r[2] for r in runs]
    floor_call = [r[1] for r in floor]
    benchmark.extra_info.update(
        warm_import_s=statistics.median(r[0] for r in runs),
        warm_scene_built_s=statistics.median(r[1] for r in runs),
        warm_first_step_s=statistics.median(first_step),
        warm_first_step_best_s=min(first_step),
        empty_cache_first_step_s=empty[2],
        compile_s=empty[2] - statistics.median(first_step),
        floor_import_numba_s=statistics.median(r[0] for r in floor),
        floor_first_cached_call_s=statistics.median(floor_call),
        floor_first_cached_call_best_s=min(floor_call),
        over_floor_s=min(first_step) - min(floor_call),
        goal_first_step_s=0.5, load_1min=os.getloadavg()[0])

