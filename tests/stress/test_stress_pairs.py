"""Pair forces at scale (issue: "works for 0, 1 and 10^7 particles").

The 10^7-particle LJ liquid is in the full stress tier (``-m stress``: 77 s
and a peak RSS of 5.9 GB, the test's own arrays included, on the 2-core Xeon
VM); a 16,384-particle copy of the same checks runs in the quick tier.  A brute-force reference over 10^7 particles is out of reach,
so the forces of a random sample of particles are checked against a direct
sum over every particle (minimum image), and the total force against zero
(Newton's third law: the pair forces sum to round-off).
"""

import numpy as np
import pytest

import fastparticles as fp

STRESS = pytest.mark.stress
RC, SKIN = 2.5, 0.3


def _fcc_liquid(cells, seed=3):
    # fcc at the LJ melt's density 0.8442, each atom jittered by 0.05 sigma
    a = (4 / 0.8442) ** (1 / 3)
    g = np.arange(cells) * a
    corner = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    x = (corner + basis).reshape(-1, 3)
    x += np.random.default_rng(seed).uniform(-0.05, 0.05, x.shape)
    return x, cells * a


def _direct(x, i, side):
    # The LJ force on particle i from every other particle (minimum image).
    l = x[i] - x
    l -= side * np.rint(l / side)
    r2 = (l * l).sum(1)
    r2[i] = np.inf
    inside = r2 < RC * RC
    s6 = np.where(inside, 1.0 / r2 ** 3, 0.0)
    ff = np.where(inside, 24 * s6 * (2 * s6 - 1) / r2, 0.0)
    return (ff[:, None] * l).sum(0)


def _check(cells, samples):
    x, side = _fcc_liquid(cells)
    s = fp.Scene()
    s.add_particles(x)
    s.add(fp.Box((0, 0, 0), (side, side, side)))
    s.add(fp.LennardJones(1.0, 1.0, RC, skin=SKIN))
    f = s.f
    assert f.shape == x.shape and np.all(np.isfinite(f))
    rng = np.random.default_rng(5)
    for i in rng.choice(len(x), samples, replace=False):
        np.testing.assert_allclose(f[i], _direct(x, i, side), rtol=1e-10, atol=1e-10)
    # Newton's third law: the forces sum to zero up to the rounding of the
    # per-particle sums.
    assert np.abs(f.sum(0)).max() <= 1e-9 * np.abs(f).sum()
    s.step(0.002, 3, method="verlet")
    assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))
    assert np.abs(s.v.sum(0)).max() <= 1e-9 * np.abs(s.v).sum()


def test_lj_liquid_quick():
    _check(16, 16)  # 16,384 particles


@STRESS
def test_lj_liquid_ten_million():
    _check(136, 24)  # 10,061,824 particles
