"""Neighbor-list build and Lennard-Jones forces on an LJ liquid.

The LAMMPS ``bench/in.lj`` setup: fcc lattice at reduced density 0.8442
(slightly jittered), periodic box, cutoff 2.5 sigma, skin 0.3 sigma.  Both
should grow like N.  ``lj_md_step`` is a build amortised over 10 steps plus
one force evaluation: LAMMPS rebuilds about every 10 steps on this problem.
"""

import numpy as np
import pytest

from fastparticles.kernels import neighbors as nb
from fastparticles.kernels import pairs as kp

from .conftest import run_bench

Q = pytest.mark.quick
F = pytest.mark.full
SIZES = [pytest.param(6, marks=Q, id="864"), pytest.param(14, id="10976"),
         pytest.param(29, id="97556"), pytest.param(63, marks=F, id="1000188")]
RC, SKIN, DENSITY = 2.5, 0.3, 0.8442
REBUILD_EVERY = 10


def lj_liquid(n_side, seed=0):
    a = (4 / DENSITY) ** (1 / 3)
    g = np.stack(np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    x = ((g[:, None, :] + basis[None]) * a).reshape(-1, 3)
    x += np.random.default_rng(seed).normal(scale=0.05, size=x.shape)
    side = n_side * a
    xs = np.ascontiguousarray(x.T)
    box = dict(lo=np.zeros(3), hi=np.full(3, side), periodic=(True, True, True))
    nb.wrap.pick(xs.shape[1])(xs, box["lo"], box["hi"], np.ones(3, bool))
    return xs, box


def _rounds(n_side):
    return 3 if n_side >= 60 else 5


@pytest.mark.parametrize("n_side", SIZES)
def test_neighbor_build(benchmark, n_side):
    xs, box = lj_liquid(n_side)
    n = xs.shape[1]
    run_bench(benchmark, lambda: nb.build(xs, RC, SKIN, **box), particles=n, steps=1,
              rounds=_rounds(n_side),
              info=dict(scene="lj_liquid", path="neighbor_build", cutoff=RC, skin=SKIN))


@pytest.mark.parametrize("n_side", SIZES)
def test_lj_forces(benchmark, n_side):
    xs, box = lj_liquid(n_side)
    n = xs.shape[1]
    nl = nb.build(xs, RC, SKIN, **box)
    f = np.zeros_like(xs)
    k = kp.lj_forces.pick(n)

    def go():
        f[:] = 0
        k(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC, 1.0, 1.0, f)

    run_bench(benchmark, go, particles=n, steps=1, rounds=_rounds(n_side),
              info=dict(scene="lj_liquid", path="lj_forces", cutoff=RC, skin=SKIN,
                        pairs_per_particle=nl.nbr.shape[0] / n))


@pytest.mark.parametrize("n_side", SIZES)
def test_lj_md_step(benchmark, n_side):
    xs, box = lj_liquid(n_side)
    n = xs.shape[1]
    f = np.zeros_like(xs)
    k = kp.lj_forces.pick(n)

    def go():
        for s in range(REBUILD_EVERY):
            if s == 0:
                nl = nb.build(xs, RC, SKIN, **box)
            f[:] = 0
            k(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC, 1.0, 1.0, f)

    run_bench(benchmark, go, particles=n, steps=REBUILD_EVERY, rounds=_rounds(n_side),
              info=dict(scene="lj_liquid", path="build/10 + lj_forces", cutoff=RC,
                        skin=SKIN))
