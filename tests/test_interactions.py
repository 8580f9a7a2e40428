"""Particle interactions in the Scene API (issue 11): radii, the periodic Box,
LennardJones, Contact and PairForce over the shared neighbour list.

Forces and energies are checked against an O(N^2) NumPy brute force written
here; values differ from every default (eps, sigma, cutoff, radii, box).
"""

import math

import numba
import numpy as np
import pytest

import fastparticles as fp
from fastparticles import _jit
from fastparticles.forces.pairs import LJ_CURVATURE, SKIN_FRACTION

EPS, SIG, RC = 0.8, 1.05, 2.4
LO = np.array([-1.0, 0.5, 2.0])
SIDE = np.array([6.5, 6.0, 7.0])


def lattice(k, spacing, origin, jitter, seed):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return origin + (g + 0.5) * spacing + rng.uniform(-jitter, jitter, g.shape)


def separations(x, periodic, L):
    """l[i, j] = x_i - x_j, minimum image on periodic axes."""
    l = x[:, None, :] - x[None, :, :]
    for a in range(3):
        if periodic[a]:
            l[..., a] -= L[a] * np.rint(l[..., a] / L[a])
    return l


def lj_brute(x, periodic, L, eps=EPS, sig=SIG, rc=RC, shift=False):
    l = separations(x, periodic, L)
    r2 = (l ** 2).sum(-1)
    np.fill_diagonal(r2, np.inf)
    inside = r2 < rc * rc
    s6 = np.where(inside, (sig * sig / r2) ** 3, 0.0)
    ff = np.where(inside, 24 * eps * s6 * (2 * s6 - 1) / r2, 0.0)
    f = (ff[..., None] * l).sum(1)
    u_rc = 4 * eps * ((sig / rc) ** 12 - (sig / rc) ** 6) if shift else 0.0
    u = np.where(inside, 4 * eps * (s6 * s6 - s6) - u_rc, 0.0)
    return f, 0.5 * u.sum()


def contact_brute(x, v, rad, kn, gn, mu, periodic, L):
    n = len(x)
    l = separations(x, periodic, L)
    f = np.zeros((n, 3))
    e = 0.0
    for i in range(n):
        for j in range(n):
            r = np.linalg.norm(l[i, j])
            d = rad[i] + rad[j] - r
            if i == j or d <= 0:
                continue
            nrm = l[i, j] / r
            dv = v[i] - v[j]
            vn = dv @ nrm
            fn = kn * d - gn * vn
            ft = -gn * (dv - vn * nrm)
            if np.linalg.norm(ft) > mu * abs(fn):
                ft *= mu * abs(fn) / np.linalg.norm(ft)
            f[i] += fn * nrm + ft
            e += 0.25 * kn * d * d
    return f, e


def lj_scene(periodic, seed=3, dtype=np.float64, shift=False):
    x = lattice(4, SIDE / 4, LO, 0.25, seed)
    if any(periodic):  # a pair just across the corner of the box, one particle unwrapped
        x[0] = LO + 0.3
        x[-1] = LO + SIDE - 0.35
        x[2, 0] += SIDE[0] * periodic[0]
    s = fp.Scene(dtype)
    s.add_particles(x, v=np.random.default_rng(seed).normal(0, 0.3, x.shape))
    if any(periodic):
        s.add(fp.Box(LO, LO + SIDE, periodic=periodic))
    s.add(fp.LennardJones(EPS, SIG, RC, shift=shift))
    return s, x


# -- forces and energies against the brute force ---------------------------------------
@pytest.mark.parametrize("periodic", [(False, False, False), (True, False, True),
                                      (True, True, True)])
def test_lj_force_and_energy_match_brute_force(periodic):
    for shift in (False, True):
        s, x = lj_scene(periodic, shift=shift)
        f_ref, e_ref = lj_brute(x, periodic, SIDE, shift=shift)
        np.testing.assert_allclose(s.f, f_ref, rtol=1e-10, atol=1e-10 * np.abs(f_ref).max())
        assert s.energy().potential == pytest.approx(e_ref, rel=1e-11)
    if any(periodic):
        # the pair across the boundary is in: particles 0 and -1 are 0.65 apart per
        # axis (minimum image), and the brute force without images gives another force
        f_free, _ = lj_brute(x, (False, False, False), SIDE)
        assert not np.allclose(f_free[0], f_ref[0])


