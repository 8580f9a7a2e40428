"""The half-list LJ kernel against the full-list one, interleaved in one process.

``python -m bench.lj_half [cells] [repeats] [threads]``: a melted fcc LJ
liquid (the melt's density, positions jittered by 0.1 sigma) in its cell
order, its list built once (cutoff 2.5, skin 0.3); the two kernels run
alternately ``repeats`` times each, and the best time of each is printed with
the load average.  It also checks that the two give the same bits.

``python -m bench.lj_half melt [cells] [steps] [repeats] [threads]``: the
whole LJ melt (:func:`bench.lj_melt.run`'s scene, 20 warm steps, then
``steps`` timed), the pair stage on either kernel, alternating; prints the
best atom-steps per second of each and whether the final states agree bit
for bit.  "half" is the stage as it is: for this LJ-only scene, the half
list and ``lj_forces_halflist``.
"""

import os
import sys
import time

import numpy as np

import fastparticles as fp
from fastparticles.kernels import neighbors as kn
from fastparticles.kernels import pairs as kp

from .lj_melt import DT, RC, SKIN, fcc, melt_scene


def setup(cells):
    x, side = fcc(cells)
    x = x + np.random.default_rng(3).normal(0.0, 0.1, x.shape)
    xs = np.ascontiguousarray(x.T)
    lo, hi, per = np.zeros(3), np.full(3, side), np.ones(3, bool)
    order = kn.cell_order(xs, 0.5 * RC * 1.12, lo, hi, per)
    xs = np.ascontiguousarray(xs[:, order])
    return xs, kn.build(xs, RC, SKIN, lo, hi, per)


def main(cells=20, repeats=10, threads=1):
    fp.set_threads(threads)
    xs, nl = setup(cells)
    n = xs.shape[1]
    full, half = kp.lj_forces.pick(n), kp.lj_forces_half.pick(n)
    nb = threads if half is kp.lj_forces_half.parallel else 1
    args = (xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC, 1.0, 1.0)
    best = {"full": np.inf, "half": np.inf}
    out = {}
    for _ in range(repeats + 1):  # the first round compiles or loads
        for name in ("full", "half"):
            f = np.zeros_like(xs)
            t0 = time.perf_counter()
            if name == "full":
                full(*args, f)
            else:
                half(*args, nb, f)
            dt = time.perf_counter() - t0
            best[name] = min(best[name], dt)
            out[name] = f
    same = bool(np.array_equal(out["full"].view(np.int64), out["half"].view(np.int64)))
    print(f"N={n} threads={threads} full {best['full'] * 1e3:.2f} ms  half "
          f"{best['half'] * 1e3:.2f} ms  same bits: {same}  load "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    return best, same


def melt_once(cells, steps, kernel):
    s = melt_scene(cells)
    _ = s.f  # bind the stage
    st = s.plan().forces[0]
    if kernel == "full":  # the stage as it was: the full list and its kernel
        st._lj, st._lj_half, st._half_list = kp.lj_forces.pick(st.n), False, False
        st.nl, st.row_max = None, None  # binding built a half list: build the full one
    s.step(DT, 20, method="verlet")
    t0 = time.perf_counter()
    s.step(DT, steps, method="verlet")
    wall = time.perf_counter() - t0
    return s.x.shape[0] * steps / wall, s.x.copy(), st.builds


def melt(cells=20, steps=100, repeats=3, threads=1):
    fp.set_threads(threads)
    best, xs = {"full": 0.0, "half": 0.0}, {}
    for _ in range(repeats):
        for name in ("full", "half"):
            rate, x, builds = melt_once(cells, steps, name)
            best[name] = max(best[name], rate)
            xs[name] = x
    same = bool(np.array_equal(xs["full"].view(np.int64), xs["half"].view(np.int64)))
    print(f"melt N={xs['half'].shape[0]} threads={threads} full {best['full'] / 1e6:.3f} M "
          f"half {best['half'] / 1e6:.3f} M atom-steps/s  builds {builds}  same bits: {same}"
          f"  load {os.getloadavg()[0]:.2f}", flush=True)
    return best, same


if __name__ == "__main__":
    if sys.argv[1:2] == ["melt"]:
        melt(*[int(v) for v in sys.argv[2:]])
    else:
        main(*[int(v) for v in sys.argv[1:]])
