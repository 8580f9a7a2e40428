"""The LJ melt (LAMMPS ``bench/in.lj``) through the Scene API, timed.

fcc lattice at reduced density 0.8442, ``cells``^3 unit cells (20: 32,000
atoms), Lennard-Jones cutoff 2.5 sigma, skin 0.3 sigma, velocity Verlet,
dt = 0.005 tau, Maxwell-Boltzmann velocities at T = 3.0 with zero total
momentum (not LAMMPS's random stream: :mod:`bench.lammps_ref` exports that).
Run as ``python -m bench.lj_melt [cells] [steps] [threads]``; prints the
atom-steps per second and the split of the pair stage's time.
"""

import sys
import time

import numpy as np

import fastparticles as fp
from fastparticles.scene import model_of  # noqa: F401  (the public accessor)

DENSITY, T0, RC, SKIN, DT = 0.8442, 3.0, 2.5, 0.3, 0.005


def fcc(cells, density=DENSITY):
    """fcc positions (N, 3) [sigma] and the periodic box side [sigma]."""
    a = (4.0 / density) ** (1.0 / 3.0)
    g = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    return ((g[:, None, :] + basis[None]) * a).reshape(-1, 3), cells * a


def melt_scene(cells=20, seed=1, skin=SKIN, x=None, v=None, side=None):
    """The LJ melt scene: ``fp.Scene`` with the box, the particles and LJ."""
    if x is None:
        x, side = fcc(cells)
        v = np.random.default_rng(seed).normal(0.0, np.sqrt(T0), x.shape)
        v -= v.mean(0)
    s = fp.Scene()
    s.add_particles(x, v=v)
    lo = np.zeros(3) if np.ndim(side) == 0 else side[0]
    hi = np.full(3, side) if np.ndim(side) == 0 else side[1]
    s.add(fp.Box(lo, hi, periodic=(True, True, True)))
    s.add(fp.LennardJones(1.0, 1.0, RC, skin=skin))
    return s


def run(cells=20, steps=100, threads=None, state=None, window="start"):
    """Atom-steps per second of ``steps`` verlet steps; ``state``: a dict
    with ``x``, ``v`` (N, 3), ``box_lo``, ``box_hi`` to start from
    (LAMMPS's, :func:`bench.lammps_ref.lj_initial_state`).

    ``window="start"``: steps 0 .. steps of a fresh scene, as LAMMPS's
    ``run`` times them (its setup, with the first neighbour list, untimed:
    here ``energy()`` builds the first list); a throwaway copy stepped 20
    times first compiles or loads every kernel, the one-pass build (used
    from the second list on) included.  ``"warm"``: steps 20 .. 20 + steps
    of the scene itself (the window of the earlier runs)."""
    if threads is not None:
        fp.set_threads(threads)

    def scene():
        if state is None:
            return melt_scene(cells)
        return melt_scene(x=state["x"], v=state["v"], side=(state["box_lo"], state["box_hi"]))
    s = scene()
    s.step(DT, 20, method="verlet")
    if window == "start":
        s = scene()
        s.energy()  # the first list, as LAMMPS's setup builds it
    t0 = time.perf_counter()
    s.step(DT, steps, method="verlet")
    wall = time.perf_counter() - t0
    st = s.plan().forces[0]
    n = s.x.shape[0]
    return {"atoms": n, "steps": steps, "wall_s": wall, "atom_steps_per_s": n * steps / wall,
            "builds": st.builds, "threads": fp.get_threads()}