@pytest.mark.parametrize("periodic", [(False, False, False), (False, True, True)])
def test_contact_force_and_energy_match_brute_force(periodic):
    rng = np.random.default_rng(11)
    x = LO + rng.random((60, 3)) * SIDE
    v = rng.normal(0, 0.7, x.shape)
    rad = rng.uniform(0.4, 0.8, len(x))
    kn, gn, mu = 350.0, 2.5, 0.35
    s = fp.Scene()
    s.add_particles(x, v=v, radius=rad)
    if any(periodic):
        s.add(fp.Box(LO, LO + SIDE, periodic=periodic))
    s.add(fp.Contact(kn, gn, mu))
    f_ref, e_ref = contact_brute(x, v, rad, kn, gn, mu, periodic, SIDE)
    assert np.abs(f_ref).max() > 0
    np.testing.assert_allclose(s.f, f_ref, rtol=1e-10, atol=1e-10 * np.abs(f_ref).max())
    assert s.energy().potential == pytest.approx(e_ref, rel=1e-11)


@numba.njit
def _soft(l, dv, r):
    # an odd pair force: a soft repulsion and a velocity damping
    c = 3.0 * (1.7 - r) - 0.4 * (l[0] * dv[0] + l[1] * dv[1] + l[2] * dv[2]) / r
    return c * l[0] / r, c * l[1] / r, c * l[2] / r


def test_user_pair_force_matches_brute_force():
    per = (True, True, False)
    x = lattice(3, SIDE / 3, LO, 0.3, 2)
    v = np.random.default_rng(2).normal(0, 1, x.shape)
    s = fp.Scene()
    s.add_particles(x, v=v)
    s.add(fp.Box(LO, LO + SIDE, periodic=per))
    s.add(fp.PairForce(_soft, 1.7))
    l = separations(x, per, SIDE)
    f = np.zeros_like(x)
    for i in range(len(x)):
        for j in range(len(x)):
            r = np.linalg.norm(l[i, j])
            if i != j and r < 1.7:
                f[i] += np.array(_soft.py_func(tuple(l[i, j]), tuple(v[i] - v[j]), r))
    assert np.abs(f).max() > 0
    np.testing.assert_allclose(s.f, f, rtol=1e-10, atol=1e-12)
    assert "pair force _soft" in str(s.plan())


def test_pair_kinds_add_up():
    rng = np.random.default_rng(5)
    x = LO + rng.random((40, 3)) * SIDE
    rad = np.full(len(x), 0.55)
    s = fp.Scene()
    s.add_particles(x, radius=rad)
    box = s.add(fp.Box(LO, LO + SIDE))
    s.add(fp.LennardJones(EPS, SIG, RC))
    s.add(fp.Contact(120.0, 0.0, 0.0))
    per = box.periodic
    f_lj, e_lj = lj_brute(x, per, SIDE)
    f_c, e_c = contact_brute(x, np.zeros_like(x), rad, 120.0, 0.0, 0.0, per, SIDE)
    np.testing.assert_allclose(s.f, f_lj + f_c, rtol=1e-9, atol=1e-9 * np.abs(f_lj).max())
    assert s.energy().potential == pytest.approx(e_lj + e_c, rel=1e-10)


# -- two spheres, head on ------------------------------------------------------------
@pytest.mark.parametrize("m1, m2, gn", [(1.3, 0.7, 1.1), (2.0, 2.0, 0.0)])
def test_head_on_restitution_and_contact_time(m1, m2, gn):
    kn, r1, r2, u = 4000.0, 0.3, 0.45, 1.2
    m_eff = m1 * m2 / (m1 + m2)
    e_ref = math.exp(-math.pi * gn / math.sqrt(4 * m_eff * kn - gn * gn))
    tc_ref = math.pi / math.sqrt(kn / m_eff - (gn / (2 * m_eff)) ** 2)
    dt = tc_ref / 4000
    s = fp.Scene()
    # momentum zero: v1 m1 = -v2 m2, approach speed u
    s.add_particles([[0, 0, 0], [r1 + r2 + 0.01, 0, 0]],
                    v=[[u * m2 / (m1 + m2), 0, 0], [-u * m1 / (m1 + m2), 0, 0]],
                    mass=[m1, m2], radius=[r1, r2])
    s.add(fp.Contact(kn, gn, 0.4))
    in_contact = 0
    for _ in range(12000):
        s.step(dt, 1, method="verlet")
        gap = s.x[1, 0] - s.x[0, 0] - (r1 + r2)
        in_contact += gap < 0
        if in_contact and gap > 0.005:
            break
    e = (s.v[1, 0] - s.v[0, 0]) / u
    assert e == pytest.approx(e_ref, rel=2e-4)
    assert in_contact * dt == pytest.approx(tc_ref, abs=2 * dt)
    p = s.mass @ s.v
    assert np.abs(p).max() < 1e-13


