"""Smoke tests of the work-precision benchmark on the smallest sizes and
tiny budgets (the real run is ``fastparticles bench work-precision``, not
part of CI).  No timings are asserted."""

import csv

import numpy as np
import pytest

pytest.importorskip("scipy")
pytest.importorskip("matplotlib")

from fastparticles import methods as fp_methods  # noqa: E402
from fastparticles import workprecision as wp  # noqa: E402
from fastparticles.methods import registry  # noqa: E402
from fastparticles.planes import Plane  # noqa: E402


def _problem(name, n):
    return next(p for p in wp.problems(quick=True, n=n) if p.name == name)


def test_sizes_scale_the_scenes():
    # side = round(sqrt(n)); 1e3 is the 32 x 32 cloth of the earlier benchmark
    assert [wp.side_of(n) for n in wp.SIZES] == [10, 32, 100, 316]
    for p in wp.problems(quick=True, n=49):
        s = p.build()
        assert s.n == p.n == 49


def test_sparsity_covers_the_jacobian():
    # every nonzero of a finite-difference Jacobian lies in the declared pattern
    s = _problem("cloth", 36).build()
    rhs, y0 = wp.rhs_for(s), wp.y0_of(s)
    pat = wp.sparsity(s).toarray() != 0
    n = s.n
    f0 = rhs(0.0, y0)
    for comp in range(6):
        for i in range(n):
            j = comp * n + i
            y = y0.copy()
            y[j] += 1e-6
            col = np.abs(rhs(0.0, y) - f0) > 0
            assert not np.any(col & ~pat[:, j])


@pytest.mark.parametrize("name", wp.PROBLEMS)
def test_numpy_derivative_equals_the_numba_one(name):
    # the plain-NumPy baseline computes the same physics (springs, damping,
    # drag, gravity, pins) as the scene's plan, away from the start state
    s = _problem(name, 25).build()
    y = wp.y0_of(s) + np.random.default_rng(7).normal(scale=3e-3, size=6 * s.n)
    a = wp.rhs_for(s)(0.25, y)
    b = wp.numpy_rhs_for(s)(0.25, y)
    assert np.abs(b).max() > 1.0
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9 * np.abs(a).max())


def test_numpy_derivative_refuses_what_it_does_not_write():
    s = _problem("drag_projectile", 9).build()
    s.add(Plane((0.0, 0.0, -3.0), (0.0, 0.0, 1.0)))
    with pytest.raises(ValueError, match="planes"):
        wp.numpy_rhs_for(s)


