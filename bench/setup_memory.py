"""Setup time and peak memory of the benchmark cloth, in a fresh process
(``docs/performance-springs.md``): building (``add_particles`` and the two
``add(Springs)``), the plan, the first step and ten more steps.

    python -m bench.setup_memory [N] [dtype]

Peaks are RSS high-water marks (``/proc/self/status`` ``VmHWM``, reset
through ``/proc/self/clear_refs`` before each phase) above the RSS at the
phase's start, so arrays that exist before a phase (the builder's positions
and pairs) are not counted in it.  Prints one JSON line.
"""

import json
import sys
import time

import numpy as np

import fastparticles as fp
from fastparticles.scene import model_of, state_of

from . import scenes


def _status(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key):
                return int(line.split()[1]) * 1024
    raise KeyError(key)


def _reset_peak():
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    return _status("VmRSS")


def main(n=10**6, dtype="float64"):
    dtype = np.dtype(dtype)
    warm = scenes.cloth(3000, dtype)  # kernels loaded (serial and parallel copies)
    warm.step(scenes.CLOTH_DT, n=2, method="symplectic_euler")
    x, structural, shear, corners = scenes.cloth_arrays(n)
    (ks1, kd1), (ks2, kd2) = scenes.CLOTH_SPRINGS
    out = {}
    base = _reset_peak()
    t = time.perf_counter()
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, mass=0.01)
    s.add(fp.Springs(structural, ks=ks1, kd=kd1))
    s.add(fp.Springs(shear, ks=ks2, kd=kd2))
    out["build_s"] = time.perf_counter() - t
    out["build_peak"] = _status("VmHWM") - base
    s.pin(corners[:2])
    s.add(fp.Gravity(scenes.G))
    s.add(fp.Drag(k=0.0005))
    s.add(fp.Plane(**scenes.PLANE))
    st = state_of(s)
    out["state_bytes"] = sum(a.nbytes for a in (st.xs, st.vs, st.f, s.mass, s.inv_mass))
    out["spring_bytes"] = sum(a.nbytes for e in model_of(s).springs for a in e)
    base = _reset_peak()
    t = time.perf_counter()
    s.plan()
    out["plan_s"] = time.perf_counter() - t
    out["plan_peak"] = _status("VmHWM") - base
    t = time.perf_counter()
    s.step(scenes.CLOTH_DT, n=1, method="symplectic_euler")
    out["first_step_s"] = time.perf_counter() - t
    out["first_step_peak"] = _status("VmHWM") - base  # plan + first step
    out["rss_after_first_step"] = _status("VmRSS") - base
    t = time.perf_counter()
    s.step(scenes.CLOTH_DT, n=10, method="symplectic_euler")
    out["ten_steps_s"] = time.perf_counter() - t
    st_b = out["state_bytes"]
    out.update(n=s.n, dtype=dtype.name, build_over_state=out["build_peak"] / st_b,
               first_step_over_state=out["first_step_peak"] / st_b,
               first_step_over_state_plus_springs=out["first_step_peak"]
               / (st_b + out["spring_bytes"]),
               plan_over_ten_steps=out["plan_s"] / out["ten_steps_s"])
    print(json.dumps(out))


if __name__ == "__main__":
    main(int(float(sys.argv[1])) if len(sys.argv) > 1 else 10**6,
         sys.argv[2] if len(sys.argv) > 2 else "float64")
