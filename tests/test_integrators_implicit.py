"""Baraff-Witkin implicit Euler: exact on a linear spring, stiff equilibrium,
stability far past explicit limits, PCG against a dense NumPy solve."""

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods
from fastparticles.kernels import implicit as kimp

import naive_integrators as naive

G = np.array([0.0, 0.0, -9.81])


def test_exact_backward_euler_on_axial_spring():
    # Along its own axis a spring (with damping and drag) is linear in (x, v):
    # backward Euler is one linear solve, and the linearised step must equal it.
    ma, mb, ks, kd, r, k, h = 1.0, 3.0, 2e4, 5.0, 1.0, 0.3, 0.05  # omega h ~ 8
    xa, xb, va, vb = 0.0, 1.3, 0.4, -0.2
    s = fp.Scene()
    s.add_particles([[xa, 0, 0], [xb, 0, 0]], v=[[va, 0, 0], [vb, 0, 0]], mass=[ma, mb])
    s.add(fp.Springs([[0, 1]], ks=ks, kd=kd, rest=r))
    s.add(fp.Drag(k))
    s.step(h, method="implicit_euler")
    # unknowns (xa1, xb1, va1, vb1); l = xa - xb < 0 so u = -e_x and
    # f_a = ks (xb - xa - r) - kd (va - vb) - k va.
    M = np.zeros((4, 4))
    rhs = np.zeros(4)
    M[0] = [1, 0, -h, 0]
    rhs[0] = xa
    M[1] = [0, 1, 0, -h]
    rhs[1] = xb
    # ma va1 = ma va + h [ks (xb1 - xa1 - r) - kd (va1 - vb1) - k va1]
    M[2] = [h * ks, -h * ks, ma + h * kd + h * k, -h * kd]
    rhs[2] = ma * va - h * ks * r
    M[3] = [-h * ks, h * ks, -h * kd, mb + h * kd + h * k]
    rhs[3] = mb * vb + h * ks * r
    xa1, xb1, va1, vb1 = np.linalg.solve(M, rhs)
    np.testing.assert_allclose(s.x[:, 0], [xa1, xb1], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(s.v[:, 0], [va1, vb1], rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(s.x[:, 1:], 0.0)


def hanging(ks=1e6, m=1.0):
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0]], mass=m)
    s.pin([0])
    s.add(fp.Gravity(G))
    s.add(fp.Springs([[0, 1]], ks=ks, kd=0.0, rest=1.0))
    return s


def test_stiff_hanging_spring_settles_at_equilibrium():
    ks, m, dt = 1e6, 1.0, 1e-2  # omega dt = 10
    s = hanging(ks, m)
    s.step(dt, n=200, method="implicit_euler")
    z_eq = -(1.0 + m * 9.81 / ks)
    assert s.x[1, 2] == pytest.approx(z_eq, abs=1e-12)
    assert abs(s.v[1, 2]) < 1e-9
    np.testing.assert_array_equal(s.x[0], 0.0)
    # the same step is far past every explicit limit
    e = hanging(ks, m)
    with pytest.warns(fp.StabilityWarning), pytest.raises(fp.InstabilityError):
        e.step(dt, n=20, method="symplectic_euler")


def test_energy_of_undamped_oscillator_shrinks_by_1_over_1_plus_y2():
    # backward Euler on x'' = -omega^2 x: the energy is multiplied by 1/(1 + y^2)
    omega, dt = 100.0, 0.05  # y = 5
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [1.001, 0.0, 0.0]])
    s.pin([0])
    s.add(fp.Springs([[0, 1]], ks=omega ** 2, kd=0.0, rest=1.0))
    e0 = s.energy().total
    s.step(dt, n=3, method="implicit_euler")
    assert s.energy().total == pytest.approx(e0 / (1 + (omega * dt) ** 2) ** 3, rel=1e-6)


def cloth_scene(nx=8, ks=1e4, kd=1.0, m=0.01):
    from fastparticles import builders

    x, st, sh, corners = builders.cloth((nx, nx), 0.05, origin=(0, 0, 1))
    s = fp.Scene()
    s.add_particles(x, mass=m)
    s.add(fp.Gravity(G))
    s.add(fp.Springs(np.concatenate([st, sh]), ks=ks, kd=kd))
    s.pin(corners[:2])
    return s


