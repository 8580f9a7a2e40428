"""LAMMPS reference runs checked against closed forms and a brute-force LJ.

Skipped where LAMMPS is not installed (``pip install '.[lammps]'``).  Run
with ``python -m pytest bench/test_lammps_ref.py -q``.  No timing is
asserted: the rates are only required to be finite and positive.
"""

import numpy as np
import pytest

pytest.importorskip("lammps")

from . import lammps_ref as ref  # noqa: E402
from . import lj_bruteforce as bf  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


# ---------------------------------------------------------------- LJ melt

def test_initial_state_is_the_fcc_melt():
    cells, temp, seed = 5, 2.0, 12345  # none of them the defaults
    s = ref.lj_initial_state(cells, temperature=temp, seed=seed)
    n = 4 * cells**3
    a = (4.0 / ref.LJ["density"]) ** (1.0 / 3.0)
    assert s["x"].shape == (n, 3) and s["v"].shape == (n, 3)
    np.testing.assert_array_equal(s["ids"], np.arange(1, n + 1))
    np.testing.assert_allclose(s["box_lo"], 0.0, atol=0)
    np.testing.assert_allclose(s["box_hi"], cells * a, rtol=1e-14)
    # fcc: on the half-cell grid, the index sum of every site is even
    half = s["x"] / (0.5 * a)
    k = np.rint(half)
    np.testing.assert_allclose(half, k, atol=1e-12)
    assert np.all(k.sum(axis=1) % 2 == 0)
    assert len({tuple(r) for r in k.astype(int)}) == n
    # velocity create: zero momentum, T over 3N - 3 degrees of freedom
    np.testing.assert_allclose(s["v"].sum(axis=0), 0.0, atol=1e-11)
    t = s["mass"] * np.sum(s["v"] ** 2) / (3 * n - 3)
    assert t == pytest.approx(temp, rel=1e-12)


def test_seed_changes_velocities():
    a = ref.lj_initial_state(3, seed=4242)
    b = ref.lj_initial_state(3, seed=4243)
    np.testing.assert_array_equal(a["x"], b["x"])
    assert np.max(np.abs(a["v"] - b["v"])) > 0.1


def _bruteforce(traj, steps):
    box = traj["box_hi"] - traj["box_lo"]
    return bf.verlet(traj["x0"], traj["v0"], box, steps, dt=ref.LJ["dt"])


@pytest.mark.parametrize("threads", [None, 2])
def test_exact_policy_matches_bruteforce(threads):
    steps = 50
    t = ref.lj_trajectory(4, steps, policy="exact", threads=threads)
    x, v, e = _bruteforce(t, steps)
    # chaotic growth of round-off over 0.25 tau stays far below 1e-10
    assert np.max(np.abs(x - t["x"])) < 1e-11
    assert np.max(np.abs(v - t["v"])) < 1e-10
    assert t["pe"][0] == pytest.approx(e[0, 0], rel=1e-13)
    assert t["pe"][1] == pytest.approx(e[-1, 0], rel=1e-12)
    assert t["ke"][1] == pytest.approx(e[-1, 1], rel=1e-12)
    # the atoms moved: the check compares a trajectory, not a lattice
    assert np.max(np.abs(t["x"] - t["x0"])) > 0.3


def test_shipped_policy_misses_pairs():
    steps = 50
    t = ref.lj_trajectory(4, steps, policy="shipped")
    x, _, _ = _bruteforce(t, steps)
    drift = np.max(np.abs(x - t["x"]))
    # every 20 steps with no check: atoms cross the 0.3 skin, pairs are
    # missed; ~1e-4 sigma after 50 steps here
    assert 1e-7 < drift < 1e-2


def test_frames_are_the_steps_asked():
    t = ref.lj_trajectory(3, 12, policy="exact", every=4)
    assert [f[0] for f in t["frames"]] == [4, 8, 12]
    np.testing.assert_array_equal(t["frames"][-1][1], t["x"])
    box = t["box_hi"] - t["box_lo"]
    x4, v4, _ = bf.verlet(t["x0"], t["v0"], box, 4, dt=ref.LJ["dt"])
    np.testing.assert_allclose(t["frames"][0][1], x4, atol=1e-12)
    np.testing.assert_allclose(t["frames"][0][2], v4, atol=1e-11)


def test_bruteforce_force_is_minus_gradient():
    s = ref.lj_initial_state(3)
    box = s["box_hi"] - s["box_lo"]
    rng = np.random.default_rng(7)
    x = s["x"] + rng.uniform(-0.1, 0.1, size=s["x"].shape)
    f, _, _ = bf.forces(x, box)
    h = 1e-6
    for i, k in [(0, 0), (17, 1), (53, 2)]:
        xp, xm = x.copy(), x.copy()
        xp[i, k] += h
        xm[i, k] -= h
        grad = (bf.forces(xp, box)[1] - bf.forces(xm, box)[1]) / (2 * h)
        assert f[i, k] == pytest.approx(-grad, rel=1e-6, abs=1e-6)


