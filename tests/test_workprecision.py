"""Smoke test of the work-precision benchmark on small sweeps (the real run
is ``fastparticles bench work-precision``, not part of CI)."""

import csv

import numpy as np
import pytest

pytest.importorskip("scipy")
pytest.importorskip("matplotlib")

from fastparticles import workprecision as wp  # noqa: E402


def test_sparsity_covers_the_jacobian():
    # every nonzero of a finite-difference Jacobian lies in the declared pattern
    prob = next(p for p in wp.problems(quick=True) if p.name == "cloth")
    s = prob.build()
    keep = 8  # a corner of the cloth is enough: check the columns of a few particles
    rhs, y0 = wp._rhs_for(s), wp._y0(s)
    pat = wp._sparsity(s).toarray() != 0
    n = s.n
    f0 = rhs(0.0, y0)
    for comp in range(6):
        for i in range(keep):
            j = comp * n + i
            y = y0.copy()
            y[j] += 1e-6
            col = np.abs(rhs(0.0, y) - f0) > 0
            assert not np.any(col & ~pat[:, j])


def test_quick_subset_writes_csv_png_and_table(tmp_path, capsys):
    rows = wp.run_work_precision(tmp_path, quick=True, problem_names=["drag_projectile"],
                                 methods=["symplectic_euler", "rk4", "rk45"],
                                 scipy_methods=["RK45"], repeats=1)
    with open(tmp_path / "work_precision.csv") as fh:
        got = list(csv.DictReader(fh))
    assert len(got) == len(rows) > 0
    assert set(wp.FIELDS) <= set(got[0])
    assert {r["method"] for r in got} == {"symplectic_euler", "rk4", "rk45", "scipy-RK45"}
    assert (tmp_path / "work_precision.png").stat().st_size > 1000
    assert "speedup" in capsys.readouterr().out
    # errors are measured against the closed form: rk4's fall as dt^4
    rk4 = sorted((float(r["param"]), float(r["error"])) for r in got if r["method"] == "rk4")
    big = rk4[-3:]  # the largest steps, clear of round-off
    p = np.polyfit(np.log([d for d, _ in big]), np.log([e for _, e in big]), 1)[0]
    assert abs(p - 4) < 0.5
    # scipy's RK45 and ours share the tableau and controller: the same accuracy
    ours = {r["param"]: float(r["error"]) for r in got if r["method"] == "rk45"}
    theirs = {r["param"]: float(r["error"]) for r in got if r["method"] == "scipy-RK45"}
    for k in ours:
        assert ours[k] == pytest.approx(theirs[k], rel=0.1)


def test_cli_parses_bench():
    from fastparticles.cli import _parser

    args = _parser().parse_args(["bench", "work-precision", "--quick", "--out", "x"])
    assert args.quick and args.out == "x" and args.command == "bench"
