"""Cold start: a second fresh process loads every kernel from the disk cache.

Checked through the dispatchers' cache statistics, not with a timing.
"""

import json
import os
import subprocess
import sys

SCRIPT = r"""
import io, json, contextlib, warnings
import numpy as np
import numba
import fastparticles as fp
from fastparticles import cli
from fastparticles.kernels import collisions, energy, forces, fused, guard, linalg
from fastparticles._jit import Twin

with contextlib.redirect_stdout(io.StringIO()):
    cli.main(["run", "--steps", "2", "--rain", "3000"])       # the demo: cloth + rain
for dtype in (np.float64, np.float32):                      # the time-fused path
    s = fp.Scene(dtype=dtype)
    s.add_particles(np.random.default_rng(0).random((100, 3)))
    s.add(fp.Gravity((0, 0, -9.81))); s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1)))
    s.step(1e-3, 5, method="euler")
    # above the drag limit the fused path runs inside the guard's kernel
    # (k dt / m = 3: it grows, but by far too little in one step to raise)
    u = fp.Scene(dtype=dtype)
    u.add_particles(np.random.default_rng(0).random((100, 3)))
    u.add(fp.Drag(k=3.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u.step(1.0, 1, method="euler")

hits, misses, used = 0, {}, []
for mod in (collisions, energy, forces, fused, guard, linalg):
    for name, obj in vars(mod).items():
        ds = obj.dispatchers if isinstance(obj, Twin) else (
            (obj,) if isinstance(obj, numba.core.registry.CPUDispatcher) else ())
        for d in ds:
            st = d.stats
            h, m = sum(st.cache_hits.values()), sum(st.cache_misses.values())
            hits += h
            if h or m:
                used.append(d.py_func.__name__)
            if m:
                misses[d.py_func.__name__] = m
print(json.dumps({"hits": hits, "misses": misses, "used": sorted(used)}))
"""


def run(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    res = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_second_process_compiles_nothing(tmp_path):
    first = run(tmp_path)
    assert first["misses"], "the first process, on an empty cache, must compile"
    second = run(tmp_path)
    assert second["misses"] == {}, f"compiled again: {second['misses']}"
    assert second["hits"] > 0
    # the kernels of the demo (springs, one-pass update), of the fused path
    # (a read-only scan, then explicit_free) and of the guarded fused path
    # (explicit_free inside guard.fused_guarded)
    for name in ("derivative_springs_parallel", "explicit_update_serial", "explicit_free_serial",
                 "scan_serial", "fused_guarded_serial", "scan_copy_serial", "kinetic"):
        assert name in second["used"], name
