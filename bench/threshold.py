"""Measure where the parallel copy of a kernel starts to beat the serial one.

    python -m bench.threshold

For each size N, the best of many calls of the serial and the parallel copy
of the per-step kernels (one rain step of the fused kernel, one explicit
update, the one-pass springs derivative, a simple per-particle pass) is
timed, and the smallest N from which parallel wins for every kernel is
printed.  ``_jit.PARALLEL_MIN`` and the kernels' own ``twin(parallel_min=...)`` are
set from this.  Run it on a quiet
machine: a busy second core makes the parallel copy look slow.
"""

import os
import time

import numba
import numpy as np

from fastparticles import _jit
from fastparticles.kernels import forces as kf
from fastparticles.kernels import fused as kfu
from fastparticles.scene import state_of

from . import scenes

SIZES = [1_000, 2_000, 5_000, 10_000, 20_000, 50_000, 100_000, 200_000]


def best(fn, budget=0.2, least=20):
    fn()
    times = []
    t_end = time.perf_counter() + budget
    while len(times) < least or time.perf_counter() < t_end:
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def kernels(n):
    s = scenes.rain(n)
    st, plan = state_of(s), s.plan("euler")
    xs, vs = st.xs, st.vs
    free = (plan.mass, plan.inv_mass, plan.grav_drag_record, plan.planes_record, plan.v_rest(1e-3),
            np.float64(1e-3), 1, False)
    a = np.zeros_like(xs)
    c = scenes.cloth(n)
    cst, cplan = state_of(c), c.plan("symplectic_euler")
    sp = cplan.springs
    zero = 0.0
    yield "fused rain step", kfu.explicit_free, (xs[0], xs[1], xs[2], vs[0], vs[1], vs[2]) + free
    yield "explicit update", kfu.explicit_update, (
        xs[0], xs[1], xs[2], vs[0], vs[1], vs[2], a[0], a[1], a[2], plan.inv_mass,
        plan.planes_record, plan.v_rest(1e-3), np.float64(1e-3), True)
    yield "springs derivative", kf.derivative_springs, (
        cst.xs, cst.vs, cplan.mass, cplan.inv_mass, (zero, zero, -9.81, 5e-4, True),
        (sp.ptr, sp.other, sp.rest_inc, sp.cls, sp.ks_t, sp.kd_t), cst.f, cst.scratch("a"))
    yield "accel", kf.accel, (st.f, plan.inv_mass, a)


def main():
    print(f"threads {numba.get_num_threads()}, load {os.getloadavg()[0]:.2f}")
    wins = {}
    print(f"{'N':>8} {'kernel':>20} {'serial us':>10} {'parallel us':>12}")
    for n in SIZES:
        for name, k, args in kernels(n):
            ts = best(lambda: k.serial(*args))
            tp = best(lambda: k.parallel(*args))
            print(f"{n:>8} {name:>20} {ts * 1e6:>10.1f} {tp * 1e6:>12.1f}")
            wins.setdefault(name, []).append((n, tp < ts))
    cross = {}
    for name, w in wins.items():
        # the smallest N from which parallel wins at every larger size
        ok = [n for i, (n, _) in enumerate(w) if all(p for _, p in w[i:])]
        cross[name] = ok[0] if ok else None
    print("parallel wins from N =", cross, f"(load now {os.getloadavg()[0]:.2f};",
          f"_jit.PARALLEL_MIN = {_jit.PARALLEL_MIN})")
    return cross


if __name__ == "__main__":
    main()