# -- a column at rest ------------------------------------------------------------------
def _column(n, steps):
    m, R, kn, gn, g = 0.2, 0.05, 2.0e4, 6.0, 9.81
    d = [(n - 1 - j) * m * g / kn for j in range(n)]  # overlap of contact j, j+1
    z = [R]
    for j in range(n - 1):
        z.append(z[-1] + 2 * R - d[j])
    s = fp.Scene()
    x = np.zeros((n, 3))
    x[:, 2] = z
    s.add_particles(x, mass=m, radius=R)
    s.add(fp.Gravity((0.0, 0.0, -g)))
    s.add(fp.Plane((0, 0, 0), (0, 0, 1), restitution=0.0, friction=0.3))
    s.add(fp.Contact(kn, gn, 0.5))
    dt = 0.2 * s.stable_dt("symplectic_euler")
    x0 = s.x.copy()
    s.step(dt, steps, method="symplectic_euler")
    assert np.abs(s.x - x0).max() < 1e-6 * R
    assert np.abs(s.v).max() < 1e-6


def test_column_at_rest_stays_at_rest():
    _column(6, 3000)


@pytest.mark.slow
def test_column_at_rest_long():
    _column(10, 100_000)


# -- invariants --------------------------------------------------------------------------
def test_momentum_conserved_without_external_forces():
    s, _ = lj_scene((True, True, True), seed=8)
    rng = np.random.default_rng(8)
    s2 = fp.Scene()
    s2.add_particles(s.x, v=s.v, mass=rng.uniform(0.5, 2.0, s.n), radius=0.45)
    s2.add(fp.Box(LO, LO + SIDE))
    s2.add(fp.LennardJones(EPS, SIG, RC))
    s2.add(fp.Contact(300.0, 1.5, 0.3))
    p0 = s2.mass @ s2.v
    s2.step(0.002, 300, method="verlet")
    p1 = s2.mass @ s2.v
    scale = np.abs(s2.mass[:, None] * s2.v).sum()
    assert np.abs(p1 - p0).max() < 1e-13 * scale


def test_lj_energy_conserved_with_verlet():
    s, _ = lj_scene((True, True, True), seed=4, shift=True)
    e0 = s.energy().total
    s.step(0.002, 1500, method="verlet")
    e1 = s.energy().total
    assert abs(e1 - e0) < 2e-4 * abs(s.energy().kinetic)
    # positions stay wrapped into [lo, hi)
    assert np.all(s.x >= LO) and np.all(s.x < LO + SIDE)


def test_bits_independent_of_thread_count(monkeypatch):
    monkeypatch.setattr(_jit, "FORCE", "parallel")
    old = fp.get_threads()
    out = []
    try:
        for threads in (1, 2):
            fp.set_threads(threads)
            s, _ = lj_scene((True, False, True), seed=6)
            s2 = fp.Scene()
            s2.add_particles(s.x, v=s.v, radius=0.5)
            s2.add(s.box.replace())
            s2.add(fp.LennardJones(EPS, SIG, RC))
            s2.add(fp.Contact(200.0, 1.0, 0.4))
            s2.step(0.003, 60, method="verlet")
            out.append((s2.x.tobytes(), s2.v.tobytes()))
    finally:
        fp.set_threads(old)
    assert out[0] == out[1]


