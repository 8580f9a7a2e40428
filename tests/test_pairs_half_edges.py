"""Edge cases of the half list (LJ-only float64 scenes: ``build_half``,
``search_radii``, ``lj_forces_halflist``), each checked against the O(N^2)
NumPy brute force of ``test_interactions`` and, for trajectories, against the
full-list path of the same scene bit for bit.

Every scene here has only Lennard-Jones pair forces and float64, so the stage
takes the half list; each test asserts it (``st.nl.half``).  The values
(eps, sigma, cutoff, skin, box) differ from every default.
"""

import math
import warnings

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import _jit
from fastparticles.kernels import neighbors as nb
from fastparticles.kernels import pairs as kp

from test_interactions import lattice, lj_brute
from test_pairs_half import sorted_grid

EPS, SIG, RC, SKIN = 0.85, 1.1, 2.5, 0.3


@pytest.fixture(params=["serial", "parallel"])
def kernels(request, monkeypatch):
    """The serial kernels, or the parallel ones on 2 threads (2 blocks of
    slots in the LJ kernel, chunks in the list passes, even for 0-2 particles)."""
    monkeypatch.setattr(_jit, "FORCE", request.param)
    old = fp.get_threads()
    fp.set_threads(2 if request.param == "parallel" else 1)
    yield request.param
    fp.set_threads(old)


def _scene(x, v=None, lo=None, hi=None, periodic=None, skin=SKIN, shift=False):
    s = fp.Scene()
    s.add_particles(np.asarray(x, float).reshape(-1, 3),
                    v=None if v is None else np.asarray(v, float).reshape(-1, 3))
    if periodic is not None:
        s.add(fp.Box(lo, hi, periodic=periodic))
    s.add(fp.LennardJones(EPS, SIG, RC, skin=skin, shift=shift))
    return s


def _stage(s):
    return s.plan().forces[0]


def _full_list(st):
    """The full-list path of the stage, as it runs for scenes with a Contact
    or PairForce beside the LJ (the full list, ``lj_forces_half``)."""
    st._half_list = False
    st._lj = kp.lj_forces_half.pick(st.n)
    st._lj_blocks = st._lj is kp.lj_forces_half.parallel


def _check_brute(s, periodic=(False, False, False), L=np.zeros(3), shift=False):
    x = s.x.copy()
    f_ref, e_ref = lj_brute(x, periodic, L, EPS, SIG, RC, shift)
    scale = np.abs(f_ref).max() if f_ref.size else 0.0
    np.testing.assert_allclose(s.f, f_ref, rtol=1e-10, atol=1e-10 * scale)
    assert s.energy().potential == pytest.approx(e_ref, rel=1e-11, abs=1e-300)
    st = _stage(s)
    assert st.nl is not None and st.nl.half
    return f_ref, e_ref


def _liquid(k, spacing, origin, jitter, seed):
    return lattice(k, spacing, np.asarray(origin, float), jitter, seed)


# -- sizes and pairs at the cutoff ------------------------------------------------------

@pytest.mark.parametrize("n", [0, 1])
@pytest.mark.parametrize("periodic", [None, (True, False, True)])
def test_zero_and_one_particle(n, periodic, kernels):
    lo, hi = np.array([-2.0, 0.0, 1.0]), np.array([6.0, 7.5, 8.0])
    s = _scene(np.full((n, 3), 0.75) + lo, np.full((n, 3), 0.4), lo, hi, periodic)
    assert s.f.shape == (n, 3) and not s.f.any()
    assert s.energy().potential == 0.0
    st = _stage(s)
    assert st.nl.half and st.nl.ptr.shape == (n + 1,) and st.nl.ptr[-1] == 0
    s.step(0.01, 7, method="verlet")
    # no force: a free particle moves in a straight line (wrapped on a periodic axis)
    if n:
        want = lo + 0.75 + 0.07 * 0.4
        assert np.allclose(s.x[0, 1], want[1], rtol=1e-13)
    assert s.energy().potential == 0.0


