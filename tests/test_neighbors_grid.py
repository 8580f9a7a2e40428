"""The pair stage's neighbour search in a fixed grid (``build_in_grid``):
any search depth, free and periodic axes, particles that left their cell or
the grid, against the brute force of tests/test_neighbors.py."""

import numpy as np
import pytest

from fastparticles.kernels import cells as kc
from fastparticles.kernels import neighbors as nb

from test_neighbors import assert_matches, brute, force, rows, soa  # noqa: F401


def _grid_list(xs, cell, rl, lo, hi, per, move=None, seed=0):
    """Sort xs into the grid of ``cell``, optionally move the particles by up
    to ``move`` afterwards (they leave their cells, and the grid), and build
    in that grid: returns the list and the (moved) positions in slot order."""
    order, grid = nb.cell_grid(xs, cell, lo, hi, per)
    ys = np.ascontiguousarray(xs[:, order])
    if move:
        ys = ys + np.random.default_rng(seed).uniform(-move, move, ys.shape)
        if np.any(per):
            kc.wrap(ys, np.asarray(lo, float), np.asarray(hi, float), np.asarray(per))
    L, iL = kc.image_arrays(lo if lo is not None else np.zeros(3),
                            hi if hi is not None else np.zeros(3), np.asarray(per), ys.dtype)
    nl = nb.build_in_grid(ys, grid, 0.8 * rl, 0.2 * rl, np.asarray(per), L, iL)
    return nl, ys


@pytest.mark.parametrize("cell_frac", [1.05, 0.5, 0.34, 0.2])
@pytest.mark.parametrize("periodic", [(False, False, False), (True, False, True),
                                      (True, True, True)])
def test_any_depth_matches_brute_force(force, cell_frac, periodic):
    rng = np.random.default_rng(17)
    lo, hi = np.array([-1.0, 0.5, 2.0]), np.array([4.5, 5.0, 7.5])
    xs = soa(lo + rng.random((700, 3)) * (hi - lo))
    rl = 1.3
    per = np.array(periodic)
    nl, ys = _grid_list(xs, cell_frac * rl, rl, lo, hi, per)
    assert nl.ptr[-1] > 0
    assert_matches(nl, brute(ys, rl, lo, hi, per))
    # in the grid's own order the rows come out ascending without a sort
    # (the brute force's rows are ascending)


@pytest.mark.parametrize("periodic", [(False, False, False), (True, True, True)])
def test_particles_that_left_their_cells_and_the_grid(force, periodic):
    rng = np.random.default_rng(29)
    lo, hi = np.zeros(3), np.array([6.0, 5.5, 6.5])
    xs = soa(rng.random((600, 3)) * hi)
    per = np.array(periodic)
    rl = 1.1
    nl, ys = _grid_list(xs, 0.55, rl, lo, hi, per, move=1.5, seed=3)
    if not per.any():  # some particles are beyond the grid now (clamped cells)
        assert ys.min() < -0.5 and ys.max() > 6.5
    assert_matches(nl, brute(ys, rl, lo, hi, per))


def test_small_periodic_box_every_cell_searched(force):
    # 2 reach + 1 >= cells per axis: the whole axis is one range, no cell twice
    rng = np.random.default_rng(5)
    lo, hi = np.zeros(3), np.array([2.3, 2.5, 2.2])
    xs = soa(rng.random((150, 3)) * hi)
    per = np.array([True, True, True])
    nl, ys = _grid_list(xs, 0.45, 1.1, lo, hi, per)
    assert_matches(nl, brute(ys, 1.1, lo, hi, per))


def test_reach():
    np.testing.assert_array_equal(kc.reach(1.0, np.array([1 / 1.01, 1 / 0.6, 0.0])),
                                  [1, 2, 1])
    # a cell exactly the range wide (less than the grid's margin): 2 deep
    assert kc.reach(1.0, np.array([1.0, 1.0, 1.0]))[0] == 2


@pytest.mark.parametrize("cap", [1, 7, 40, 500])
def test_one_pass_fill_any_capacity_guess(force, cap):
    # a guess too small falls back to count + fill; any guess: the same list
    rng = np.random.default_rng(31)
    lo, hi = np.zeros(3), np.array([5.0, 4.5, 5.5])
    xs = soa(rng.random((500, 3)) * hi)
    per = np.array([True, False, True])
    order, grid = nb.cell_grid(xs, 0.6, lo, hi, per)
    ys = np.ascontiguousarray(xs[:, order])
    L, iL = kc.image_arrays(lo, hi, per, ys.dtype)
    a = nb.build_in_grid(ys, grid, 0.9, 0.3, per, L, iL)
    b = nb.build_in_grid(ys, grid, 0.9, 0.3, per, L, iL, cap=cap)
    assert np.diff(a.ptr).max() > 7
    np.testing.assert_array_equal(a.ptr, b.ptr)
    np.testing.assert_array_equal(a.nbr, b.nbr)
    assert_matches(b, brute(ys, 1.2, lo, hi, per))