@pytest.mark.parametrize("periodic", [(True, False, True), (False, False, False)])
def test_lj_only_half_list_bits_independent_of_thread_count_and_list(monkeypatch, periodic):
    # LJ alone runs on the half list (one block per thread): 1 and 2 threads,
    # and the full-list kernel over the full list, give the same trajectory
    from fastparticles.kernels import pairs as kp
    monkeypatch.setattr(_jit, "FORCE", "parallel")
    old = fp.get_threads()
    out = []
    try:
        for threads, half in ((1, True), (2, True), (2, False)):
            fp.set_threads(threads)
            s, _ = lj_scene(periodic, seed=12)
            st = s.plan().forces[0]
            if not half:
                st._half_list, st._lj = False, kp.lj_forces_half.pick(st.n)
            s.step(0.003, 80, method="verlet")
            assert st.nl.half == half and st.builds > 1
            out.append((s.x.tobytes(), s.v.tobytes()))
    finally:
        fp.set_threads(old)
    assert out[0] == out[1] == out[2]


@pytest.mark.parametrize("method", fp.methods())
def test_every_method_runs_a_pair_scene(method):
    s, _ = lj_scene((True, True, True), seed=9, shift=True)
    s.add(fp.Gravity((0.0, 0.0, -0.4)))
    s.add(fp.Drag(0.05))
    e0 = s.energy().total
    s.step(0.0005, 40, method=method)
    assert np.all(np.isfinite(s.x)) and s.t == pytest.approx(0.02)
    assert abs(s.energy().total - e0) < 0.05 * abs(e0)


# -- planes and the spheres' surfaces ------------------------------------------------------
def test_plane_stops_the_surface():
    R = 0.35
    s = fp.Scene()
    s.add_particles([[0.2, -0.1, 2.0], [1.5, 0.0, 1.0]], radius=[R, 0.0])
    s.add(fp.Gravity((0.0, 0.0, -9.81)))
    s.add(fp.Plane((0, 0, -0.5), (0, 0, 1), restitution=0.0))
    s.step(1e-3, 2000, method="symplectic_euler")
    assert s.x[0, 2] == pytest.approx(-0.5 + R, abs=1e-9)
    assert s.x[1, 2] == pytest.approx(-0.5, abs=1e-9)  # a point: its centre
    assert "surfaces" in str(s.plan())


# -- the plan, the estimate, edge cases ------------------------------------------------------
def test_plan_shows_the_pair_stage_only_when_present():
    s = fp.Scene()
    s.add_particles(lattice(2, 1.5, LO, 0.0, 0))
    assert "neighbor" not in str(s.plan()) and "pairs" not in s.plan().stages
    lj = s.add(fp.LennardJones(EPS, SIG, RC))
    assert "neighbor list" in str(s.plan()) and "pairs" in s.plan().stages
    assert f"skin {SKIN_FRACTION * RC:g}" in str(s.plan())
    s.remove(lj)
    assert "neighbor" not in str(s.plan()) and "pairs" not in s.plan().stages
    c = s.add(fp.Contact(50.0))  # no radii: contact adds nothing
    assert "pairs" not in s.plan().stages
    s.remove(c)


def test_stable_dt_sees_the_pair_stiffness():
    s = fp.Scene()
    s.add_particles([[0, 0, 0], [1, 0, 0], [3, 0, 0]], mass=[0.5, 2.0, 0.25], radius=0.2)
    assert s.stable_dt("verlet") == math.inf
    s.add(fp.Contact(800.0))
    assert s.stable_dt("verlet") == pytest.approx(2 / math.sqrt(2 * 800.0 / 0.25))
    s2 = fp.Scene()
    s2.add_particles([[0, 0, 0], [1.2, 0, 0]], mass=[1.5, 3.0])
    s2.add(fp.LennardJones(EPS, SIG, RC))
    k = LJ_CURVATURE * EPS / SIG ** 2
    assert LJ_CURVATURE == pytest.approx(57.1464, rel=1e-5)
    assert s2.stable_dt("verlet") == pytest.approx(2 / math.sqrt(2 * k / 1.5))