def test_two_particles_exactly_at_the_cutoff_and_across_the_boundary(kernels):
    # box [0, 8) periodic on x: every value below is a binary fraction, so
    # the minimum image of 1.0 - 6.5 is exactly 2.5 = RC (r2 == rc2: out,
    # the kernels' r2 < rc2) and the second pair, 2^-20 closer, is in
    lo, hi = np.zeros(3), np.array([8.0, 40.0, 40.0])
    d = 2.0 ** -20
    x = [[1.0, 1.0, 1.0], [6.5, 1.0, 1.0],             # across the x boundary, at RC
         [1.0, 10.0, 1.0], [6.5 + d, 10.0, 1.0],       # across it, just inside
         [1.0, 20.0, 1.0], [1.0, 20.0, 1.0 + RC],      # free axis, exactly at RC
         [1.0, 30.0, 1.0], [1.0, 30.0 + RC - d, 1.0]]  # free axis, just inside
    per = (True, False, False)
    s = _scene(x, lo=lo, hi=hi, periodic=per)
    f_ref, e_ref = _check_brute(s, per, hi - lo)
    f = s.f
    assert not f[[0, 1, 4, 5]].any()  # exactly at the cutoff: no force at all
    assert f[2, 0] != 0 and f[6, 1] != 0
    assert f[2, 0] == -f[3, 0] and f[6, 1] == -f[7, 1]  # each pair computed once
    # the pair across the boundary pushes 2 towards +x (its partner's image
    # is at 6.5 + d - 8 < 1.0, and r < r_min: repulsive)
    r = RC - d
    s6 = (SIG / r) ** 6
    assert f[2, 0] == pytest.approx(24 * EPS * s6 * (2 * s6 - 1) / r, rel=1e-12)
    assert e_ref == pytest.approx(2 * 4 * EPS * (s6 * s6 - s6), rel=1e-12)


def test_two_particles_approaching_across_the_boundary(kernels):
    # exactly 2 particles, exactly at the cutoff through the x boundary of
    # [0, 8), approaching: no force at first, then the brute force's as the
    # pair comes in (rebuilds of a list of one pair)
    lo, hi = np.zeros(3), np.full(3, 8.0)
    per = (True, True, True)
    s = _scene([[1.0, 2.0, 3.0], [6.5, 2.0, 3.0]], [[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]],
               lo, hi, per)
    assert not s.f.any() and s.energy().potential == 0.0
    assert _stage(s).nl.ptr.tolist() == [0, 1, 1]  # listed (within the skin), once
    s.step(0.01, 40, method="verlet")
    assert s.x[0, 0] < 1.0 and s.x[1, 0] > 6.5  # they moved towards each other
    f_ref, _ = _check_brute(s, per, hi - lo)
    # about 2.1 apart (beyond r_min = 2^(1/6) sigma): 0 is pulled towards its
    # partner's image at -x; and each pair is computed once
    r = 8.0 - (s.x[1, 0] - s.x[0, 0])
    assert 2 ** (1 / 6) * SIG < r < RC and f_ref[0, 0] < 0 and s.f[0, 0] == -s.f[1, 0]


# -- all in one cell, one far away, nearly flat clusters ---------------------------------

def test_all_particles_in_one_cell(kernels):
    rng = np.random.default_rng(21)
    x = rng.random((40, 3)) * 0.9 * SIG - 3.0
    s = _scene(x)
    f_ref, _ = _check_brute(s)
    assert np.abs(f_ref).max() > 1.0  # overlapping: large forces, all listed
    st = _stage(s)
    assert st.nl.ptr[-1] == 40 * 39 // 2  # every pair once