def test_bruteforce_conserves_momentum():
    s = ref.lj_initial_state(3, temperature=1.5)
    box = s["box_hi"] - s["box_lo"]
    x, v, e = bf.verlet(s["x"], s["v"], box, 20, dt=0.002)
    np.testing.assert_allclose(v.sum(axis=0), s["v"].sum(axis=0), atol=1e-11)
    assert np.max(np.abs(x - s["x"])) > 0.01


def test_bruteforce_rejects_small_box():
    with pytest.raises(ValueError, match="twice the cut-off"):
        bf.forces(np.zeros((2, 3)), [4.0, 6.0, 6.0])


def test_run_lj_counts_and_fractions():
    r = ref.run_lj(cells=5, threads=None, policy="shipped", steps=40, repeats=2)
    assert r["atoms"] == 500 and r["steps"] == 40 and len(r["wall_s"]) == 2
    assert r["neighbor_builds"] == 2  # every 20 steps, unconditionally
    assert np.isfinite(r["atom_steps_per_s"]) and r["atom_steps_per_s"] > 0
    assert {"Pair", "Neigh", "Comm", "Modify"} <= set(r["fractions"])
    assert sum(r["fractions"].values()) == pytest.approx(1.0, abs=0.02)
    e = ref.run_lj(cells=5, threads=1, policy="exact", steps=40)
    assert e["dangerous_builds"] == 0 and e["neighbor_builds"] >= 1
    assert e["omp_threads"] == 1


@pytest.mark.parametrize("bad", [dict(policy="every"), dict(threads=0),
                                 dict(threads=1.5), dict(cells=1), dict(steps=0)])