@pytest.mark.parametrize("n", [0, 1])
def test_zero_and_one_particle(n):
    s = fp.Scene()
    s.add_particles(np.full((n, 3), 0.7), radius=0.3)
    s.add(fp.Box(LO, LO + SIDE))
    s.add(fp.LennardJones(EPS, SIG, RC))
    s.add(fp.Contact(10.0, 0.5, 0.2))
    s.step(0.01, 5, method="verlet")
    assert s.energy().potential == 0.0
    assert s.n == n


def test_all_in_one_cell_and_one_far_away():
    rng = np.random.default_rng(4)
    x = rng.random((30, 3)) * 0.8 * SIG + 10.0
    x = np.vstack([x * 1.0, [[1e9, -3e8, 2e9]]])
    s = fp.Scene()
    s.add_particles(x)
    s.add(fp.LennardJones(EPS, SIG, RC))
    f_ref, e_ref = lj_brute(x, (False, False, False), SIDE)
    np.testing.assert_allclose(s.f, f_ref, rtol=1e-9, atol=1e-9 * np.abs(f_ref).max())
    assert s.energy().potential == pytest.approx(e_ref, rel=1e-10)
    assert np.all(s.f[-1] == 0)


@pytest.mark.parametrize("method", ["verlet", "symplectic_euler", "rk45", "implicit_euler"])
def test_nan_positions_give_an_instability_error(method):
    s, _ = lj_scene((True, True, True), seed=2)
    s.add_particles([[0.0, 1.0, 2.5]], radius=0.4)
    s.add(fp.Contact(30.0, 0.2, 0.1))
    s.add(fp.Plane((0, 0, -5.0), (0, 0, 1)))
    x = s.x.copy()
    x[5, 1] = np.nan
    s.x[...] = x
    with pytest.raises(fp.InstabilityError):
        if method == "rk45":
            s.run(0.03, method=method)
        else:
            s.step(0.001, 30, method=method)
    assert math.isnan(s.energy().potential)


@pytest.mark.parametrize("method", fp.methods())
def test_every_method_runs_a_sphere_pile(method):
    # spheres dropped into a box of planes: contacts, sphere-plane path, friction
    x = lattice(3, 0.5, np.array([0.0, 0.0, 0.3]), 0.05, 7)
    s = fp.Scene()
    s.add_particles(x, mass=0.05, radius=0.2)
    s.add(fp.Gravity((0.0, 0.0, -9.81)))
    s.add(fp.Drag(0.02))
    for point, normal in [((0, 0, 0), (0, 0, 1)), ((-0.2, 0, 0), (1, 0, 0)),
                          ((1.7, 0, 0), (-1, 0, 0))]:
        s.add(fp.Plane(point, normal, restitution=0.3, friction=0.4))
    s.add(fp.Contact(800.0, 0.6, 0.4))
    dt = 0.3 * min(s.stable_dt("verlet"), s.stable_dt(method))
    if method == "rk45":
        s.run(60 * dt, method=method)
    else:
        s.step(dt, 60, method=method)
    assert np.all(np.isfinite(s.x))
    assert s.x[:, 2].min() >= 0.2 - 1e-9  # no surface below the floor
    assert s.x[:, 0].min() >= 0.0 - 1e-9 and s.x[:, 0].max() <= 1.5 + 1e-9


def test_float32_scene_follows_float64():
    out = []
    for dt in (np.float64, np.float32):
        s, _ = lj_scene((True, False, True), seed=12, dtype=dt)
        out.append((s.f.astype(np.float64), s.energy().potential))
        s.step(0.002, 20, method="verlet")
        assert s.x.dtype == dt and np.all(np.isfinite(s.x))
    np.testing.assert_allclose(out[1][0], out[0][0], atol=1e-4 * np.abs(out[0][0]).max())
    assert out[1][1] == pytest.approx(out[0][1], rel=1e-4)