@pytest.mark.parametrize("flat", [1e-12, 1e-300])
def test_nearly_flat_cluster(flat, kernels):
    # extents of 1e-12 m (and a subnormal-ish 1e-300) on two axes: the grid
    # has one cell of that width there, and the search reach in cells
    # (range / width) must not size anything (it was a MemoryError)
    x = np.zeros((6, 3))
    x[:, 0] = np.arange(6) * 0.9 * SIG + 0.25
    x[:, 1] = np.linspace(0.0, flat, 6)
    x[:, 2] = np.linspace(flat, 0.0, 6) - 1.5
    s = _scene(x)
    f_ref, _ = _check_brute(s)
    assert np.abs(f_ref[:, 0]).max() > 0
    s.step(0.002, 5, method="verlet")
    _check_brute(s)


def test_nearly_flat_cluster_full_list_build():
    # the same in kernels.neighbors.build (the full list: Contact, float32)
    xs = np.array([[0.0, 1.0, 2.2], [0.0, 1e-12, 3e-13], [0.5, 0.5, 0.5]])
    nl = nb.build(xs, RC, SKIN)
    assert np.array_equal(np.diff(nl.ptr), [2, 2, 2])


def test_one_particle_far_outside_on_free_axes(kernels):
    x = _liquid(3, 1.15, (0.3, -0.2, 0.1), 0.1, 9)
    x = np.vstack([x, [[1e6 * SIG, -0.2, 0.3]], [[5.0, -1e6 * SIG, 2e6 * SIG]]])
    v = np.random.default_rng(9).normal(0.0, 0.5, x.shape)
    s = _scene(x, v)
    _check_brute(s)
    assert not s.f[-2:].any()
    s.step(0.003, 40, method="verlet")
    _check_brute(s)


def test_extent_that_overflows_on_a_free_axis(kernels):
    # two particles at +-1e308: the extent is inf (one slab on that axis),
    # their separations overflow to inf, and they feel no force
    x = _liquid(3, 1.15, (0.3, -0.2, 0.1), 0.1, 10)
    y = np.vstack([x, [[1e308, 0.0, 0.0]], [[-1e308, 0.0, 0.0]]])
    s = _scene(y)
    f_ref, e_ref = lj_brute(x, (False,) * 3, np.zeros(3), EPS, SIG, RC)
    np.testing.assert_allclose(s.f[:-2], f_ref, rtol=1e-10, atol=1e-10 * np.abs(f_ref).max())
    assert not s.f[-2:].any()
    assert s.energy().potential == pytest.approx(e_ref, rel=1e-11)
    assert _stage(s).nl.half
    s.step(0.002, 5, method="verlet")
    assert np.isfinite(s.x).all()


# -- boxes ---------------------------------------------------------------------------------

@pytest.mark.parametrize("periodic", [(True, False, True), (False, True, False),
                                      (True, True, False)])
def test_mixed_boxes(periodic, kernels):
    lo = np.array([-1.5, 0.25, 3.0])
    side = np.array([6.4, 7.2, 6.8])
    x = _liquid(5, side / 5, lo, 0.3, 4)
    x[0] = lo + 0.2  # a pair across the corner of the box
    x[-1] = lo + side - 0.25
    x[1, 0] += side[0] * periodic[0]  # unwrapped on a periodic axis
    s = _scene(x, lo=lo, hi=lo + side, periodic=periodic)
    _check_brute(s, periodic, side)
    # the shifted potential's energy reads the same list
    s2 = _scene(x, lo=lo, hi=lo + side, periodic=periodic, shift=True)
    _check_brute(s2, periodic, side, shift=True)


def test_box_barely_larger_than_twice_the_list_range(kernels):
    # L = 2 (RC + SKIN) (1 + 1e-9) on every axis: the stencil covers whole
    # axes, and the minimum image of every listed pair is unique
    L = 2 * (RC + SKIN) * (1 + 1e-9)
    lo = np.array([0.5, -0.5, 1.0])
    side = np.full(3, L)
    x = _liquid(4, side / 4, lo, 0.2, 6)
    per = (True, True, True)
    s = _scene(x, lo=lo, hi=lo + side, periodic=per)
    _check_brute(s, per, side)
    # and with one axis free
    per2 = (True, False, True)
    s2 = _scene(x, lo=lo, hi=lo + side, periodic=per2)
    _check_brute(s2, per2, side)


