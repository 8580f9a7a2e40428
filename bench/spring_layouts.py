"""Spring derivative layouts measured side by side on the benchmark cloth
(``docs/performance-springs.md``): one process, the variants interleaved,
the minimum of repeats (the machine is shared).

    python -m bench.spring_layouts [--sizes 1e4 1e5 1e6] [--repeats 7] [--goal]

Every variant computes the whole derivative of the bench cloth (gravity,
drag, both spring sets, ``a = f / m``) and is checked bit for bit against
today's one-pass kernel before it is timed:

- ``one-pass CSR``: today's ``kernels.forces.derivative_springs`` (each
  spring computed at both ends, a CSR row per particle, serial inner loop);
- ``staged CSR``: today's staged path (``spring_forces`` then
  ``spring_gather``, int64 indices, float sign array, separate clear/gravity/
  drag/accel launches);
- ``once + CSR``: each spring once (vectorised over springs, int32 ends,
  a liveness byte), then a per-particle CSR gather with the sign in the index;
- ``once + ELL``: the same first pass, then a padded ELL gather (K slots per
  particle, slot-major) vectorised across particles in blocks;
- ``one-pass ELL``: no per-spring array; each particle computes its springs
  from its own side, slot by slot, vectorised across particles in blocks.
"""

import argparse
import math
import os
import time

import numba
import numpy as np

from fastparticles.kernels import forces as kforces
from fastparticles.scene import state_of

from . import scenes, triad

_JIT = dict(parallel=True, cache=True, nogil=True, error_model="numpy", boundscheck=False)
BLOCK = 256


@numba.njit(**_JIT)
def once_springs(xs, vs, a, b, ks, kd, rest, fs, live):
    """Force on end a of each spring, once; ``live[s]`` = length > 0."""
    for s in numba.prange(a.shape[0]):
        i = a[s]
        j = b[s]
        lx = xs[0, i] - xs[0, j]
        ly = xs[1, i] - xs[1, j]
        lz = xs[2, i] - xs[2, j]
        length = math.sqrt(lx * lx + ly * ly + lz * lz)
        dvx = vs[0, i] - vs[0, j]
        dvy = vs[1, i] - vs[1, j]
        dvz = vs[2, i] - vs[2, j]
        inv = np.reciprocal(length)
        mag = ks[s] * (length - rest[s]) + kd[s] * (dvx * lx + dvy * ly + dvz * lz) * inv
        c = -mag * inv
        fs[0, s] = c * lx
        fs[1, s] = c * ly
        fs[2, s] = c * lz
        live[s] = length > 0


SB = 2048  # springs per block of once_blocked


