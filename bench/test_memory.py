"""Peak memory per scene, each in a fresh process (peak RSS from
/proc/self/status; the peak is reset before stepping so construction and
stepping are reported apart), and 10^8 float32 particles (full tier)."""

import json
import os
import subprocess
import sys

import pytest

CHILD = r"""
import json, sys
import numpy as np

def status(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key):
                return int(line.split()[1]) * 1024

def reset_peak():
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")

scene, n, dtype = sys.argv[1], int(sys.argv[2]), np.dtype(sys.argv[3])
import fastparticles as fp
from fastparticles.scene import state_of
from bench import scenes
warm = fp.Scene(dtype=dtype); warm.add_particles(np.zeros((1, 3))); warm.add(fp.Gravity((0, 0, -1)))
warm.add(fp.Plane(point=(0, 0, -1), normal=(0, 0, 1))); warm.step(1e-3, 2)   # kernels loaded
base = status("VmRSS")
if scene == "rain":
    rng = np.random.default_rng(0)
    x = rng.random((n, 3), dtype=np.float32).astype(dtype, copy=False)
    x[:, 2] += 2
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, mass=1.0)
    del x
    s.add(fp.Gravity(scenes.G)); s.add(fp.Drag(k=scenes.DRAG)); s.add(fp.Plane(**scenes.PLANE))
    method = "euler"
else:
    s = scenes.cloth(n, dtype)
    method = "symplectic_euler"
st = state_of(s)
state = sum(a.nbytes for a in (st.xs, st.vs, st.f, s.mass, s.inv_mass))
built_peak = status("VmHWM")
reset_peak()
before = status("VmRSS")
s.step(1e-4, n=10, method=method)
s.step(1e-4, n=1, method=method)
step_peak = status("VmHWM")
print(json.dumps(dict(state_bytes=state, rss_base=base, build_peak_above_base=built_peak - base,
                      step_peak_above_base=step_peak - base, rss_before_step=before - base)))
"""


def _measure(scene, n, dtype):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-c", CHILD, scene, str(n), dtype], env=env,
                         capture_output=True, text=True, timeout=1800)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("scene,n,dtype", [
    pytest.param("rain", 10**5, "float64", marks=pytest.mark.quick),
    pytest.param("rain", 10**7, "float64", marks=pytest.mark.full),
    pytest.param("cloth", 10**6, "float64", marks=pytest.mark.full),
    pytest.param("rain", 10**8, "float32", marks=pytest.mark.full),
])
def test_peak_memory(benchmark, scene, n, dtype):
    out = {}
    benchmark.pedantic(lambda: out.update(_measure(scene, n, dtype)), rounds=1, iterations=1)
    st = out["state_bytes"]
    benchmark.extra_info.update(
        scene=scene, particles=n, dtype=dtype, state_GiB=st / 2**30,
        build_peak_GiB=out["build_peak_above_base"] / 2**30,
        step_peak_GiB=out["step_peak_above_base"] / 2**30,
        step_peak_over_state=out["step_peak_above_base"] / st,
        build_peak_over_state=out["build_peak_above_base"] / st)