def test_box_of_twice_the_cutoff_leaves_no_default_skin(kernels):
    # L = 2 RC (1 + 1e-9) and no skin given: the default skin is cut to
    # L / 2 - RC (about 1e-9 m), so nearly every step rebuilds the list; the
    # trajectory is the full list's and the forces the brute force's
    side = np.full(3, 2 * RC * (1 + 1e-9))
    lo = np.array([-0.5, 0.0, 0.25])
    x = _liquid(4, side / 4, lo, 0.15, 8)
    v = np.random.default_rng(8).normal(0.0, 0.5, x.shape)
    per = (True, True, True)
    a, b = (_scene(x, v, lo, lo + side, per, skin=None) for _ in range(2))
    sa, sb = _stage(a), _stage(b)
    assert 0 < sa.skin < 1e-8
    _full_list(sb)
    for s in (a, b):
        s.step(0.001, 30, method="verlet")
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    assert sa.builds > 25 and sa.builds == sb.builds and not sb.nl.half
    _check_brute(a, per, side)


# -- particles that moved: wider search radii, overflowing rows ----------------------------

def _stored_moved(periodic, shift, seed):
    """Particles stored in the cell order of a grid of 1.3-wide cells, then
    each moved by up to ``shift`` [m] (several cells)."""
    lo = np.array([-2.0, 1.0, 0.5])
    side = np.full(3, 11.5)
    xs = np.ascontiguousarray(_liquid(8, side / 8, lo, 0.2, seed).T)
    per = np.array(periodic)
    order, grid, xc, start, ntot = sorted_grid(xs, 1.3, lo, lo + side, per)
    origin, inv_size, ncell = grid
    rng = np.random.default_rng(seed + 1)
    d = rng.normal(size=xc.shape)
    d *= shift * rng.uniform(0.2, 1.0, xc.shape[1]) / np.linalg.norm(d, axis=0)
    moved = xc + d
    L, iL = nb.image_arrays(lo, lo + side, per, xs.dtype)
    far2 = np.empty(ntot)
    dmax = nb.search_radii(moved, xc, np.arange(xc.shape[1]), start, L, iL, RC + SKIN, far2)
    assert dmax == pytest.approx(np.linalg.norm(d, axis=0).max(), rel=1e-12)
    return moved, grid, start, per, L, iL, far2, dmax


def _brute_pairs(xs, L, iL, rl):
    out = []
    for i in range(xs.shape[1]):
        l = xs[:, [i]] - xs[:, i + 1:]
        l -= L[:, None] * np.rint(l * iL[:, None])
        out.append(i + 1 + np.flatnonzero((l * l).sum(0) < rl * rl))
    return out


@pytest.mark.parametrize("periodic", [(True, True, True), (False, True, False),
                                      (False, False, False)])
@pytest.mark.parametrize("shift", [2.9, 5.5])
def test_half_list_after_moves_of_several_cells(periodic, shift):
    # kernel level: particles moved 2-4 cells from where they are stored
    # (on free axes, out of the grid), the search radii widened to match
    xs, grid, start, per, L, iL, far2, dmax = _stored_moved(periodic, shift, 13)
    n = xs.shape[1]
    ref = _brute_pairs(xs, L, iL, RC + SKIN)
    assert sum(len(r) for r in ref) > 4 * n
    up = np.array([len(r) for r in ref])
    rng = np.random.default_rng(4)
    for caps in (None, np.zeros(n, np.int64), up + rng.integers(-4, 3, n)):
        h = nb.build_half(xs, grid, start, RC, SKIN, per, L, iL, far2, dmax, caps)
        for i in range(n):
            assert np.array_equal(h.nbr[h.ptr[i]:h.ptr[i + 1]], ref[i]), (i, caps is None)
        # and the LJ forces on that list, against the brute force
        f = np.zeros_like(xs)
        kp.lj_forces_halflist.pick(n)(xs, h.ptr, h.nbr, L, iL, RC * RC, EPS, SIG, 2, f)
        f_ref, _ = lj_brute(xs.T, per, L, EPS, SIG, RC)
        np.testing.assert_allclose(f.T, f_ref, rtol=1e-9, atol=1e-9 * np.abs(f_ref).max())