def _read(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_smallest_size_table_structure_and_convergence(tmp_path, capsys):
    rows = wp.run_work_precision(tmp_path, quick=True, sizes=[64],
                                 problem_names=["drag_projectile", "cloth"],
                                 methods=["symplectic_euler", "rk4", "rk45"],
                                 scipy_methods=["RK45", "DOP853"], repeats=1, budget=0.3)
    got = _read(tmp_path / "work_precision.csv")
    assert len(got) == len(rows) > 0
    assert set(wp.FIELDS) <= set(got[0])
    names = {"symplectic_euler", "rk4", "rk45", "scipy-RK45", "scipy-DOP853",
             "scipy-RK45/numpy", "scipy-DOP853/numpy"}
    for prob in ("drag_projectile", "cloth"):
        mine = [r for r in got if r["problem"] == prob]
        assert {r["method"] for r in mine} == names
        assert {r["n"] for r in mine} == {"64"}
        assert {r["deriv"] for r in mine if r["method"].startswith("scipy-")} == {"numba", "numpy"}
    ok = [r for r in got if r["status"] == "ok"]
    assert ok and all(np.isfinite(float(r["error"])) and float(r["error"]) >= 0 for r in ok)
    # errors fall with dt (rk4, closed form: as dt^4) and with rtol (rk45, reference)
    rk4 = sorted((float(r["param"]), float(r["error"])) for r in ok
                 if r["method"] == "rk4" and r["problem"] == "drag_projectile")
    big = rk4[-3:]  # the largest steps, clear of round-off
    assert np.polyfit(np.log([d for d, _ in big]), np.log([e for _, e in big]), 1)[0] \
        == pytest.approx(4, abs=0.5)
    rk45 = [float(r["error"]) for r in ok if r["method"] == "rk45" and r["problem"] == "cloth"]
    assert len(rk45) >= 2 and rk45[-1] < rk45[0] / 10
    # scipy's RK45 and ours share the tableau and controller: the same accuracy;
    # the NumPy derivative is the same function: the same steps
    by = {(r["problem"], r["method"], r["param"]): r for r in ok}
    for (prob, m, p), r in by.items():
        if m == "rk45" and (prob, "scipy-RK45", p) in by:
            assert float(r["error"]) == pytest.approx(float(by[prob, "scipy-RK45", p]["error"]),
                                                      rel=0.1)
        if m.endswith("/numpy") and (prob, m[:-6], p) in by:
            assert r["steps"] == by[prob, m[:-6], p]["steps"]
    sp = _read(tmp_path / "speedup.csv")
    assert sp and {"n", "speedup", "speedup_numpy", "numpy_method"} <= set(sp[0])
    md = (tmp_path / "work_precision.md").read_text()
    assert "**cloth, N = 64**" in md and "| scipy-DOP853/numpy |" in md
    assert (tmp_path / "work_precision.png").stat().st_size > 1000
    assert "NumPy derivative" in capsys.readouterr().out


def test_methods_come_from_the_registry_and_refusals_are_skipped(tmp_path, monkeypatch):
    class Refuses(type(fp_methods.get("rk4"))):
        name = "refuses_wp"

        def check_system(self, system):
            raise ValueError("refuses_wp: not this scene (test)")

    monkeypatch.setitem(registry._REGISTRY, "refuses_wp", Refuses())
    rows = wp.run_work_precision(tmp_path, quick=True, sizes=[9],
                                 problem_names=["drag_projectile"], scipy_methods=[],
                                 repeats=1, budget=0.05)
    assert {r["method"] for r in rows} == set(fp_methods.names())
    (skip,) = [r for r in rows if r["method"] == "refuses_wp"]
    assert skip["status"] == "skipped: refuses_wp: not this scene (test)"
    assert "refuses_wp: not this scene" in (tmp_path / "work_precision.md").read_text()


def test_bad_names_and_sizes_are_refused(tmp_path):
    with pytest.raises(ValueError, match="methods: unknown 'nope'"):
        wp.run_work_precision(tmp_path, methods=["nope"])
    with pytest.raises(ValueError, match="sizes"):
        wp.run_work_precision(tmp_path, sizes=[2])


def test_cli_parses_bench():
    from fastparticles.cli import _parser

    args = _parser().parse_args(["bench", "work-precision", "--quick", "--out", "x"])
    assert args.quick and args.out == "x" and args.command == "bench"
    assert args.sizes is None and args.budget is None
    args = _parser().parse_args(["bench", "work-precision", "--sizes", "100", "1000",
                                 "--problems", "cloth", "--budget", "2.5", "--out", "x"])
    assert args.sizes == [100, 1000] and args.problems == ["cloth"] and args.budget == 2.5


def test_a_method_predicted_over_budget_at_a_larger_size_is_skipped():
    # history: the coarsest rk4 run took 0.5 s at N = 16; at N = 64 that
    # predicts 2 s: skipped under a 1 s budget, run under a 3 s one
    prob = _problem("drag_projectile", 64)
    hist = {("drag_projectile", "rk4"): (16, 0.5)}
    (row,) = wp.run_problem(prob, ["rk4"], [], budget=1.0, history=dict(hist), log=lambda s: 0)
    assert row["status"].startswith("skipped: its coarsest run took 0.5 s at N = 16")
    assert "predicted 2 s" in row["status"]
    rows = wp.run_problem(prob, ["rk4"], [], budget=3.0, history=dict(hist), log=lambda s: 0)
    assert rows[0]["status"] == "ok"


def test_sweep_prediction_skips_runs_that_raised():
    # a blow-up (no time, nan) before a long run must not hide the long run
    from fastparticles.workprecision import sweep

    assert sweep._predicted([np.nan, 39.0]) == 78.0
    assert sweep._predicted([2.0, np.nan, 6.0]) == pytest.approx(18.0)
    assert sweep._predicted([np.nan]) == 0.0