def test_run_lj_rejects_bad_input(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        ref.run_lj(**bad)


def test_parse_log_reads_the_breakdown():
    text = """Loop time of 0.5 on 1 procs for 40 steps with 500 atoms
100.0% CPU use with 1 MPI tasks x 2 OpenMP threads

Section |  min time  |  avg time  |  max time  |%varavg| %total
---------------------------------------------------------------
Pair    | 0.4        | 0.4        | 0.4        |   0.0 | 80.00
Neigh   | 0.05       | 0.05       | 0.05       |   0.0 | 10.00
Other   |            | 0.05       |            |       | 10.00
Neighbor list builds = 3
Dangerous builds = 0
"""
    r = ref.parse_log(text)
    assert r["loop_s"] == 0.5 and r["omp_threads"] == 2 and r["cpu_use"] == 1.0
    assert r["fractions"] == {"Pair": 0.8, "Neigh": 0.1, "Other": 0.1}
    assert r["neighbor_builds"] == 3 and r["dangerous_builds"] == 0


# ---------------------------------------------------------------- granular

KN, GN, GT, MU = 1500.0, 30.0, 7.0, 0.4  # none of them GRAN's


def _two_spheres(x, v, masses, meff_for_coeffs):
    """Forces LAMMPS puts on spheres with the planned model's parameters."""
    cmds, _ = ref.granular_commands(12.0, 12.0, None, d=1.0, mass=1.0, kn=KN,
                                    gn=GN, gt=GT, mu=MU, g=0.0)
    L = ref.new_lammps()
    try:
        L.commands_list(cmds)
        ref.create_spheres(L, np.asarray(x), np.asarray(v), 1.0, 1.0)
        for i, m in enumerate(masses):
            L.command(f"set atom {i + 1} mass {m!r}")
        c = ref.gran_hooke_coeffs(KN, GN, GT, MU, meff_for_coeffs)
        L.commands_list([f"pair_style gran/hooke {ref._fmt(c)}", "pair_coeff * *",
                         "run 0 post no"])
        n = len(x)
        ids = np.array(L.numpy.extract_atom("id")[:n])
        f = np.array(L.numpy.extract_atom("f")[:n])[np.argsort(ids)]
    finally:
        L.close()
    return f


def _planned_pair_force(xi, xj, vi, vj, d=1.0):
    """The planned model's force on i: (kn delta - gn vn) n, Coulomb-limited
    tangential damping."""
    dx = np.asarray(xi) - np.asarray(xj)
    r = np.linalg.norm(dx)
    n = dx / r
    vr = np.asarray(vi) - np.asarray(vj)
    vn = vr @ n
    vt = vr - vn * n
    fn = KN * (d - r) - GN * vn
    ft = min(MU * abs(fn), GT * np.linalg.norm(vt))
    return fn * n - ft * vt / np.linalg.norm(vt), fn, MU * abs(fn), GT * np.linalg.norm(vt)


@pytest.mark.parametrize("vt_scale,regime", [(0.05, "viscous"), (20.0, "coulomb")])
def test_gran_hooke_pair_is_the_planned_model(vt_scale, regime):
    # unequal masses: the conversion must use meff = m1 m2 / (m1 + m2)
    m1, m2 = 1.0, 3.0
    meff = m1 * m2 / (m1 + m2)
    x = [[5.0, 5.0, 5.0], [5.9, 5.1, 5.05]]
    v = [[0.3, vt_scale, -0.01], [-0.2, 0.05, 0.04 * vt_scale]]
    f = _two_spheres(x, v, [m1, m2], meff)
    want, fn, coulomb, viscous = _planned_pair_force(x[0], x[1], v[0], v[1])
    assert (viscous < coulomb) == (regime == "viscous")
    assert fn > 0
    np.testing.assert_allclose(f[0], want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f[1], -want, rtol=1e-12, atol=1e-12)
    # gamma_n taken as gn itself (no meff division) gives another force
    f_raw = _two_spheres(x, v, [m1, m2], 1.0)
    assert np.max(np.abs(f_raw[0] - want)) > 1.0


def test_gran_hooke_pair_is_not_clipped_when_separating():
    x = [[5.0, 5.0, 5.0], [5.99, 5.0, 5.0]]
    v = [[-1.0, 0.5, 0.0], [1.0, 0.0, 0.0]]
    f = _two_spheres(x, v, [1.0, 1.0], 0.5)
    want, fn, _, _ = _planned_pair_force(x[0], x[1], v[0], v[1])
    assert fn < 0  # damping beats the spring: an attractive normal force
    np.testing.assert_allclose(f[0], want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("vx", [0.1, 3.0])
def test_wall_gran_uses_the_sphere_mass(vx):
    m, z, vz = 2.5, 0.45, -0.2
    cmds, _ = ref.granular_commands(10.0, 10.0, None, d=1.0, mass=m, kn=KN, gn=GN,
                                    gt=GT, mu=MU, g=0.0)
    L = ref.new_lammps()
    try:
        L.commands_list(cmds)
        ref.create_spheres(L, np.array([[5.0, 5.0, z]]), np.array([[vx, 0.0, vz]]), 1.0, m)
        L.command("run 0 post no")
        f = np.array(L.numpy.extract_atom("f")[:1])[0]
    finally:
        L.close()
    fn = KN * (0.5 - z) - GN * vz  # wall normal +z, sphere's vn = vz
    ft = min(MU * abs(fn), GT * abs(vx))
    np.testing.assert_allclose(f, [-ft, 0.0, fn], rtol=1e-12, atol=1e-12)


def test_granular_free_fall_before_contact():
    g, dt, steps = 2.0, 5e-4, 40
    L, s = ref.granular_lammps(200, None, v0=0.0, spacing=1.2, g=g, dt=dt)
    try:
        L.command(f"run {steps} post no")
        n = L.extract_setting("nlocal")
        ids = np.array(L.numpy.extract_atom("id")[:n])
        order = np.argsort(ids)
        x = np.array(L.numpy.extract_atom("x")[:n])[order]
        v = np.array(L.numpy.extract_atom("v")[:n])[order]
    finally:
        L.close()
    t = steps * dt
    # no contact yet: every sphere falls as a point mass (Verlet is exact
    # for a constant force)
    np.testing.assert_allclose(v[:, 2], -g * t, rtol=1e-12)
    np.testing.assert_allclose(x[:, 2], s["x"][:, 2] - 0.5 * g * t * t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(x[:, :2], s["x"][:, :2])


def test_granular_box_is_filled_without_overlap():
    for spacing in (1.0, 1.3):
        w, h, x = ref.granular_box(1000, d=1.0, spacing=spacing)
        assert x.shape == (1000, 3)
        assert np.all(x[:, :2] >= 0.5 - 1e-12) and np.all(x[:, :2] <= w - 0.5 + 1e-12)
        assert np.all(x[:, 2] >= 0.5 - 1e-12) and np.all(x[:, 2] <= h - 0.5)
        d2 = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1)
        np.fill_diagonal(d2, np.inf)
        assert d2.min() >= 1.0 - 1e-12


def test_run_granular_keeps_every_sphere():
    r = ref.run_granular(300, threads=1, steps=30, settle=20, kn=KN, gn=GN)
    assert r["atoms_left"] == 300 and r["steps"] == 30 and r["settle"] == 20
    assert np.isfinite(r["particle_steps_per_s"]) and r["particle_steps_per_s"] > 0
    assert r["omp_threads"] == 1


@pytest.mark.parametrize("bad", [dict(kn=-1.0), dict(gn=np.nan), dict(meff=0.0)])
def test_gran_hooke_coeffs_rejects_bad_input(bad):
    args = dict(kn=KN, gn=GN, gt=GT, mu=MU, meff=1.0, **{})
    args.update(bad)
    with pytest.raises(ValueError, match=next(iter(bad))):
        ref.gran_hooke_coeffs(**args)


def test_granular_rejects_unknown_parameter():
    with pytest.raises(TypeError, match="unknown granular parameters"):
        ref.granular_lammps(10, kn_wall=5.0)
