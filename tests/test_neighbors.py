"""Cell lists and the Verlet neighbor list against an O(N^2) NumPy reference."""

import numpy as np
import pytest

from fastparticles import _jit
from fastparticles.kernels import neighbors as nb


def soa(x, dtype=np.float64):
    return np.ascontiguousarray(np.asarray(x, dtype=dtype).T)


def brute(xs, rl, lo=None, hi=None, periodic=(False, False, False)):
    """Rows of the full list by brute force, with the kernels' arithmetic:
    ``l - L * rint(l * (1/L))`` on periodic axes, ``r2 < rl^2`` strictly."""
    dt = xs.dtype.type
    n = xs.shape[1]
    r2 = np.zeros((n, n), xs.dtype)
    for a in range(3):
        la = xs[a][:, None] - xs[a][None, :]
        if periodic[a]:
            L = dt(hi[a] - lo[a])
            la = la - L * np.rint(la * (dt(1) / L))
        r2 = r2 + la * la  # x, then y, then z: the kernels' order
    inside = r2 < dt(rl) * dt(rl)
    np.fill_diagonal(inside, False)
    return [np.nonzero(inside[i])[0] for i in range(n)]


def rows(nl):
    return [nl.nbr[nl.ptr[i]:nl.ptr[i + 1]] for i in range(nl.ptr.shape[0] - 1)]


def assert_matches(nl, ref):
    got = rows(nl)
    assert len(got) == len(ref)
    for i, (g, r) in enumerate(zip(got, ref)):
        np.testing.assert_array_equal(g, r, err_msg=f"row {i}")


@pytest.fixture(params=["serial", "parallel"])
def force(request, monkeypatch):
    monkeypatch.setattr(_jit, "FORCE", request.param)
    return request.param


@pytest.mark.parametrize("dtype", [pytest.param(np.float64, id="f64"),
                                   pytest.param(np.float32, marks=pytest.mark.slow, id="f32")])
def test_free_matches_brute_force(force, dtype):
    rng = np.random.default_rng(7)
    # a uniform block, a dense cluster and a thin sheet: cells of every fill
    x = np.concatenate([rng.random((250, 3)) * [6.0, 4.0, 3.0],
                        rng.normal(scale=0.3, size=(80, 3)) + 2.0,
                        np.c_[rng.random((60, 2)) * 5.0, np.full(60, -1.0)]])
    xs = soa(x, dtype)
    nl = nb.build(xs, 0.7, 0.15)
    assert nl.ncell.prod() > 8  # several cells on each axis, not one big cell
    assert_matches(nl, brute(xs, 0.85))


@pytest.mark.parametrize("periodic", [(True, True, True), (True, False, True)])
def test_periodic_matches_brute_force(force, periodic):
    rng = np.random.default_rng(11)
    lo = np.array([-1.5, 2.0, 0.25])
    hi = np.array([3.5, 6.0, 3.75])
    x = lo + rng.random((400, 3)) * (hi - lo)
    # some particles left unwrapped, one and two periods out
    x[:40] += (hi - lo) * rng.integers(-2, 3, size=(40, 3)) * np.array(periodic)
    xs = soa(x)
    nl = nb.build(xs, 1.1, 0.3, lo=lo, hi=hi, periodic=periodic)
    assert_matches(nl, brute(xs, 1.4, lo, hi, periodic))


