"""Parallel kernels give the same bits for 1 and 2 threads.

Numba fixes its thread count when it starts, so each count runs in a fresh
process (``NUMBA_NUM_THREADS``), with the parallel kernels forced for the
small scenes, and prints a digest of the final state.
"""

import os
import subprocess
import sys

import pytest

SCRIPT = r"""
import hashlib, sys
import numpy as np
import numba
import fastparticles as fp
from fastparticles import _jit, builders
_jit.FORCE = "parallel"            # parallel kernels even for these small scenes
assert numba.get_num_threads() == int(sys.argv[1])
from fastparticles.kernels import forces as kf, fused as kfu
assert kf.derivative_springs.pick(1) is kf.derivative_springs.parallel
assert kfu.explicit_free.pick(1) is kfu.explicit_free.parallel

def digest(s):
    h = hashlib.sha256()
    for a in (s.x, s.v):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()

out = []
for dtype in (np.float64, np.float32):
    # cloth: springs through the CSR gather, planes, pins, drag
    s = fp.Scene(dtype=dtype)
    x, st, sh, corners = builders.cloth((40, 50), spacing=0.02, origin=(0, 0, 0.05))
    s.add_particles(x, v=np.tile([0.1, 0.0, -0.5], (x.shape[0], 1)), mass=0.01)
    s.add(fp.Springs(st, ks=300.0, kd=0.05)); s.add(fp.Springs(sh, ks=80.0, kd=0.02))
    s.pin(corners[:2]); s.add(fp.Gravity((0, 0, -9.81))); s.add(fp.Drag(k=0.001))
    s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.3, friction=0.4))
    for m in fp.methods():          # every registered method, in turn
        try:
            s.step(2e-4, n=20, method=m)
        except Exception as exc:    # a method without fixed steps: same in both runs
            out.append(f"{m}:{type(exc).__name__}")
        out.append(digest(s))
    # rain: the time-fused kernel, several cache blocks
    r = fp.Scene(dtype=dtype)
    rng = np.random.default_rng(0)
    r.add_particles(rng.random((5000, 3)) * [1, 1, 0.2], v=rng.normal(size=(5000, 3)))
    r.add(fp.Gravity((0, 0, -9.81))); r.add(fp.Drag(k=0.1))
    r.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.5, friction=0.2))
    r.step(1e-3, n=200, method="euler")
    out.append(digest(r))
print(" ".join(out))
"""


def run(threads):
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    res = subprocess.run([sys.executable, "-c", SCRIPT, str(threads)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return res.stdout.split()


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs 2 CPUs for 2 threads")
def test_one_and_two_threads_same_bits():
    one = run(1)
    two = run(2)
    assert len(one) >= 2 * (len(__import__('fastparticles').methods()) + 1)
    assert one == two
