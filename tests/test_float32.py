"""float32 end to end: outputs stay float32 and float32 kernels compute in
float32 (no silent promotion to float64 by a float or int literal)."""

import os
import subprocess
import sys

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import builders
from fastparticles.scene import state_of

SCRIPT = r"""
import re, sys
import numpy as np
import fastparticles as fp
from fastparticles import _jit, builders
from fastparticles.kernels import collisions, forces, fused, linalg
from fastparticles.scene import state_of

def scenes():
    s = fp.Scene(dtype=np.float32)
    x, st, sh, corners = builders.cloth((5, 6), spacing=0.02, origin=(0, 0, 0.01))
    s.add_particles(x, v=np.tile([0, 0, -1.0], (x.shape[0], 1)), mass=0.01)
    s.add(fp.Springs(st, ks=300.0, kd=0.05)); s.add(fp.Springs(sh, ks=80.0, kd=0.02))
    s.pin(corners[:2]); s.add(fp.Gravity((0, 0, -9.81))); s.add(fp.Drag(k=0.001))
    s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.3, friction=0.4))
    r = fp.Scene(dtype=np.float32)
    r.add_particles(np.ones((10, 3)) * [1, 1, 0.001], v=np.tile([0, 0, -1.0], (10, 1)))
    r.add(fp.Gravity((0, 0, -9.81))); r.add(fp.Drag(k=0.1))
    r.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.5, friction=0.2))
    return s, r

_jit.FORCE = "serial"             # the serial copies: same source, same typing
for s in scenes():
    for m in fp.methods():
        try:
            s.step(1e-3, 2, m)
        except Exception:
            pass
    st = state_of(s)
    s.plan().derivative_stages(st.xs, st.vs, 0.0, st.f, st.scratch("a"))
    s.plan().after_step(st.xs, st.vs, 1e-3)
    linalg.axpy.serial(np.float32(1e-3), st.vs.reshape(-1), st.xs.reshape(-1))

bad, seen = [], 0
for mod in (collisions, forces, fused, linalg):
    for name, obj in sorted(vars(mod).items()):
        if not isinstance(obj, _jit.Twin):
            continue
        d = obj.serial
        for sig in d.signatures:
            if "float32" not in str(sig):
                continue
            seen += 1
            ir = d.inspect_llvm(sig)
            # Function bodies other than the Python wrappers (which unbox
            # Python floats through double by necessity).
            for m in re.finditer(r'define [^\n]*?@("?[^\s(]+"?)\((.*?)\n}', ir, re.S):
                fname = m.group(1)
                if "cpython" in fname or "cfunc" in fname:
                    continue
                if re.search(r"\bdouble\b", m.group(2)):
                    bad.append(f"{name}: {fname}")
print("SEEN", seen)
print("BAD", ";".join(sorted(set(bad))) or "none")
"""


@pytest.mark.slow
def test_float32_kernels_have_no_double_arithmetic(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))  # fresh compiles: inspectable IR
    res = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    lines = dict(line.split(" ", 1) for line in res.stdout.splitlines()
                 if line.startswith(("SEEN ", "BAD ")))
    assert int(lines["SEEN"]) >= 8           # the float32 overloads were compiled and read
    assert lines["BAD"].strip() == "none", lines["BAD"]


@pytest.mark.parametrize("springs", [False, True])
def test_float32_outputs(springs):
    s = fp.Scene(dtype=np.float32)
    x, st, sh, corners = builders.cloth((6, 7), spacing=0.02, origin=(0, 0, 0.01))
    s.add_particles(x, mass=0.01)
    if springs:
        s.add(fp.Springs(st, ks=300.0, kd=0.05))
    s.add(fp.Gravity((0, 0, -9.81)))
    s.add(fp.Drag(k=0.001))
    s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1)))
    for m in ("euler", "symplectic_euler"):
        s.step(1e-3, 3, method=m)
        assert s.x.dtype == np.float32 and s.v.dtype == np.float32
        assert s.f.dtype == np.float32
        assert state_of(s).scratch("a").dtype == np.float32
    traj = s.run(s.t + 0.01, dt=1e-3, method="symplectic_euler", record_every=5)
    assert traj.x.dtype == np.float32
