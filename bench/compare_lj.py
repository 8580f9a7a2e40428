"""The LJ melt side by side: fastparticles (Scene API) and LAMMPS in one run.

``python -m bench.compare_lj [cells] [steps] [repeats]`` prints one line per
row: fastparticles with its rebuild rule (checked every step, rebuilt after
skin/2 of motion: LAMMPS's "exact" policy) on 1 and 2 threads, and LAMMPS
``lj/cut/omp`` with both policies of :data:`bench.lammps_ref.POLICIES` on the
same thread counts, alternating so that both see the same load.  Both start
from LAMMPS's own initial state (its ``velocity create``: uniform, not
Gaussian, velocities, so fewer fast atoms and fewer rebuilds than a Gaussian
start).  LAMMPS rows are left out when ``lammps`` is not importable (then
fastparticles starts from Gaussian velocities).
"""

import json
import os
import sys

from . import lj_melt


def rows(cells=20, steps=100, repeats=2):
    try:
        from . import lammps_ref as ref
        ref.load_lammps()
    except ImportError:
        ref = None
    out = []
    state = ref.lj_initial_state(cells) if ref is not None else None
    for threads in (1, 2):
        best = max((lj_melt.run(cells, steps, threads, state) for _ in range(repeats)),
                   key=lambda r: r["atom_steps_per_s"])
        out.append({"code": "fastparticles", "policy": "exact", "window": f"0-{steps}", **best,
                    "load_1min": os.getloadavg()[0]})
        print(json.dumps(out[-1]), flush=True)
        if ref is None:
            continue
        for policy in ("shipped", "exact"):
            r = ref.run_lj(cells, threads=threads, policy=policy, steps=steps, repeats=repeats)
            out.append({"code": "lammps lj/cut/omp", "policy": policy, "threads": threads,
                        "atoms": r["atoms"], "atom_steps_per_s": r["atom_steps_per_s"],
                        "fractions": r.get("fractions"),
                        "neighbor_builds": r.get("neighbor_builds"),
                        "load_1min": os.getloadavg()[0]})
            print(json.dumps(out[-1]), flush=True)
    return out


if __name__ == "__main__":
    rows(*[int(v) for v in sys.argv[1:]])