# -- validation ------------------------------------------------------------------------------
@pytest.mark.parametrize("make, field", [
    (lambda: fp.LennardJones(epsilon=0.0), "LennardJones.epsilon"),
    (lambda: fp.LennardJones(sigma=-1.0), "LennardJones.sigma"),
    (lambda: fp.LennardJones(cutoff=math.inf), "LennardJones.cutoff"),
    (lambda: fp.LennardJones(shift=1), "LennardJones.shift"),
    (lambda: fp.LennardJones(skin=-0.1), "LennardJones.skin"),
    (lambda: fp.Contact(0.0), "Contact.stiffness"),
    (lambda: fp.Contact(5.0, damping=-1.0), "Contact.damping"),
    (lambda: fp.Contact(5.0, friction=math.nan), "Contact.friction"),
    (lambda: fp.Contact("5"), "Contact.stiffness"),
    (lambda: fp.PairForce(_soft, 0.0), "PairForce.cutoff"),
    (lambda: fp.PairForce(lambda l, dv, r: (0, 0, 0), 1.0), "PairForce.fn"),
    (lambda: fp.Box((0, 0, 0), (1, 0, 1)), "Box.hi"),
    (lambda: fp.Box((0, 0), (1, 1, 1)), "Box.lo"),
    (lambda: fp.Box((0, 0, 0), (1, 1, math.inf)), "Box.hi"),
    (lambda: fp.Box((0, 0, 0), (1, 1, 1), periodic=(True, False)), "Box.periodic"),
    (lambda: fp.Box((0, 0, 0), (1, 1, 1), periodic=(True, 0, True)), "Box.periodic"),
])
def test_records_validate_every_field(make, field):
    with pytest.raises((TypeError, ValueError), match=field.replace(".", r"\.")):
        make()


def test_record_fields_kept():
    lj = fp.LennardJones(epsilon=0.6, sigma=1.3, cutoff=3.1, shift=True, skin=0.45)
    assert (lj.epsilon, lj.sigma, lj.cutoff, lj.shift, lj.skin) == (0.6, 1.3, 3.1, True, 0.45)
    c = fp.Contact(stiffness=900.0, damping=1.5, friction=0.25)
    assert (c.stiffness, c.damping, c.friction) == (900.0, 1.5, 0.25)
    b = fp.Box((1, 2, 3), (4, 6, 8), periodic=(False, True, False))
    assert b.periodic == (False, True, False) and b.length.tolist() == [3, 4, 5]
    with pytest.raises(AttributeError):
        lj.sigma = 2.0
    assert lj.replace(sigma=1.4).sigma == 1.4


def test_radius_validated_and_kept():
    s = fp.Scene(np.float32)
    with pytest.raises(ValueError, match="radius"):
        s.add_particles([[0, 0, 0], [1, 1, 1]], radius=[0.1, -0.2])
    with pytest.raises(ValueError, match="radius"):
        s.add_particles([[0, 0, 0]], radius=1e39)  # overflows float32
    with pytest.raises(ValueError, match="radius"):
        s.add_particles([[0, 0, 0], [1, 1, 1]], radius=[0.1, 0.2, 0.3])
    assert s.n == 0
    s.add_particles([[0, 0, 0], [1, 1, 1]], radius=[0.1, 0.25])
    s.add_particles([[2, 0, 0]])
    assert s.radius.dtype == np.float32
    np.testing.assert_array_equal(s.radius, np.float32([0.1, 0.25, 0.0]))
    with pytest.raises(ValueError):
        s.radius[0] = 1.0


def test_one_box_and_one_that_fits():
    s = fp.Scene()
    s.add_particles(lattice(2, 1.0, LO, 0.0, 0), radius=0.3)
    s.add(fp.Box(LO, LO + SIDE))
    with pytest.raises(ValueError, match="one box per scene"):
        s.add(fp.Box(LO, LO + 2 * SIDE))
    with pytest.raises(ValueError, match=r"LennardJones\.cutoff.*half the periodic box"):
        s.add(fp.LennardJones(cutoff=3.4))
    with pytest.raises(ValueError, match="smaller skin"):
        s.add(fp.LennardJones(cutoff=2.9, skin=0.5))
    s.add(fp.LennardJones(cutoff=2.8))  # the default skin (0.336) shrinks to fit
    assert s.plan().forces[0].skin == pytest.approx(0.5 * SIDE.min() - 2.8)
    s.remove(s.box)
    with pytest.raises(ValueError, match=r"LennardJones\.cutoff"):
        s.add(fp.Box(LO, LO + 5.0))
    assert s.box is None and len(s.forces) == 1


