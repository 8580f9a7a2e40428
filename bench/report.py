"""Run the benchmark suite and print the README performance table.

    python -m bench.report            # full suite (several minutes)
    python -m bench.report --quick    # the CI tier
    python -m bench.report --json FILE  # table from an earlier
                                        # ``pytest bench/ --benchmark-json FILE``
    python -m bench.report --json FILE --save bench/results/NAME.json
                                        # and keep a small copy of it (names,
                                        # extra_info, min/median, machine)

Ratios are against the NumPy baseline of the same scene, dtype and N in the
same run.  The machine line comes from ``lscpu``; the load average is printed
because the timings mean little on a busy machine.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

from .conftest import machine


def run_suite(quick, extra):
    fd, path = tempfile.mkstemp(suffix=".json")
    os.close(fd)
    cmd = [sys.executable, "-m", "pytest", os.path.dirname(__file__), "--benchmark-only",
           "-q", "-p", "no:cacheprovider", f"--benchmark-json={path}"] + extra
    if quick:
        cmd += ["-m", "quick"]
    subprocess.run(cmd, check=False)
    return path


def table(data):
    rows = [b["extra_info"] | {"name": b["name"]} for b in data["benchmarks"]
            if "particle_steps_per_s" in b["extra_info"]]
    base = {(r["scene"], r["dtype"], r["particles"]): r["particle_steps_per_s"]
            for r in rows if r["path"] == "numpy"}
    out = ["| scene | path | method | dtype | N | M particle-steps/s | x NumPy | of bound |",
           "|---|---|---|---|---:|---:|---:|---:|"]
    order = {"numpy": 9}
    rows.sort(key=lambda r: (r["scene"], r["dtype"], r["particles"], order.get(r["path"], 0),
                             r["path"], r["method"]))
    for r in rows:
        b = base.get((r["scene"], r["dtype"], r["particles"]))
        ratio = f"{r['particle_steps_per_s'] / b:.1f}" if b and r["path"] != "numpy" else ""
        frac = f"{100 * r['fraction_of_bound']:.0f}%" if "fraction_of_bound" in r else ""
        out.append(f"| {r['scene']} | {r['path']} | {r['method']} | {r['dtype']} | "
                   f"{r['particles']:.0e} | {r['particle_steps_per_s'] / 1e6:,.1f} | {ratio} | "
                   f"{frac} |")
    other = [b for b in data["benchmarks"] if "particle_steps_per_s" not in b["extra_info"]]
    for b in other:
        info = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                         for k, v in b["extra_info"].items())
        out.append(f"\n- {b['name']}: {info}")
    return "\n".join(out)


def summary(data):
    """The README's compact tables: M particle-steps/s and x NumPy (same
    scene, dtype and N, same run)."""
    rows = [b["extra_info"] for b in data["benchmarks"] if "particle_steps_per_s" in b["extra_info"]
            and not _guard_row(b["extra_info"])]

    def rate(**kw):
        r = _find(rows, **kw)
        return r[0]["particle_steps_per_s"] if r else None

    def cell(v, base):
        if v is None:
            return "-"
        return f"{v / 1e6:,.0f} ({v / base:.0f}x)" if base else f"{v / 1e6:,.0f}"

    out = ["| scene | dtype | N | NumPy | per step (of bound) | time-fused, euler | "
           "time-fused, symplectic |", "|---|---|---:|---:|---:|---:|---:|"]
    for scene in ("rain", "gravity_only"):
        for dtype in ("float64", "float32"):
            for n in (10**4, 10**5, 10**6, 10**7):
                base = rate(scene=scene, dtype=dtype, particles=n, path="numpy")
                if base is None:
                    continue
                ps = _find(rows, scene=scene, dtype=dtype, particles=n, path="per-step")
                ps_cell = cell(ps[0]["particle_steps_per_s"], base) if ps else "-"
                if ps and "fraction_of_bound" in ps[0]:
                    ps_cell += f" {100 * ps[0]['fraction_of_bound']:.0f}%"
                fe = rate(scene=scene, dtype=dtype, particles=n, path="time-fused", method="euler")
                fs = rate(scene=scene, dtype=dtype, particles=n, path="time-fused",
                          method="symplectic_euler")
                out.append(f"| {scene} | {dtype} | {n:.0e} | {base / 1e6:,.0f} | {ps_cell} | "
                           f"{cell(fe, base)} | {cell(fs, base) if fs else '-'} |")
    methods = sorted({r["method"] for r in rows if r["scene"] == "cloth" and r["path"] != "numpy"})
    out += ["", "| cloth | N | NumPy (bincount) | " + " | ".join(methods) + " |",
            "|---|---:|---:|" + "---:|" * len(methods)]
    for dtype in ("float64", "float32"):
        for n in sorted({r["particles"] for r in rows if r["scene"] == "cloth"}):
            base = rate(scene="cloth", dtype=dtype, particles=n, path="numpy")
            if base is None:
                continue
            cells = [cell(rate(scene="cloth", dtype=dtype, particles=n, path="per-step",
                               method=m), base) for m in methods]
            out.append(f"| {dtype} | {n:.0e} | {base / 1e6:,.1f} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _guard_row(info):
    # bench/test_guard.py's rows measure the guard itself, not a scene's path
    return "guard" in info or info.get("path") == "guard passes"


def _find(rows, **kw):
    return [r for r in rows if all(r.get(k) == v for k, v in kw.items())]


def goals(data):
    """The issue's benchmark goals, each with the measured value and
    whether it is met (None where the run did not measure it)."""
    rows = [b["extra_info"] for b in data["benchmarks"] if not _guard_row(b["extra_info"])]
    out = []
    r = _find(rows, scene="rain", path="time-fused", method="euler", dtype="float64",
              particles=10**6)
    out.append(("rain 1e6 float64 forward Euler time-fused >= 2000 M particle-steps/s",
                f"{r[0]['particle_steps_per_s'] / 1e6:,.0f} M/s" if r else "not run",
                r[0]["particle_steps_per_s"] >= 2e9 if r else None))
    fr = [x for x in rows if "fraction_of_bound" in x and x.get("path") == "per-step"]
    if fr:
        worst = min(fr, key=lambda x: x["fraction_of_bound"])
        out.append(("per-step kernels >= 90% of the triad bound",
                    ", ".join(f"{x['scene']} {x['dtype']} {x['particles']:.0e}: "
                              f"{100 * x['fraction_of_bound']:.0f}%" for x in fr),
                    worst["fraction_of_bound"] >= 0.9))
    else:
        out.append(("per-step kernels >= 90% of the triad bound", "not run", None))
    r = _find(rows, scene="cloth", path="per-step", method="symplectic_euler",
              dtype="float64", particles=10**6)
    out.append(("cloth 1e6 symplectic Euler >= 50 M particle-steps/s",
                f"{r[0]['particle_steps_per_s'] / 1e6:,.1f} M/s" if r else "not run",
                r[0]["particle_steps_per_s"] >= 5e7 if r else None))
    r = [x for x in rows if x.get("particles") == 10**8 and "step_peak_over_state" in x]
    if r:
        m = r[0]
        out.append(("1e8 float32: steps within 24 GiB, peak <= 1.3x state above the interpreter",
                    f"state {m['state_GiB']:.2f} GiB, stepping peak {m['step_peak_GiB']:.2f} GiB "
                    f"({m['step_peak_over_state']:.2f}x), building peak "
                    f"{m['build_peak_GiB']:.2f} GiB ({m['build_peak_over_state']:.2f}x)",
                    m["step_peak_over_state"] <= 1.3 and m["step_peak_GiB"] < 24))
    else:
        out.append(("1e8 float32 within 24 GiB, peak <= 1.3x state", "not run", None))
    r = [x for x in rows if "warm_first_step_s" in x]
    if r:
        c = r[0]
        out.append(("fresh process, warm cache: start to first demo step <= 0.5 s",
                    f"{c['warm_first_step_best_s']:.2f} s best, {c['warm_first_step_s']:.2f} s "
                    f"median (floor: import numba + first cached call "
                    f"{c.get('floor_first_cached_call_best_s', float('nan')):.2f} s best; compile on an empty "
                    f"cache {c['compile_s']:.1f} s)",
                    c["warm_first_step_best_s"] <= 0.5))
    return out


def goals_table(data):
    yes = {True: "met", False: "**not met**", None: "not measured"}
    lines = ["| goal | measured | |", "|---|---|---|"]
    lines += [f"| {g} | {m} | {yes[ok]} |" for g, m, ok in goals(data)]
    return "\n".join(lines)


def small(data):
    """The part of a pytest-benchmark JSON that the tables are made from."""
    keep = ("min", "median", "max", "rounds")
    mi = data.get("machine_info", {})
    return {
        "datetime": data.get("datetime"),
        "commit": data.get("commit_info", {}).get("id"),
        "machine_info": {k: mi.get(k) for k in ("node", "processor", "python_version", "release")}
        | {"cpu": mi.get("cpu", {}).get("brand_raw")},
        "benchmarks": [{"name": b["name"], "extra_info": b["extra_info"],
                        "stats": {k: b["stats"][k] for k in keep}} for b in data["benchmarks"]],
    }


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bench.report")
    p.add_argument("--quick", action="store_true", help="the CI tier only")
    p.add_argument("--json", help="read this pytest-benchmark JSON instead of running")
    p.add_argument("--save", help="write the small form of the JSON here")
    p.add_argument("--summary", action="store_true", help="the README's compact tables")
    args, extra = p.parse_known_args(argv)
    load0 = os.getloadavg()
    path = args.json or run_suite(args.quick, extra)
    with open(path) as fh:
        data = json.load(fh)
    if args.save:
        with open(args.save, "w") as fh:
            json.dump(small(data), fh, indent=1)
    m = machine()
    loads = [b["extra_info"]["load_1min"] for b in data["benchmarks"]
             if "load_1min" in b["extra_info"]]
    print(f"\nMachine: {m['cpu']}, {m['cpus']} CPUs, {m['threads']} Numba threads")
    if loads:
        print(f"Load average (1 min) during the run: min {min(loads):.2f}, "
              f"median {sorted(loads)[len(loads) // 2]:.2f}, max {max(loads):.2f}")
    if not args.json:
        print(f"Load average before {load0[0]:.2f}, after {os.getloadavg()[0]:.2f}")
        print(f"Command: python -m bench.report{' --quick' if args.quick else ''}\n")
    else:
        print(f"Table from {args.json} (pytest-benchmark JSON)\n")
    print(summary(data) if args.summary else table(data))
    print()
    print(goals_table(data))


if __name__ == "__main__":
    main()