def profile(cells=20, repeats=5, threads=None, warm=40):
    """Milliseconds (best wall and CPU time of ``repeats``) of the parts of
    a step, on the melt after ``warm`` steps (particles have left the cells
    they were sorted under, as in a timed run): the list build as the stage
    runs it (one pass; and count + fill), the LJ kernel, the gathers and
    the scatter, the two displacement tests, and a whole step (the mean over
    20 steps, with their share of builds); ``rest_ms`` is what the parts
    do not explain."""
    from fastparticles.kernels import cells as kc
    if threads is not None:
        fp.set_threads(threads)
    s = melt_scene(cells)
    s.step(DT, warm, method="verlet")
    st = s.plan().forces[0]
    xs = np.ascontiguousarray(s.x.T)
    f = np.zeros_like(xs)
    row_max, caps = st.row_max, st.caps

    def rebuild(guess):
        def fn():  # the stage's rebuild at this state (gather, tests, build)
            st.nl, st.row_max, st.caps = None, *((row_max, caps) if guess else (None, None))
            st.neighbors(xs)
        return fn

    def force():
        st.lj_into(st.fc)

    def copies():
        st._gather(xs, st.order, st.xc)
        st._gather(f, st.order, st.fc)
        st._scatter(st.fc, st.rank, f)

    def check():
        kc.moved_beyond(xs, st.x_at_sort, st.L, st.inv_L, 0.5 * st.cell)
        kc.moved_beyond(st.xc, st.nl.xs_at_build, st.L, st.inv_L, 0.5 * st.skin)

    out = {"atoms": xs.shape[1], "threads": fp.get_threads(), "half_list": st.nl.half}
    for name, fn in (("build", rebuild(True)), ("build_count_fill", rebuild(False)),
                     ("force", force), ("copies", copies), ("check", check)):
        fn()
        ts, cs = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            ts.append(time.perf_counter() - t0)
            cs.append(time.process_time() - c0)
        # wall and CPU (all threads) time, best of the repeats: the machine
        # is shared, the fastest repeat is the least disturbed
        out[name + "_ms"] = 1e3 * min(ts)
        out[name + "_cpu_ms"] = 1e3 * min(cs)
    out["pairs_per_atom"] = st.nl.nbr.shape[0] / xs.shape[1]
    best = None
    for _ in range(repeats):
        b0 = st.builds
        t0, c0 = time.perf_counter(), time.process_time()
        s.step(DT, 20, method="verlet")
        w, c = (time.perf_counter() - t0) / 20, (time.process_time() - c0) / 20
        if best is None or w < best[0]:
            best = (w, c, (st.builds - b0) / 20)
    out["step_ms"], out["step_cpu_ms"], out["builds_per_step"] = 1e3 * best[0], 1e3 * best[1], best[2]
    for t in ("", "_cpu"):
        out[f"rest{t}_ms"] = (out[f"step{t}_ms"] - out[f"force{t}_ms"] - out[f"copies{t}_ms"]
                              - out[f"check{t}_ms"] - best[2] * out[f"build{t}_ms"])
    return out


def memory(cells=63):
    """Peak traced memory (numpy's allocations, ``tracemalloc``) of binding
    the melt's pair stage and taking 10 verlet steps, against the state
    arrays (x, v, f of the user, the stage's copies) plus the neighbour list
    (``cells`` 63: 1,000,188 atoms)."""
    import tracemalloc
    s = melt_scene(cells)
    s.step(DT, 1, method="verlet")  # compiled, the list built once
    tracemalloc.start()
    s2 = melt_scene(cells)
    base = tracemalloc.get_traced_memory()[0]
    s2.step(DT, 10, method="verlet")
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    st = s2.plan().forces[0]
    n = s2.x.shape[0]
    state = 3 * s2.x.nbytes  # x, v and f, one copy each
    nlist = st.nl.nbr.nbytes + st.nl.ptr.nbytes
    return {"atoms": n, "peak_bytes": peak, "state_bytes": state, "list_bytes": nlist,
            "peak_over_state_plus_list": peak / (state + nlist)}


if __name__ == "__main__":
    if sys.argv[1:2] == ["memory"]:
        print(memory(*[int(v) for v in sys.argv[2:]]))
    elif sys.argv[1:2] == ["profile"]:
        print(profile(*[int(v) for v in sys.argv[2:]]))
    else:
        print(run(*[int(v) for v in sys.argv[1:]]))
