"""The half-list LJ kernel (``lj_forces_half``): each pair inside a slot block
computed once, the same bits as the full-list kernel for any block count."""

import numpy as np
import pytest

from fastparticles.kernels import neighbors as nb
from fastparticles.kernels import pairs as kp

from test_pairs import EPS, HI, LO, RC, SIG, SKIN, force, liquid, lj_reference, soa  # noqa: F401



def sorted_grid(xs, cell, lo, hi, per):
    """The grid of a stage's last sort: ``(order, grid, xc, start, ntot)``
    with ``xc`` the positions in slot order and ``start`` each cell's first
    slot (the half-list build reads particles in the cells they were sorted
    under)."""
    from fastparticles.kernels import cells as kc
    order, grid = nb.cell_grid(xs, cell, lo, hi, per)
    xc = np.ascontiguousarray(xs[:, order])
    origin, inv_size, ncell = grid
    ntot = int(ncell.prod())
    cid = np.empty(xc.shape[1], np.int64)
    kc.cell_ids(xc, origin, inv_size, ncell, per, cid)
    start = np.empty(ntot + 1, np.int64)
    kc.counting_sort(cid, ntot, np.empty_like(order), start)
    return order, grid, xc, start, ntot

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


# --- the half list (neighbors.build_half) and its LJ kernel ---------------------------

def _stored(periodic, shift, seed=3, cell=1.3):
    """Particles stored in the cell order of a grid of ``cell``-wide cells
    (7 searched per axis of 9: the stencil does not wrap onto itself), then
    each moved by up to ``shift`` (many leave their cells): the positions
    now, the grid, the slots of each cell, the box and the largest move."""
    x, side = liquid(7, jitter=0.15, seed=seed)
    lo, hi = LO, LO + side
    xs = soa(lo + np.mod(x, side))
    per = np.array(periodic)
    order, grid, xc, start, ntot = sorted_grid(xs, cell, lo, hi, per)
    origin, inv_size, ncell = grid
    rng = np.random.default_rng(seed + 1)
    d = rng.normal(size=xc.shape)
    d *= shift * rng.uniform(0.0, 1.0, xc.shape[1]) / np.linalg.norm(d, axis=0)
    moved = xc + d
    lo_, hi_ = (lo, hi)
    L, iL = nb.image_arrays(lo_, hi_, per, xs.dtype)
    far2 = np.empty(ntot)
    ident = np.arange(xc.shape[1])
    dmax = nb.search_radii(moved, xc, ident, start, L, iL, RC + SKIN, far2)
    assert np.isclose(dmax, np.linalg.norm(d, axis=0).max(), rtol=1e-12)
    return moved, grid, start, per, (lo, hi), (far2, dmax)


@pytest.mark.parametrize("periodic", [(True, True, True), (False, True, False)])
@pytest.mark.parametrize("shift", [0.0, 0.6])
def test_half_list_is_the_upper_part_of_the_full_list(force, periodic, shift):
    xs, grid, start, per, (lo, hi), dmax = _stored(periodic, shift)
    L, iL = nb.image_arrays(lo, hi, per, xs.dtype)
    full = nb.build(xs, RC, SKIN, lo, hi, per)
    assert not (grid[2] <= 7).any()  # the search does not cover whole axes
    n = xs.shape[1]
    # the pairs, by brute force, agree with the full list
    pairs = 0
    for i in range(n):
        l = xs[:, [i]] - xs
        l -= L[:, None] * np.rint(l * iL[:, None])
        pairs += int(((l * l).sum(0) < (RC + SKIN) ** 2).sum()) - 1
    assert full.ptr[-1] == pairs
    upper = np.array([(full.nbr[full.ptr[i]:full.ptr[i + 1]] > i).sum() for i in range(n)])
    # count + fill; one pass where no row fits, where some do (filled again:
    # the others), where all fit exactly
    rng = np.random.default_rng(2)
    for caps in (None, np.zeros(n, np.int64), upper + rng.integers(-3, 3, n), upper.copy()):
        h = nb.build_half(xs, grid, start, RC, SKIN, per, L, iL, *dmax, caps)
        assert h.half and h.ptr[-1] * 2 == full.ptr[-1]
        for i in range(n):
            row = full.nbr[full.ptr[i]:full.ptr[i + 1]]
            assert np.array_equal(h.nbr[h.ptr[i]:h.ptr[i + 1]], row[row > i]), i
    if shift:  # the test moved particles out of the cells they are stored under
        origin, inv_size, ncell = grid
        cid = np.empty(n, np.int64)
        from fastparticles.kernels import cells as kc
        kc.cell_ids(xs, origin, inv_size, ncell, per, cid)
        cells_left = int((cid != np.repeat(np.arange(ncell.prod()), np.diff(start))).sum())
        assert cells_left > n // 10