def test_stable_far_past_explicit_limit_on_cloth():
    s = cloth_scene()
    # Gershgorin bound on omega_max for this cloth, as in docs/numerics.md
    omega_max = np.sqrt(8 * 1e4 * 2 / 0.01)
    dt = 0.02
    assert omega_max * dt > 50
    pinned = s.x[s.pinned].copy()
    e0 = s.energy().total
    energies = []
    for _ in range(50):
        s.step(dt, method="implicit_euler")
        energies.append(s.energy().total)
        assert np.all(np.isfinite(s.x))
    assert max(energies) <= e0 + 1e-9
    assert np.all(np.abs(s.x[:, :2]) < 1.0) and np.all(s.x[:, 2] > -1.0)
    np.testing.assert_array_equal(s.x[s.pinned], pinned)


def random_network(seed=3, n=7):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    v = rng.normal(size=(n, 3))
    pairs = np.array([[i, j] for i in range(n) for j in range(i + 1, n) if (i * j + 1) % 3])
    m = len(pairs)
    L = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    rest = L * rng.uniform(0.6, 1.4, m)  # some springs compressed, some stretched
    return x, v, pairs, rng.uniform(10, 1e3, m), rng.uniform(0, 2, m), rest, \
        rng.uniform(0.5, 2, n)


def test_pcg_step_matches_dense_solve_with_pins_and_clamp():
    x, v, pairs, ks, kd, rest, mass = random_network()
    h, k = 0.05, 0.7
    assert np.any(np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) < rest)
    s = fp.Scene()
    s.add_particles(x, v=v, mass=mass)
    s.add(fp.Gravity(G))
    s.add(fp.Drag(k))
    s.add(fp.Springs(pairs, ks=ks, kd=kd, rest=rest))
    s.pin([2, 5])
    pinned = np.zeros(len(mass), bool)
    pinned[[2, 5]] = True
    v0 = s.v.copy()
    f0 = s.f.copy()
    integ = methods.get("implicit_euler")
    integ.cg_tol = 1e-12
    try:
        s.step(h, method="implicit_euler")
    finally:
        integ.cg_tol = None
    dv = naive.implicit_dv(x, v0, f0, mass, pinned, h, k, pairs, ks, kd, rest)
    np.testing.assert_allclose(s.v, v0 + dv, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(s.x, x + h * (v0 + dv), rtol=1e-8, atol=1e-10)
    assert integ.last_residual <= 1e-12


def test_clamped_system_is_positive_definite():
    x, v, pairs, ks, kd, rest, mass = random_network(seed=4)
    A, _ = naive.implicit_matrix(x, mass, np.zeros(len(mass), bool), 0.1, 0.0, pairs,
                                 ks, kd, rest)
    assert np.allclose(A, A.T) and np.linalg.eigvalsh(A).min() > 0
    u = np.zeros((3, len(pairs)))
    c = np.zeros(len(pairs))
    kimp.spring_frames(np.ascontiguousarray(x.T), pairs[:, 0].copy(), pairs[:, 1].copy(),
                       rest, u, c)
    L = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    np.testing.assert_allclose(c, np.maximum(0, 1 - rest / L), rtol=1e-14)
    assert np.any(c == 0)


def test_parallel_pcg_gives_the_same_bits():
    x, v, pairs, ks, kd, rest, mass = random_network(seed=5, n=9)
    s = fp.Scene()
    s.add_particles(x, v=v, mass=mass)
    s.add(fp.Springs(pairs, ks=ks, kd=kd, rest=rest))
    s.pin([0])
    plan = s.plan("implicit_euler")
    sp = plan.springs
    xs, vs = np.ascontiguousarray(x.T), np.ascontiguousarray(s.v.T)
    f0 = np.ascontiguousarray(s.f.T)
    u, c = np.zeros((3, sp.count)), np.zeros(sp.count)
    kimp.spring_frames(xs, sp.a, sp.b, sp.rest, u, c)
    outs = []
    for kern in kimp.cg_solve.dispatchers:
        work = [np.zeros((3, len(mass))) for _ in range(6)]
        it, res = kern(plan.mass, plan.inv_mass, 0.0, 0.1, f0, vs,
                       (sp.a, sp.b, sp.ks, sp.kd, u, c, sp.ptr, sp.spring, sp.sign), 1e-12, 200,
                       (*work, np.zeros((3, sp.count))))
        outs.append((it, work[0]))
    assert outs[0][0] == outs[1][0]
    assert np.array_equal(outs[0][1], outs[1][1])