def test_radius_too_large_for_the_box_is_refused_at_add():
    s = fp.Scene()
    s.add_particles(lattice(2, 1.0, LO, 0.0, 0), radius=0.3)
    s.add(fp.Box(LO, LO + SIDE, periodic=(False, True, False)))
    s.add(fp.Contact(75.0, 0.5, 0.1))
    with pytest.raises(ValueError, match="radius"):
        s.add_particles([[0.0, 1.0, 3.0]], radius=1.6)  # range 3.2 > L/2 = 3
    assert s.n == 8
    s.add_particles([[0.0, 1.0, 3.0]], radius=1.2)
    assert s.plan().forces[0].range == pytest.approx(2.4)


def test_rebuilt_on_displacement_and_bits_independent_of_the_skin():
    runs = []
    for skin in (0.05, 0.45):
        s, _ = lj_scene((True, True, False), seed=13)
        s.remove(s.forces[0])
        s.add(fp.LennardJones(EPS, SIG, RC, skin=skin))
        s.step(0.002, 150, method="verlet")
        runs.append((s.x.tobytes(), s.v.tobytes(), s.plan().forces[0].builds))
    assert runs[0][:2] == runs[1][:2]  # same pairs within the cutoff: same bits
    assert runs[0][2] > runs[1][2] >= 1  # a thinner skin is rebuilt more often
    # the rebuild rule: more than skin/2 of displacement, and only then
    s, _ = lj_scene((False, False, False), seed=13)
    st = s.plan().forces[0]
    _ = s.f
    assert st.builds == 1
    half = 0.5 * st.skin
    s.x[3, 0] += 0.9 * half
    _ = s.f
    assert st.builds == 1
    s.x[3, 0] += 0.2 * half
    _ = s.f
    assert st.builds == 2


@pytest.mark.parametrize("method", ["euler", "symplectic_euler", "verlet", "rk4"])
def test_sphere_on_planes_is_its_centre_on_moved_planes(method):
    # a sphere of radius R against planes (P, N) has the bits of a point
    # against the planes (P + R N, N): a wedge, so the corner path runs too
    rng = np.random.default_rng(21)
    x = rng.uniform(0.5, 1.5, (20, 3))
    v = rng.normal(0, 2.0, x.shape)
    R = rng.uniform(0.05, 0.3, len(x))
    planes = [fp.Plane((0, 0, 0.1), (0.3, 0.1, 1.0), 0.4, 0.6),
              fp.Plane((0.2, 0, 0), (1.0, -0.2, 0.5), 0.7, 0.2)]
    out = []
    for k in range(len(x)):
        sphere, point = fp.Scene(), fp.Scene()
        sphere.add_particles(x[k:k + 1], v=v[k:k + 1], radius=R[k])
        point.add_particles(x[k:k + 1], v=v[k:k + 1])
        for s in (sphere, point):
            s.add(fp.Gravity((0.5, 0.0, -9.81)))
        for p in planes:  # both normals renormalised from the same input: the same bits
            q = sphere.add(fp.Plane(p.point, p.normal, p.restitution, p.friction))
            point.add(fp.Plane(q.point + R[k] * q.normal, p.normal, p.restitution, p.friction))
            assert np.array_equal(point.planes[-1].normal, q.normal)
        for s in (sphere, point):
            s.step(2e-3, 300, method=method)
        out.append((sphere.x.tobytes() == point.x.tobytes(), sphere.v.tobytes() == point.v.tobytes()))
    assert all(a and b for a, b in out)


def test_free_particles_wrap_in_a_periodic_box():
    x = np.array([[0.2, 0.3, 2.4], [5.0, 6.1, 8.0]])
    v = np.array([[-3.0, 1.0, 0.5], [2.0, -7.0, 1.0]])
    s = fp.Scene()
    s.add_particles(x, v=v)
    s.add(fp.Box(LO, LO + SIDE, periodic=(True, True, False)))
    assert "wrap" in s.plan().stages and "periodic wrap (xy)" in str(s.plan())
    s.step(0.01, 200, method="euler")
    free = x + 2.0 * v
    want = free.copy()
    want[:, :2] = LO[:2] + np.mod(free[:, :2] - LO[:2], SIDE[:2])
    np.testing.assert_allclose(s.x, want, atol=1e-12)
    assert np.all(s.x[:, :2] >= LO[:2]) and np.all(s.x[:, :2] < (LO + SIDE)[:2])
