"""Threading layers and wait policies, on the machine as it is and loaded.

    python -m bench.threading_layers [--reps 3] [--budget 300] [--json PATH]

Each configuration (Numba threading layer, OpenMP wait policy, thread count)
runs in a fresh process, since all three are fixed when Numba loads.  The
process times a few bench scenes (``bench.scenes``) and prints the median
wall time of several calls per scene.  The sweep runs twice: as the machine
is, and with two busy-loop processes started here (each ends by itself after
a bounded time, and is killed at the end in any case) to stand for other work
on the same cores.  The table gives, for each configuration, the time with 2
threads divided by the time with 1 thread in the same conditions (below 1:
the second thread helps; above 1: it hurts): the median over repeats of the
ratio of a back-to-back pair of processes, with its range so that the noise
of a shared machine can be judged, and the median times per call.  After the
first repeat no pair starts past ``--budget`` seconds, so a full sweep takes
about that long unless the machine is so busy that one repeat takes longer.

"omp spin" is libgomp's own default (OMP_WAIT_POLICY unset: a waiting
thread spins ``GOMP_SPINCOUNT`` = 300000 times before it sleeps).  It is set
here through ``GOMP_SPINCOUNT=300000``, libgomp's documented default, because
fastparticles fills in ``OMP_WAIT_POLICY=PASSIVE`` when neither variable is
set.  What fastparticles picks with nothing set is printed first.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

# (scene, N, method, dt, steps per call); rain is the time-fused path.
SCENES = [
    ("rain", 10_000, "euler", 1e-3, 1000),
    ("rain", 1_000_000, "euler", 1e-3, 30),
    ("cloth", 10_000, "symplectic_euler", 1e-4, 50),
    ("cloth", 100_000, "symplectic_euler", 1e-4, 10),
    ("demo", 21_600, "symplectic_euler", 1e-3, 100),
]
CALLS = 4  # timed calls per scene and process (after one untimed call)

# libgomp / Numba variables the configurations set; all others are inherited.
CONTROLLED = ("NUMBA_THREADING_LAYER", "OMP_WAIT_POLICY", "GOMP_SPINCOUNT",
              "NUMBA_NUM_THREADS", "FASTPARTICLES_THREADS", "KMP_BLOCKTIME")
CONFIGS = {
    "omp spin": {"NUMBA_THREADING_LAYER": "omp", "GOMP_SPINCOUNT": "300000"},
    "omp passive": {"NUMBA_THREADING_LAYER": "omp", "OMP_WAIT_POLICY": "PASSIVE"},
    "omp spin 10k": {"NUMBA_THREADING_LAYER": "omp", "GOMP_SPINCOUNT": "10000"},
    "omp spin 30k": {"NUMBA_THREADING_LAYER": "omp", "GOMP_SPINCOUNT": "30000"},
    "workqueue": {"NUMBA_THREADING_LAYER": "workqueue"},
}
BUSY = 2           # busy-loop processes of the loaded sweep
BUSY_LIFE = 600.0  # [s] each ends by itself after this, should the parent die


def worker():
    """In the child: time each scene, print one JSON line."""
    import numba
    import numpy as np

    from fastparticles.demo import demo_scene

    from . import scenes

    out = {}
    for name, n, method, dt, steps in SCENES:
        s = demo_scene() if name == "demo" else getattr(scenes, name)(n, np.float64)
        s.step(dt, n=steps, method=method)  # load the kernels, start the threads
        times = []
        for _ in range(CALLS):
            t = time.perf_counter()
            s.step(dt, n=steps, method=method)
            times.append(time.perf_counter() - t)
        out[f"{name} {n}"] = statistics.median(times)
    out["layer"] = numba.threading_layer()
    out["threads"] = numba.get_num_threads()
    out["wait"] = os.environ.get("OMP_WAIT_POLICY", "unset")
    print(json.dumps(out))


def run_config(config, threads, timeout):
    env = {k: v for k, v in os.environ.items() if k not in CONTROLLED}
    env.update(CONFIGS.get(config, {}), NUMBA_NUM_THREADS=str(threads))
    res = subprocess.run([sys.executable, "-m", "bench.threading_layers", "--worker"],
                         env=env, capture_output=True, text=True, timeout=timeout,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if res.returncode != 0:
        raise RuntimeError(f"{config} x{threads} failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def start_load():
    code = f"import time\ne = time.time() + {BUSY_LIFE}\nwhile time.time() < e: pass"
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(BUSY)]


def stop_load(procs):
    for p in procs:
        p.kill()
    for p in procs:
        p.wait()


def machine():
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in text.splitlines()
                     if line.startswith("Model name"))
    except Exception:
        model = "unknown"
    return model, len(os.sched_getaffinity(0))


def sweep(configs, reps, timeout, deadline):
    """{(config, threads): [result per repeat]}.  Repeats are interleaved, and
    the 1- and 2-thread runs of a configuration are back to back, so that a
    burst of outside load falls on both of a pair more often than not.  After
    the first repeat, no pair is started past ``deadline``."""
    res = {}
    for r in range(reps):
        for c in configs:
            if r > 0 and time.time() > deadline:
                print(f"  time budget spent in repeat {r + 1}", flush=True)
                return res
            for t in (1, 2):
                res.setdefault((c, t), []).append(run_config(c, t, timeout))
    return res


def ratios(res, c, k):
    """t(2 threads) / t(1 thread) of each repeat's pair."""
    return [two[k] / one[k] for one, two in zip(res[(c, 1)], res[(c, 2)])]


