"""Pair-force benchmarks of issue 11 (pytest-benchmark rows, no timing asserted).

* ``test_lj_melt``: LAMMPS's LJ melt (``bench/in.lj``: fcc, density 0.8442,
  cutoff 2.5, skin 0.3, velocity Verlet, dt 0.005, T 3) through the Scene
  API, 1 and 2 threads; ``test_lj_melt_lammps``: the same melt in LAMMPS
  ``lj/cut/omp`` with its shipped and its exact neighbour policy in the same
  run (skipped without ``lammps``).  fastparticles' own policy is LAMMPS's
  exact one (checked every step, rebuilt after skin/2 of motion).
* ``test_granular`` / ``test_granular_lammps``: spheres (d = 1, m = 1)
  settling under gravity in a box with ``Contact`` (symplectic Euler) and
  LAMMPS ``gran/hooke`` with the same pair parameters
  (``lammps_ref.GRAN``; LAMMPS's walls are ``wall/gran``, ours planes).
* ``test_stage_scaling``: one list build and one LJ force evaluation of the
  pair stage from 1e3 to 1e6 particles (1e7: ``-m slow``), to check O(N).

Quick tier (``-m quick``): the small sizes only.
"""

import os

import numpy as np
import pytest

import fastparticles as fp

from . import lj_melt
from .conftest import run_bench

Q = pytest.mark.quick
F = pytest.mark.full
S = pytest.mark.slow
MELT = [pytest.param(6, marks=Q, id="864"), pytest.param(20, id="32000")]
THREADS = [1, 2]


def _lammps():
    try:
        from . import lammps_ref as ref
        ref.load_lammps()
        return ref
    except ImportError:
        pytest.skip("lammps is not importable (pip install '.[lammps]')")


@pytest.fixture
def threads_set():
    old = fp.get_threads()
    yield fp.set_threads
    fp.set_threads(old)


@pytest.mark.parametrize("threads", THREADS)
@pytest.mark.parametrize("cells", MELT)
def test_lj_melt(benchmark, cells, threads, threads_set):
    threads_set(threads)
    s = lj_melt.melt_scene(cells)
    s.step(lj_melt.DT, 20, method="verlet")  # the one-pass build loaded too
    steps = 100 if cells >= 20 else 20
    rate = run_bench(benchmark, lambda: s.step(lj_melt.DT, steps, method="verlet"),
                     particles=s.x.shape[0], steps=steps, rounds=3,
                     info=dict(scene="lj_melt", code="fastparticles", policy="exact",
                               threads=threads, method="verlet"))
    benchmark.extra_info["builds"] = s.plan().forces[0].builds
    assert rate > 0


@pytest.mark.parametrize("policy", ["shipped", "exact"])
@pytest.mark.parametrize("threads", THREADS)
def test_lj_melt_lammps(benchmark, threads, policy):
    ref = _lammps()
    out = {}

    def go():
        out.update(ref.run_lj(20, threads=threads, policy=policy, steps=100))

    benchmark.pedantic(go, rounds=2, iterations=1, warmup_rounds=0)
    benchmark.extra_info.update(scene="lj_melt", code="lammps lj/cut/omp", policy=policy,
                                threads=threads, particles=out["atoms"],
                                particle_steps_per_s=out["atom_steps_per_s"],
                                load_1min=os.getloadavg()[0])
    assert out["atom_steps_per_s"] > 0


def granular_scene(n):
    """``n`` spheres (d = 1, m = 1) in a dense column on the floor of a box of
    planes (lammps_ref.granular_box), gravity 1, Contact kn = 2000, gn = 25,
    mu = 0.5 (lammps_ref.GRAN)."""
    from . import lammps_ref as ref
    g = ref.GRAN
    width, height, x = ref.granular_box(n)
    s = fp.Scene()
    s.add_particles(x, mass=g["mass"], radius=0.5 * g["d"])
    s.add(fp.Gravity((0.0, 0.0, -g["g"])))
    s.add(fp.Contact(g["kn"], g["gn"], g["mu"]))
    for p, nrm in (((0, 0, 0), (0, 0, 1)), ((0, 0, 0), (1, 0, 0)), ((0, 0, 0), (0, 1, 0)),
                   ((width, 0, 0), (-1, 0, 0)), ((0, width, 0), (0, -1, 0))):
        s.add(fp.Plane(p, nrm, restitution=0.3, friction=0.5))
    return s


@pytest.mark.parametrize("threads", THREADS)
@pytest.mark.parametrize("n", [pytest.param(2000, marks=Q, id="2000"),
                               pytest.param(100_000, id="1e5"),
                               pytest.param(1_000_000, marks=F, id="1e6")])
def test_granular(benchmark, n, threads, threads_set):
    from . import lammps_ref as ref
    threads_set(threads)
    s = granular_scene(n)
    dt = ref.GRAN["dt"]
    s.step(dt, 1, method="symplectic_euler")
    steps = 50
    rate = run_bench(benchmark, lambda: s.step(dt, steps, method="symplectic_euler"),
                     particles=n, steps=steps, rounds=3,
                     info=dict(scene="granular", code="fastparticles", threads=threads,
                               method="symplectic_euler"))
    assert rate > 0


@pytest.mark.parametrize("threads", THREADS)
@pytest.mark.parametrize("n", [pytest.param(100_000, id="1e5"),
                               pytest.param(1_000_000, marks=F, id="1e6")])
def test_granular_lammps(benchmark, n, threads):
    ref = _lammps()
    out = {}

    def go():
        out.update(ref.run_granular(n, threads=threads, steps=50))

    benchmark.pedantic(go, rounds=1, iterations=1, warmup_rounds=0)
    benchmark.extra_info.update(scene="granular", code="lammps gran/hooke/omp",
                                threads=threads, particles=n,
                                particle_steps_per_s=out["particle_steps_per_s"],
                                load_1min=os.getloadavg()[0])
    assert out["particle_steps_per_s"] > 0


@pytest.mark.parametrize("n", [pytest.param(1_000, marks=Q, id="1e3"),
                               pytest.param(10_000, id="1e4"),
                               pytest.param(100_000, id="1e5"),
                               pytest.param(1_000_000, marks=F, id="1e6"),
                               pytest.param(10_000_000, marks=S, id="1e7")])
@pytest.mark.parametrize("part", ["build", "force"])
def test_stage_scaling(benchmark, n, part):
    cells = max(2, round((n / 4) ** (1 / 3)))
    s = lj_melt.melt_scene(cells)
    _ = s.f  # bind: sort, build, compile
    st = s.plan().forces[0]
    if part == "build":
        xs = np.ascontiguousarray(s.x.T)

        def go():  # the stage's own rebuild (the half list for this LJ-only scene)
            st.nl = None
            st.neighbors(xs)
    else:
        f = np.zeros_like(st.xc)

        def go():
            st.lj_into(f)
    run_bench(benchmark, go, particles=s.x.shape[0], steps=1, rounds=3,
              info=dict(scene="lj_melt", path="pair stage " + part,
                        pairs_per_particle=st.nl.nbr.shape[0] / s.x.shape[0]))