@pytest.mark.parametrize("periodic", [(True, True, True), (False, True, False)])
def test_halflist_kernel_same_bits_as_full_list_for_any_block_count(force, periodic):
    xs, grid, start, per, (lo, hi), dmax = _stored(periodic, 0.6, seed=11)
    L, iL = nb.image_arrays(lo, hi, per, xs.dtype)
    full = nb.build(xs, RC, SKIN, lo, hi, per)
    h = nb.build_half(xs, grid, start, RC, SKIN, per, L, iL, *dmax)
    n = xs.shape[1]
    f0 = np.random.default_rng(9).normal(scale=2.0, size=xs.shape)
    ref = _full(xs, full, f0)
    for blocks in (1, 2, 3, 7, n, n + 5, 0):
        got = f0.copy()
        kp.lj_forces_halflist.pick(n)(xs, h.ptr, h.nbr, L, iL, RC * RC, EPS, SIG, blocks, got)
        assert np.array_equal(got.view(np.int64), ref.view(np.int64)), blocks


def test_lj_scene_runs_on_a_half_list_with_the_full_lists_bits():
    # the stage picks the half list for LJ alone and keeps the full list
    # when a contact or user pair force shares it; the trajectory (with
    # rebuilds and a renewed cell order) is the full-list path's, bit for bit
    import fastparticles as fp
    from fastparticles.forces import pairs as fpairs

    def scene(half):
        x, side = liquid(5, jitter=0.1, seed=4)
        v = np.random.default_rng(6).normal(0.0, 2.0, x.shape)
        s = fp.Scene()
        s.add_particles(x, v=v)
        s.add(fp.Box(LO, LO + side, periodic=(True, True, True)))
        s.add(fp.LennardJones(0.9, 1.0, 2.4, skin=0.25))  # in.lj's reduced units, nearly
        st = s.plan().forces[0]
        if not half:  # the full-list path, as the stage runs it for mixed scenes
            st._half_list = False
            st._lj = kp.lj_forces_half.pick(st.n)
            st._lj_blocks = st._lj is kp.lj_forces_half.parallel
        return s, st

    a, sa = scene(True)
    b, sb = scene(False)
    for s in (a, b):
        s.step(0.004, 150, method="verlet")
    assert sa.nl.half and not sb.nl.half
    assert sa.builds > 3 and sa.sorts > 1 and (sa.builds, sa.sorts) == (sb.builds, sb.sorts)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    assert fpairs.PairStage is type(sa)
    # energy reads only j > i, so it is the same on either list
    assert a.energy() == b.energy()


@pytest.mark.parametrize("other", ["contact", "float32"])
def test_full_list_kept_where_a_kernel_reads_full_rows(other):
    # Contact and the float32 LJ kernel read whole rows: no half list there
    import fastparticles as fp
    x, side = liquid(4, jitter=0.1, seed=2)
    s = fp.Scene(np.float32 if other == "float32" else np.float64)
    s.add_particles(x, radius=0.3 if other == "contact" else 0.0)
    s.add(fp.Box(LO, LO + side, periodic=(True, True, True)))
    s.add(fp.LennardJones(0.9, 1.0, 2.4, skin=0.25))
    if other == "contact":
        s.add(fp.Contact(50.0, 0.0, 0.0))
    s.step(0.002, 3, method="verlet")
    st = s.plan().forces[0]
    assert not st.nl.half
    rows = np.diff(st.nl.ptr)
    assert rows.sum() % 2 == 0 and rows.min() > 0  # every pair in both rows