@pytest.mark.parametrize("L", [2.0, 2.9, 3.5])  # 1, 2 and 3 cells per axis
def test_few_cells_never_visit_a_cell_twice(force, L):
    rng = np.random.default_rng(3)
    lo, hi = np.zeros(3), np.full(3, L)
    xs = soa(rng.random((120, 3)) * L)
    nl = nb.build(xs, 0.8, 0.2, lo=lo, hi=hi, periodic=(True, True, True))
    assert nl.ncell[0] == int(L // (1.0 * (1 + nb.CELL_MARGIN)))
    for r in rows(nl):
        assert np.unique(r).shape == r.shape  # no pair listed twice
    assert_matches(nl, brute(xs, 1.0, lo, hi, (True, True, True)))


def test_pair_exactly_at_cutoff_is_not_listed():
    # cutoff + skin = 1.5 and 1.5^2 = 2.25 are exact: r2 == rl2 is out (<).
    below = np.nextafter(1.5, 0.0)
    xs = soa([[0, 0, 0], [1.5, 0, 0], [0, below, 0], [0, 0, 4]])
    nl = nb.build(xs, 1.25, 0.25)
    assert rows(nl)[0].tolist() == [2]
    assert rows(nl)[1].tolist() == []  # 0-1 at 1.5 exactly; 1-2 beyond
    assert rows(nl)[2].tolist() == [0]


def test_pair_across_the_periodic_boundary():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([10.0, 10.0, 10.0])
    xs = soa([[0.1, 5, 5], [9.9, 5, 5], [5, 0.05, 9.97], [5, 9.95, 0.02], [5, 5, 5]])
    nl = nb.build(xs, 0.5, 0.1, lo=lo, hi=hi, periodic=(True, True, True))
    assert [r.tolist() for r in rows(nl)] == [[1], [0], [3], [2], []]
    free = nb.build(xs, 0.5, 0.1)  # the same positions, no box: no pairs
    assert free.ptr[-1] == 0


def test_box_too_small_for_cutoff_raises():
    xs = soa(np.zeros((2, 3)) + 1.0)
    with pytest.raises(ValueError, match=r"cutoff \+ skin.*box"):
        nb.build(xs, 1.0, 0.3, lo=(0, 0, 0), hi=(10, 2.5, 10), periodic=(False, True, False))
    with pytest.raises(ValueError, match="lo and hi"):
        nb.build(xs, 1.0, 0.3, periodic=(True, False, False))
    with pytest.raises(ValueError, match="skin"):
        nb.build(xs, 1.0, -0.1)
    with pytest.raises(ValueError, match="cutoff"):
        nb.build(xs, 0.0, 0.1)


def test_zero_and_one_particle(force):
    for n in (0, 1):
        xs = np.zeros((3, n))
        nl = nb.build(xs, 1.0, 0.1)
        assert nl.ptr.tolist() == [0] * (n + 1)
        assert nl.nbr.shape == (0,)
        assert nl.order.tolist() == list(range(n))
        assert not nl.needs_rebuild(xs)
    nl = nb.build(np.zeros((3, 0)), 1.0, 0.1, lo=(0, 0, 0), hi=(3, 3, 3),
                  periodic=(True, True, True))
    assert nl.ptr.tolist() == [0]


def test_all_in_one_cell(force):
    rng = np.random.default_rng(5)
    xs = soa(rng.random((50, 3)) * 0.5)
    nl = nb.build(xs, 2.0, 0.5)
    assert nl.ncell.tolist() == [1, 1, 1]
    assert_matches(nl, brute(xs, 2.5))  # everyone sees everyone
    assert all(r.shape == (49,) for r in rows(nl))


def test_far_particles_do_not_blow_up_the_grid(force):
    rng = np.random.default_rng(9)
    x = rng.random((200, 3)) * 4.0
    x[0] = [1e9, -3e8, 2e9]       # far away: the grid covers the extent...
    x[1] = [1e9 + 0.3, -3e8, 2e9]  # ...and a pair out there is still found
    x[2] = [-1.5e308, 0, 0]        # so far apart that the extent
    x[3] = [1.5e308, 0, 0]         # overflows: one slab along x
    xs = soa(x)
    nl = nb.build(xs, 0.6, 0.2)
    assert nl.ncell[0] == 1
    assert nl.ncell.prod() <= 200  # capped at N: the cells grew instead
    assert nl.cell_start.shape == (nl.ncell.prod() + 1,)
    with np.errstate(over="ignore", invalid="ignore"):
        assert_matches(nl, brute(xs, 0.8))
    assert rows(nl)[0].tolist() == [1]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_positions_raise(bad):
    xs = soa(np.random.default_rng(1).random((30, 3)))
    xs[1, 17] = bad
    with pytest.raises(ValueError, match="NaN or inf"):
        nb.build(xs, 0.3, 0.1)
    with pytest.raises(ValueError, match="NaN or inf"):
        nb.cell_order(xs, 0.4)


def test_same_list_for_any_cell_cap(force):
    rng = np.random.default_rng(21)
    xs = soa(rng.random((300, 3)) * [8.0, 8.0, 2.0])
    a = nb.build(xs, 0.5, 0.2)
    b = nb.build(xs, 0.5, 0.2, max_cells=7)  # bigger cells, same pairs
    assert a.ncell.prod() > 7 >= b.ncell.prod()
    np.testing.assert_array_equal(a.ptr, b.ptr)
    np.testing.assert_array_equal(a.nbr, b.nbr)


def test_serial_and_parallel_lists_are_identical(monkeypatch):
    rng = np.random.default_rng(4)
    lo, hi = np.zeros(3), np.array([7.0, 5.0, 6.0])
    xs = soa(rng.random((2000, 3)) * hi)
    out = []
    for v in ("serial", "parallel"):
        monkeypatch.setattr(_jit, "FORCE", v)
        nl = nb.build(xs, 0.9, 0.25, lo=lo, hi=hi, periodic=(True, True, False))
        out.append((nl.ptr, nl.nbr, nl.order))
    for p, q in zip(*out):
        np.testing.assert_array_equal(p, q)


def test_cell_order_is_a_stable_sort_by_cell():
    rng = np.random.default_rng(8)
    x = rng.random((500, 3)) * [5.0, 3.0, 4.0]
    xs = soa(x)
    order = nb.cell_order(xs, 0.75)
    assert np.array_equal(np.sort(order), np.arange(500))
    nl = nb.build(xs, 0.6, 0.15)
    np.testing.assert_array_equal(order, nl.order)
    # the cell of each particle, computed here from the grid: nondecreasing
    # along the order, and index order within a cell
    nc = nl.ncell
    mins, maxs = x.min(0), x.max(0)
    c = np.minimum((((x - mins) * (nc / (maxs - mins)))).astype(int), nc - 1)
    lin = (c[:, 2] * nc[1] + c[:, 1]) * nc[0] + c[:, 0]
    assert np.array_equal(order, np.argsort(lin, kind="stable"))
    for cell in range(int(nc.prod())):
        members = order[nl.cell_start[cell]:nl.cell_start[cell + 1]]
        assert np.all(lin[members] == cell)


def test_reordered_particles_give_the_permuted_list():
    rng = np.random.default_rng(13)
    xs = soa(rng.random((400, 3)) * 5.0)
    nl = nb.build(xs, 0.7, 0.2)
    ys = np.ascontiguousarray(xs[:, nl.order])  # the caller's internal order
    ml = nb.build(ys, 0.7, 0.2)
    for k, i in enumerate(nl.order):  # particle k of ys is particle i of xs
        np.testing.assert_array_equal(np.sort(nl.order[rows(ml)[k]]), rows(nl)[i])


def test_needs_rebuild_half_skin():
    skin = 0.4
    xs = soa([[0.0, 0, 0], [5.0, 5, 5], [9.9, 1, 1]])
    lo, hi, per = np.zeros(3), np.full(3, 10.0), (True, False, False)
    nl = nb.build(xs, 1.0, skin, lo=lo, hi=hi, periodic=per)
    moved = xs.copy()
    moved[1, 1] += 0.19  # < skin / 2
    assert not nl.needs_rebuild(moved)
    moved[2, 1] += 0.21  # > skin / 2
    assert nl.needs_rebuild(moved)
    wrapped = xs.copy()
    wrapped[0, 2] = 0.05  # 9.9 -> 10.05 wrapped: moved 0.15 by minimum image
    assert not nl.needs_rebuild(wrapped)
    assert nb.needs_rebuild(wrapped, xs, skin)  # the same with no box: 9.85
    blown = xs.copy()
    blown[0, 0] = np.nan
    assert nl.needs_rebuild(blown)


def test_wrap_into_the_box(force):
    lo, hi = np.array([-1.0, 2.0, 0.0]), np.array([3.0, 5.0, 1.0])
    per = np.array([True, True, False])
    x = np.array([[-1.5, 2.5, 7.0], [10.0, -4.0, -3.0], [0.5, 4.9, 0.5], [3.0, 2.0, 1.0]])
    xs = soa(x)
    nb.wrap.pick(4)(xs, lo, hi, per)
    L = hi - lo
    for a in range(2):
        assert np.all((xs[a] >= lo[a]) & (xs[a] < hi[a]))
        k = (x[:, a] - xs[a]) / L[a]
        np.testing.assert_allclose(k, np.round(k), atol=1e-12)
    np.testing.assert_array_equal(xs[2], x[:, 2])  # free axis untouched
    np.testing.assert_allclose(xs[:, 0], [2.5, 2.5, 7.0])
    np.testing.assert_allclose(xs[:2, 1], [2.0, 2.0])


def test_long_rows_over_several_cells(force):
    # ~600 neighbours per particle over 2 cells per axis, in random index
    # order: the rows are long and interleaved (the library-sort path)
    rng = np.random.default_rng(17)
    xs = soa(rng.random((2000, 3)) * 2.2)
    nl = nb.build(xs, 0.8, 0.2)
    assert nl.ncell.tolist() == [2, 2, 2]
    assert np.diff(nl.ptr).max() > 512
    assert_matches(nl, brute(xs, 1.0))