def test_kick_widens_the_search_radii_without_a_resort(kernels):
    # half the particles kicked by more than skin / 2 but less than the re-sort
    # shift: the list is rebuilt in the old cell order, their cells searched
    # further (search_radii), and the forces are the brute force's
    per = (True, False, True)
    lo = np.array([0.0, -1.0, 2.0])
    side = np.array([12.0, 12.0, 12.0])
    x = _liquid(9, side / 9, lo, 0.15, 17)
    s = _scene(x, lo=lo, hi=lo + side, periodic=per)
    _check_brute(s, per, side)
    st = _stage(s)
    builds, sorts = st.builds, st.sorts
    from fastparticles.forces.pairs import REORDER_SHIFT
    move = 0.9 * REORDER_SHIFT * st.cell
    assert move > 0.5 * SKIN
    y = s.x.copy()
    d = np.random.default_rng(5).normal(size=y.shape)
    y[::2] += move * (d / np.linalg.norm(d, axis=1)[:, None])[::2]
    s.x = y
    _check_brute(s, per, side)
    st = _stage(s)
    assert st.sorts == sorts and st.builds == builds + 1
    # several cells: a re-sort, then the same
    y = s.x.copy()
    y[[7, 80]] += np.array([[3.1 * st.cell, 0.0, -2.2 * st.cell], [0.0, 2.5 * st.cell, 0.0]])
    s.x = y
    _check_brute(s, per, side)
    assert _stage(s).sorts == sorts + 1


def test_rows_overflowing_their_capacity_are_filled_again(kernels):
    # a sudden compression (x 0.85 about the centre of a dense cluster, each
    # particle moved less than the re-sort shift) after a first build: the
    # rows grow past the capacities the last list gave them, the re-fill
    # path runs, and the forces are the brute force's
    x = _liquid(8, 0.5, (0.0, 0.0, 0.0), 0.05, 23)
    s = _scene(x, skin=0.4)
    _check_brute(s)
    st = _stage(s)
    caps = st.caps.copy()
    sorts = st.sorts
    c = x.mean(0)
    s.x = c + 0.85 * (s.x - c)
    _check_brute(s)
    st = _stage(s)
    rows = np.diff(st.nl.ptr)
    assert st.sorts == sorts  # the slots kept: caps and rows compare slot by slot
    assert (rows > caps).sum() > 100  # those rows were filled again
    # a stronger compression re-sorts (the capacities follow the particles)
    s.x = c + 0.6 * (s.x - c)
    _check_brute(s)
    assert _stage(s).sorts == sorts + 1


# -- NaN -------------------------------------------------------------------------------------

@pytest.mark.parametrize("periodic", [None, (True, True, False)])
@pytest.mark.parametrize("method", ["verlet", "symplectic_euler", "rk4"])
def test_nan_position_gives_an_instability_error_at_one_step(periodic, method, kernels):
    lo, side = np.array([-1.0, 0.0, 0.0]), np.array([7.0, 7.5, 8.0])
    x = _liquid(4, side / 4, lo, 0.2, 31)
    v = np.random.default_rng(31).normal(0.0, 0.3, x.shape)
    s = _scene(x, v, lo, lo + side, periodic)
    s.step(0.002, 10, method=method)  # a list and a cell order exist
    assert _stage(s).nl.half
    x1, v1, t1 = s.x.copy(), s.v.copy(), s.t
    y = x1.copy()
    y[9, 1] = np.nan
    s.x[...] = y  # in place: the setter refuses NaN, a blown-up state does not ask
    with pytest.raises(fp.InstabilityError):
        s.step(0.002, 20, method=method)
    # the scene is at one step: the one before the failed step
    assert s.t == t1
    assert np.array_equal(s.x, y, equal_nan=True) and np.array_equal(s.v, v1)
    assert math.isnan(s.energy().potential)