def table(results, configs):
    keys = [f"{name} {n}" for name, n, *_ in SCENES]
    lines = []
    for load, res in results.items():
        lines.append(f"\n{load}: t(2 threads) / t(1 thread), median [min-max] over "
                     "repeats; t1, t2: median ms per call")
        lines.append(f"{'scene':>14} " + " ".join(f"{c:>32}" for c in configs))
        for k in keys:
            cells = []
            for c in configs:
                q = ratios(res, c, k)
                t1 = 1e3 * statistics.median(r[k] for r in res[(c, 1)])
                t2 = 1e3 * statistics.median(r[k] for r in res[(c, 2)])
                cells.append(f"{statistics.median(q):5.2f} [{min(q):4.2f}-{max(q):5.2f}] "
                             f"{t1:5.0f} {t2:5.0f}")
            lines.append(f"{k:>14} " + " ".join(f"{c:>32}" for c in cells))
        used = {c: f"{res[(c, 2)][0]['layer']}, {len(res[(c, 2)])} repeats" for c in configs}
        lines.append(f"{'layer used':>14} " + " ".join(f"{used[c]:>32}" for c in configs))
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--reps", type=int, default=3, help="processes per configuration")
    p.add_argument("--budget", type=float, default=300.0,
                   help="[s] stop starting repeats after this long")
    p.add_argument("--json", help="also write the raw results here")
    args = p.parse_args(argv)
    if args.worker:
        return worker()
    if args.reps < 1:
        p.error("--reps: at least 1")
    model, cores = machine()
    print(f"machine: {model}, {cores} cores available, load {os.getloadavg()[0]:.2f}",
          flush=True)
    configs = list(CONFIGS)
    try:
        import tbb  # noqa: F401  (Numba's tbb layer needs the tbb package)
        CONFIGS["tbb"] = {"NUMBA_THREADING_LAYER": "tbb"}
        configs.insert(2, "tbb")
    except ImportError:
        print("tbb: not installed, not measured")
    t0 = time.time()
    # compile or load the cache once; show what fastparticles picks by itself
    default = run_config(None, 2, timeout=1800)
    print(f"fastparticles default: {default['layer']} layer, OMP_WAIT_POLICY="
          f"{default['wait']}, {default['threads']} threads", flush=True)
    deadline = t0 + args.budget
    per_load = 0.4 * (deadline - time.time())  # the loaded sweep is the slower
    results = {}
    print("sweep on the machine as it is ...", flush=True)
    results["as is"] = sweep(configs, args.reps, 300, time.time() + per_load)
    print(f"loaded sweep ({BUSY} busy-loop processes) ...", flush=True)
    procs = start_load()
    try:
        time.sleep(0.5)
        results["loaded"] = sweep(configs, args.reps, 300, deadline)
    finally:
        stop_load(procs)
    print(table(results, configs))
    print(f"\n{time.time() - t0:.0f} s in all; load now {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({load: {f"{c} x{t}": v for (c, t), v in res.items()}
                       for load, res in results.items()}, f, indent=1)
    return results


if __name__ == "__main__":
    main()
