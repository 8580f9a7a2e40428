"""The pair stage's internal cell order (issue 11, locality): the user's
arrays keep the user's order, the order is a permutation renewed after
large displacements, and the bits depend neither on the skin nor on when the
list is rebuilt or the order renewed by a forced rebuild."""

import numpy as np
import pytest

import fastparticles as fp
from fastparticles.forces.pairs import REORDER_SHIFT

from test_interactions import EPS, LO, RC, SIDE, SIG, lattice, lj_brute


def _scene(x, v, skin=None, periodic=(True, True, True)):
    s = fp.Scene()
    s.add_particles(x, v=v)
    s.add(fp.Box(LO, LO + SIDE, periodic=periodic))
    s.add(fp.LennardJones(EPS, SIG, RC, skin=skin))
    return s


def _state(seed=21, scramble=True):
    x = lattice(4, SIDE / 4, LO, 0.2, seed)
    rng = np.random.default_rng(seed)
    if scramble:  # the user's order has nothing to do with space
        x = x[rng.permutation(len(x))]
    return x, rng.normal(0, 0.6, x.shape)


def test_user_order_kept_and_order_is_a_permutation():
    x, v = _state()
    s = _scene(x, v)
    f = s.f
    st = s.plan().forces[0]
    n = len(x)
    assert np.array_equal(np.sort(st.order), np.arange(n))
    assert not np.array_equal(st.order, np.arange(n))  # really reordered inside
    np.testing.assert_array_equal(s.x, x)  # nothing the user sees moved
    ref, _ = lj_brute(x, (True, True, True), SIDE)
    np.testing.assert_allclose(f, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_same_forces_for_any_user_order():
    x, v = _state(scramble=False)
    p = np.random.default_rng(3).permutation(len(x))
    a = _scene(x, v).f
    b = _scene(x[p], v[p]).f
    # the same cells, the same pairs: equal to round-off of the sum's order
    np.testing.assert_allclose(b, a[p], rtol=1e-13, atol=1e-13 * np.abs(a).max())


def test_order_renewed_after_large_motion_bits_independent_of_skin():
    x, v = _state(seed=5)
    runs = []
    for skin in (0.04, 0.5):
        s = _scene(x, 4.0 * v, skin=skin)
        s.step(0.002, 400, method="verlet")
        st = s.plan().forces[0]
        runs.append((s.x.tobytes(), s.v.tobytes(), st.sorts, st.builds))
    assert runs[0][2] == runs[1][2] >= 2  # renewed, at the same steps for both skins
    assert runs[0][3] > runs[1][3]
    assert runs[0][:2] == runs[1][:2]
    assert REORDER_SHIFT > 0


def test_forced_rebuilds_keep_the_bits():
    x, v = _state(seed=8)
    out = []
    for force_every in (None, 3):
        s = _scene(x, v, periodic=(True, False, True))
        for k in range(60):
            if force_every and k % force_every == 0:
                s.plan().forces[0].nl = None  # an extra rebuild: the same list
            s.step(0.002, 1, method="verlet")
        out.append((s.x.tobytes(), s.v.tobytes(), s.plan().forces[0].builds))
    assert out[1][2] > out[0][2]
    assert out[0][:2] == out[1][:2]


@pytest.mark.parametrize("periodic", [(False, False, False), (True, True, True)])
def test_energy_in_user_terms(periodic):
    x, v = _state(seed=9)
    s = _scene(x, v, periodic=periodic)
    _, u = lj_brute(x, periodic, SIDE)
    assert s.energy().potential == pytest.approx(u, rel=1e-12)
