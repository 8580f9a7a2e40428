"""Run the benchmark suite and print the README performance table.

    python -m bench.report            # full suite (several minutes)
    python -m bench.report --quick    # the CI tier
    python -m bench.report --json FILE  # table from an earlier
                                        # ``pytest bench/ --benchmark-json FILE``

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


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bench.report")
    p.add_argument("--quick", action="store_true", help="the CI tier only")
    p.add_argument("--json", help="read this pytest-benchmark JSON instead of running")
    args, extra = p.parse_known_args(argv)
    load0 = os.getloadavg()
    path = args.json or run_suite(args.quick, extra)
    with open(path) as fh:
        data = json.load(fh)
    m = machine()
    print(f"\nMachine: {m['cpu']}, {m['cpus']} CPUs, {m['threads']} Numba threads; "
          f"load average (1 min) {load0[0]:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"Command: python -m bench.report{' --quick' if args.quick else ''}\n")
    print(table(data))


if __name__ == "__main__":
    main()
