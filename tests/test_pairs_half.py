"""The half-list LJ kernel (``lj_forces_half``): each pair inside a slot block
computed once, the same bits as the full-list kernel for any block count."""

import numpy as np
import pytest

from fastparticles.kernels import neighbors as nb
from fastparticles.kernels import pairs as kp

from test_pairs import EPS, HI, LO, RC, SIG, SKIN, force, liquid, lj_reference, soa  # noqa: F401


def _case(periodic, n_side=4, seed=5):
    x, side = liquid(n_side, jitter=0.15, seed=seed)
    x = LO + np.mod(x, HI - LO)  # inside the test's box on its periodic axes
    xs = soa(x)
    return xs, nb.build(xs, RC, SKIN, LO, HI, periodic)


def _full(xs, nl, f0):
    f = f0.copy()
    kp.lj_forces.pick(xs.shape[1])(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC, EPS, SIG, f)
    return f


def _half(xs, nl, f0, blocks):
    f = f0.copy()
    kp.lj_forces_half.pick(xs.shape[1])(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC, EPS, SIG,
                                        blocks, f)
    return f


@pytest.mark.parametrize("periodic", [(True, True, True), (False, True, False)])
def test_half_list_same_bits_as_full_list_for_any_block_count(force, periodic):
    xs, nl = _case(periodic)
    n = xs.shape[1]
    # a nonzero accumulator: the pairs are added to what is there, in order
    f0 = np.random.default_rng(8).normal(scale=3.0, size=xs.shape)
    ref = _full(xs, nl, f0)
    ref_bits = ref.view(np.int64)
    # 1 block, a few uneven ones, one particle per block (every pair crosses),
    # more blocks than particles (empty blocks)
    for blocks in (1, 2, 3, 7, n, n + 5, 0):  # 0: taken as 1
        got = _half(xs, nl, f0, blocks)
        assert np.array_equal(got.view(np.int64), ref_bits), blocks
    # and the physics: the closed form -dU/dr summed over all pairs
    fr, _ = lj_reference(xs, periodic)
    np.testing.assert_allclose(ref - f0, fr, rtol=1e-9, atol=1e-9 * np.abs(fr).max())


def test_half_list_newton_third_law_and_cutoff(force):
    # two isolated pairs, one inside the cutoff, one beyond it but listed
    # (inside cutoff + skin): the inner pair's forces cancel exactly
    r_in, r_out = 1.3 * SIG, RC + 0.5 * SKIN
    x = np.array([[0.0, 0.0, 0.0], [r_in, 0.0, 0.0],
                  [30.0, 0.0, 0.0], [30.0, r_out, 0.0]])
    xs = soa(x)
    nl = nb.build(xs, RC, SKIN)
    assert nl.ptr[-1] == 4  # both pairs listed, each in both rows
    f = _half(xs, nl, np.zeros_like(xs), 1)
    s6 = (SIG / r_in) ** 6
    fx = 24 * EPS * s6 * (2 * s6 - 1) / r_in  # the force on 0 from 1 along -x
    np.testing.assert_allclose(f[0, 0], -fx, rtol=1e-12)
    assert f[0, 1] == -f[0, 0]
    assert not f[:, 2:].any() and not f[1:, :2].any()


def test_half_list_empty_and_single_particle(force):
    for n in (0, 1):
        xs = np.zeros((3, n)) + 0.25
        nl = nb.build(xs, RC, SKIN)
        f = np.full((3, n), 0.5)
        for blocks in (1, 2):
            assert np.array_equal(_half(xs, nl, f, blocks), f)