@numba.njit(**_JIT)
def once_blocked(xs, vs, a, b, ks, kd, rest, fs, live):
    """``once_springs`` in blocks of SB springs, split so that the square
    roots and divisions run in a loop over contiguous arrays (vectorisable):
    gather ``l`` into ``fs`` and ``|l|^2``, ``dv . l`` into local rows;
    ``c = -[ks (L - r) + kd (dv . l) / L] / L`` contiguously; ``fs *= c``."""
    m = a.shape[0]
    for blk in numba.prange((m + SB - 1) // SB):
        lo = blk * SB
        hi = min(lo + SB, m)
        tmp = np.empty((2, SB), fs.dtype)
        cc = np.empty(SB, fs.dtype)
        for s in range(lo, hi):
            i = a[s]
            j = b[s]
            lx = xs[0, i] - xs[0, j]
            ly = xs[1, i] - xs[1, j]
            lz = xs[2, i] - xs[2, j]
            fs[0, s] = lx
            fs[1, s] = ly
            fs[2, s] = lz
            tmp[0, s - lo] = lx * lx + ly * ly + lz * lz
            tmp[1, s - lo] = ((vs[0, i] - vs[0, j]) * lx + (vs[1, i] - vs[1, j]) * ly
                              + (vs[2, i] - vs[2, j]) * lz)
        l2 = tmp[0]
        dl = tmp[1]
        kss = ks[lo:hi]
        kds = kd[lo:hi]
        rs = rest[lo:hi]
        for t in range(hi - lo):
            length = math.sqrt(l2[t])
            inv = np.reciprocal(length)
            cc[t] = -(kss[t] * (length - rs[t]) + kds[t] * dl[t] * inv) * inv
        for s in range(lo, hi):
            c = cc[s - lo]
            fs[0, s] = c * fs[0, s]
            fs[1, s] = c * fs[1, s]
            fs[2, s] = c * fs[2, s]
            live[s] = l2[s - lo] > 0


@numba.njit(**_JIT)
def csr_gather(mass, inv_mass, g, k, vs, fs, live, ptr, inc, f, acc):
    """f = m g - k v + sum over the CSR row (index ~s at end b), a = f w."""
    one = fs.dtype.type(1)
    for i in numba.prange(f.shape[1]):
        sx = mass[i] * g[0] - k * vs[0, i]
        sy = mass[i] * g[1] - k * vs[1, i]
        sz = mass[i] * g[2] - k * vs[2, i]
        for c in range(ptr[i], ptr[i + 1]):
            e = inc[c]
            s = e if e >= 0 else ~e
            if live[s]:
                sg = one if e >= 0 else -one
                sx += sg * fs[0, s]
                sy += sg * fs[1, s]
                sz += sg * fs[2, s]
        f[0, i] = sx
        f[1, i] = sy
        f[2, i] = sz
        acc[0, i] = sx * inv_mass[i]
        acc[1, i] = sy * inv_mass[i]
        acc[2, i] = sz * inv_mass[i]


@numba.njit(**_JIT)
def ell_gather(mass, inv_mass, g, k, vs, fs, live, ell, f, acc):
    """The same sums over a padded (K, N) slot table, across particles."""
    n = f.shape[1]
    one = fs.dtype.type(1)
    for blk in numba.prange((n + BLOCK - 1) // BLOCK):
        lo = blk * BLOCK
        hi = min(lo + BLOCK, n)
        for i in range(lo, hi):
            f[0, i] = mass[i] * g[0] - k * vs[0, i]
            f[1, i] = mass[i] * g[1] - k * vs[1, i]
            f[2, i] = mass[i] * g[2] - k * vs[2, i]
        for q in range(ell.shape[0]):
            for i in range(lo, hi):
                e = ell[q, i]
                s = e if e >= 0 else ~e
                sg = one if e >= 0 else -one
                ok = live[s]
                f[0, i] = f[0, i] + sg * fs[0, s] if ok else f[0, i]
                f[1, i] = f[1, i] + sg * fs[1, s] if ok else f[1, i]
                f[2, i] = f[2, i] + sg * fs[2, s] if ok else f[2, i]
        for i in range(lo, hi):
            acc[0, i] = f[0, i] * inv_mass[i]
            acc[1, i] = f[1, i] * inv_mass[i]
            acc[2, i] = f[2, i] * inv_mass[i]


@numba.njit(**_JIT)
def onepass_ell(xs, vs, mass, inv_mass, g, k, other, rest, cls, ks_t, kd_t, f, acc):
    """Each particle's springs from its own side, slot-major in blocks."""
    n = f.shape[1]
    for blk in numba.prange((n + BLOCK - 1) // BLOCK):
        lo = blk * BLOCK
        hi = min(lo + BLOCK, n)
        for i in range(lo, hi):
            f[0, i] = mass[i] * g[0] - k * vs[0, i]
            f[1, i] = mass[i] * g[1] - k * vs[1, i]
            f[2, i] = mass[i] * g[2] - k * vs[2, i]
        for q in range(other.shape[0]):
            for i in range(lo, hi):
                j = other[q, i]
                lx = xs[0, i] - xs[0, j]
                ly = xs[1, i] - xs[1, j]
                lz = xs[2, i] - xs[2, j]
                length = math.sqrt(lx * lx + ly * ly + lz * lz)
                dvx = vs[0, i] - vs[0, j]
                dvy = vs[1, i] - vs[1, j]
                dvz = vs[2, i] - vs[2, j]
                c_ = cls[q, i]
                inv = np.reciprocal(length)
                mag = (ks_t[c_] * (length - rest[q, i])
                       + kd_t[c_] * (dvx * lx + dvy * ly + dvz * lz) * inv)
                c = -mag * inv
                ok = length > 0
                f[0, i] = f[0, i] + c * lx if ok else f[0, i]
                f[1, i] = f[1, i] + c * ly if ok else f[1, i]
                f[2, i] = f[2, i] + c * lz if ok else f[2, i]
        for i in range(lo, hi):
            acc[0, i] = f[0, i] * inv_mass[i]
            acc[1, i] = f[1, i] * inv_mass[i]
            acc[2, i] = f[2, i] * inv_mass[i]


def layouts(scene):
    """The arrays of every variant, from the scene's own SpringSet."""
    plan = scene.plan()
    sp = plan.springs
    dt = plan.dtype
    n, m = plan.n, sp.count
    g = np.array(plan.gravity, dt)
    k = dt.type(plan.drag)
    a32 = sp.a.astype(np.int32)
    b32 = sp.b.astype(np.int32)
    inc = np.where(sp.sign > 0, sp.spring, ~sp.spring).astype(np.int32)
    deg = np.diff(sp.ptr)
    kmax = int(deg.max())
    slot = np.arange(2 * m) - np.repeat(sp.ptr[:-1], deg)
    row = np.repeat(np.arange(n), deg)
    ell = np.full((kmax, n), m, np.int32)  # padding: spring m, never live
    ell[slot, row] = inc
    other = np.tile(np.arange(n, dtype=np.int32), (kmax, 1))  # padding: itself, L = 0
    other[slot, row] = sp.other
    rest = np.zeros((kmax, n), dt)
    rest[slot, row] = sp.rest_inc
    cls = np.zeros((kmax, n), sp.cls.dtype)
    cls[slot, row] = sp.cls
    fs = np.zeros((3, m + 1), dt)
    live = np.zeros(m + 1, np.bool_)
    return dict(plan=plan, sp=sp, g=g, k=k, a32=a32, b32=b32, inc=inc, ell=ell, other=other,
                rest=rest, cls=cls, fs=fs, live=live, kmax=kmax)


def variants(scene, L):
    st = state_of(scene)
    xs, vs = st.xs, st.vs
    plan, sp = L["plan"], L["sp"]
    mass, w = plan.mass, plan.inv_mass
    f = np.zeros_like(xs)
    acc = np.zeros_like(xs)
    g, k = L["g"], L["k"]
    one_pass = kforces.derivative_springs.pick(plan.n)  # what plan.derivative ran before
    csr = (sp.ptr, sp.other, sp.rest_inc, sp.cls, sp.ks_t, sp.kd_t)

    def once_csr():
        once_springs(xs, vs, L["a32"], L["b32"], sp.ks, sp.kd, sp.rest, L["fs"], L["live"])
        csr_gather(mass, w, g, k, vs, L["fs"], L["live"], sp.ptr, L["inc"], f, acc)

    def once_ell():
        once_springs(xs, vs, L["a32"], L["b32"], sp.ks, sp.kd, sp.rest, L["fs"], L["live"])
        ell_gather(mass, w, g, k, vs, L["fs"], L["live"], L["ell"], f, acc)

    def blocked_csr():
        once_blocked(xs, vs, L["a32"], L["b32"], sp.ks, sp.kd, sp.rest, L["fs"], L["live"])
        csr_gather(mass, w, g, k, vs, L["fs"], L["live"], sp.ptr, L["inc"], f, acc)

    return f, acc, {
        "blocked + CSR": blocked_csr,
        "one-pass CSR": lambda: one_pass(xs, vs, mass, w, plan.grav_drag_record, csr, f, acc),
        "staged CSR": lambda: plan.derivative_stages(xs, vs, 0.0, f, acc),
        "once + CSR": once_csr,
        "once + ELL": once_ell,
        "one-pass ELL": lambda: onepass_ell(xs, vs, mass, w, g, k, L["other"], L["rest"],
                                            L["cls"], sp.ks_t, sp.kd_t, f, acc),
    }


def measure(n, dtype, repeats, calls):
    s = scenes.cloth(n, dtype)
    s.step(scenes.CLOTH_DT, n=20, method="symplectic_euler")  # moving: damping terms live
    L = layouts(s)
    f, acc, fns = variants(s, L)
    fns["one-pass CSR"]()
    f_ref, a_ref = f.copy(), acc.copy()
    same = {}
    for name, fn in fns.items():
        f[:] = np.nan
        acc[:] = np.nan
        fn()
        u = np.uint64 if f.dtype == np.float64 else np.uint32
        same[name] = bool(np.array_equal(f.view(u), f_ref.view(u))
                          and np.array_equal(acc.view(u), a_ref.view(u)))
    best = {name: math.inf for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t) / calls)
    return s.n, L["sp"].count, L["kmax"], best, same


def goal(n, dtype, repeats, steps=5):
    """Whole symplectic Euler steps of the bench cloth: fastparticles
    against the two-pass baseline (``baseline_twopass``), interleaved."""
    from . import baseline_twopass

    s = scenes.cloth(n, dtype)
    b = baseline_twopass.Cloth(n, dtype)
    fns = {"fastparticles": lambda: s.step(scenes.CLOTH_DT, n=steps, method="symplectic_euler"),
           "two-pass": lambda: b.step(steps)}
    best = {k: math.inf for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            best[k] = min(best[k], (time.perf_counter() - t) / steps)
    return s.n, best


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--goal", action="store_true", help="whole steps against the two-pass "
                   "baseline instead of the derivative layouts")
    p.add_argument("--sizes", nargs="*", type=float, default=[1e4, 1e5, 1e6])
    p.add_argument("--dtypes", nargs="*", default=["float64", "float32"])
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args()
    print(f"threads {numba.get_num_threads()}, load {os.getloadavg()[0]:.2f}")
    for dtype in args.dtypes:
        for size in args.sizes:
            if args.goal:
                n, best = goal(int(size), np.dtype(dtype), args.repeats)
                fp_, tp = best["fastparticles"], best["two-pass"]
                print(f"{dtype} N={n} (load {os.getloadavg()[0]:.2f}): fastparticles "
                      f"{n / fp_ / 1e6:.1f}, two-pass {n / tp / 1e6:.1f} M particle-steps/s, "
                      f"ratio {tp / fp_:.2f}")
                continue
            n = int(size)
            calls = max(3, min(200, 2 * 10**6 // n))
            n, m, kmax, best, same = measure(n, np.dtype(dtype), args.repeats, calls)
            print(f"{dtype} N={n} springs={m} K={kmax} (load {os.getloadavg()[0]:.2f})")
            if n >= 10**6 and np.dtype(dtype) == np.float64:
                # The one-pass layout's traffic (docs/performance-springs.md):
                # 120 B per particle + 13 B per incidence, STREAM's counting.
                traffic = 120 + 13 * 2 * m / n
                bw = max(triad.bandwidth(n=int(traffic * n) // 24, repeats=5) for _ in range(2))
                t1 = best["one-pass CSR"]
                print(f"  one-pass CSR: {traffic:.0f} B/particle, {traffic * n / t1 / 1e9:.2f} "
                      f"GB/s of triad {bw / 1e9:.2f} GB/s (same working set): "
                      f"{traffic * n / t1 / bw:.2f} of the bound")
            ref = best["one-pass CSR"]
            for name, t in best.items():
                print(f"  {name:14s} {t * 1e3:9.3f} ms  {n / t / 1e6:8.1f} M particle/s  "
                      f"x{ref / t:5.2f}  bits {'same' if same[name] else 'DIFFER'}")


if __name__ == "__main__":
    main()