@pytest.mark.parametrize("method", ["verlet", "rk4"])
def test_position_overflowing_mid_run_gives_an_instability_error(method, kernels):
    # a particle at 1.7e308 m/s: finite for ten steps of 0.1 s, then its
    # position overflows to inf inside the run; the call raises and the scene
    # is back at the step it started from (x, v, t of one step)
    x = _liquid(4, 1.15, (0.0, 0.5, -0.5), 0.1, 37)
    v = np.random.default_rng(37).normal(0.0, 0.2, x.shape)
    s = _scene(x, v)
    s.step(0.001, 10, method=method)
    assert _stage(s).nl.half
    w = s.v.copy()
    w[5] = [1.7e308, 0.0, 0.0]
    s.v = w
    x1, t1 = s.x.copy(), s.t
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # whatever it says about dt
        with pytest.raises(fp.InstabilityError):
            s.step(0.1, 30, method=method)
    assert s.t == t1 and np.array_equal(s.x, x1) and np.array_equal(s.v, w)


# -- trajectories: the full list's bits, any thread count ----------------------------------

#: x barely longer than 2 (RC + SKIN)
GAS_SIDE = np.array([2 * (RC + SKIN) * 1.001, 6.9, 7.3])


def _gas(periodic, seed=41):
    # a hot gas in a box barely larger than 2 (RC + SKIN) on periodic axes:
    # many rebuilds and re-sorts in a few hundred steps
    lo = np.array([0.5, -3.0, 1.0])
    x = _liquid(4, GAS_SIDE / 4, lo, 0.1, seed)
    v = np.random.default_rng(seed).normal(0.0, 2.5, x.shape)
    return _scene(x, v, lo, lo + GAS_SIDE, periodic)


@pytest.mark.parametrize("periodic", [(True, False, True), (True, True, True)])
def test_trajectory_same_bits_as_the_full_list(periodic, kernels):
    a, b = _gas(periodic), _gas(periodic)
    sa, sb = _stage(a), _stage(b)
    _full_list(sb)
    for k in range(6):  # with a velocity kick between the legs
        for s in (a, b):
            s.step(0.002, 50, method="verlet")
            if k == 2:
                w = s.v.copy()
                w[::5] *= 4.0
                s.v = w
        assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v), k
    sa, sb = _stage(a), _stage(b)
    assert sa.nl.half and not sb.nl.half
    assert sa.builds > 10 and sa.sorts > 3
    assert (sa.builds, sa.sorts) == (sb.builds, sb.sorts)
    assert a.energy().potential == b.energy().potential
    _check_brute(a, periodic, GAS_SIDE)


def test_trajectory_independent_of_the_thread_count(monkeypatch):
    monkeypatch.setattr(_jit, "FORCE", "parallel")
    old = fp.get_threads()
    out = []
    try:
        for threads in ((1, 1), (2, 2), (1, 2)):  # the last: 2 threads from step 150 on
            s = _gas((True, False, True), seed=43)
            for leg in threads:
                fp.set_threads(leg)
                s.step(0.002, 150, method="verlet")
            st = _stage(s)
            assert st.nl.half and st.builds > 10 and st.sorts > 3
            out.append((s.x.tobytes(), s.v.tobytes(), s.energy().potential))
    finally:
        fp.set_threads(old)
    assert out[0] == out[1] == out[2]
