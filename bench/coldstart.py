"""Cold start measured in fresh processes (shared with ``test_coldstart``).

``python bench/coldstart.py`` prints the warm-cache start-to-first-step time
of the demo with this interpreter's packages, without pytest, so it also runs
in an install with only the runtime dependencies (``pip install -e .``).
"""

import os
import statistics
import subprocess
import sys
import time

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

FLOOR = r"""
import sys, time
t0 = float(sys.argv[1])
import numba, numpy as np
t1 = time.time()
@numba.njit(cache=True)
def first(a):
    return a[0] + 1.0
first(np.zeros(1))
t2 = time.time()
print(t1 - t0, t2 - t0)
"""


def _env(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _start(script, cache_dir):
    env = _env(cache_dir)
    t0 = time.time()
    out = subprocess.run([sys.executable, "-c", script, repr(t0)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return [float(v) for v in out.split()]


def main(rounds=5):
    """``python bench/coldstart.py``: the warm-cache cold start with
    this interpreter's installed packages, without pytest (so it also runs
    in an install with only the runtime dependencies, ``pip install -e .``)."""
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        _start(CHILD, d)  # fills the cache
        first_step = [_start(CHILD, d)[2] for _ in range(rounds)]
    print(f"start to the end of the demo's first step, warm cache: best {min(first_step):.3f} s, "
          f"median {statistics.median(first_step):.3f} s ({rounds} fresh processes)")


if __name__ == "__main__":
    main()
