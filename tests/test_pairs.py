"""Pair kernels over the neighbor list against brute-force NumPy references."""

import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from fastparticles import _jit
from fastparticles.kernels import neighbors as nb
from fastparticles.kernels import pairs as kp

# Values unlike any default or unit: eps, sigma, cutoff, skin, box.
EPS, SIG, RC, SKIN = 0.7, 1.1, 2.6, 0.35
LO = np.array([-2.0, 1.0, 0.5])
HI = LO + np.array([9.0, 8.0, 7.5])


@pytest.fixture(params=["serial", "parallel"])
def force(request, monkeypatch):
    monkeypatch.setattr(_jit, "FORCE", request.param)
    return request.param


def soa(x):
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).T)


def displacements(xs, periodic):
    """l[:, i, j] = x_i - x_j, minimum image on periodic axes (NumPy)."""
    l = xs[:, :, None] - xs[:, None, :]
    L = HI - LO
    for a in range(3):
        if periodic[a]:
            l[a] -= L[a] * np.round(l[a] / L[a])
    return l


def lj_reference(xs, periodic, eps=EPS, sig=SIG, rc=RC):
    """Force as -dU/dr of the closed form: 24 eps (2 s^12/r^13 - s^6/r^7)."""
    l = displacements(xs, periodic)
    r = np.sqrt((l * l).sum(0))
    np.fill_diagonal(r, np.inf)
    inside = r < rc
    mag = np.where(inside, 24 * eps * (2 * sig**12 / r**13 - sig**6 / r**7), 0.0)
    f = (mag / r * l).sum(2)
    shift = 4 * eps * ((sig / rc) ** 12 - (sig / rc) ** 6)
    u = 4 * eps * ((sig / r) ** 12 - (sig / r) ** 6) - shift
    energy = 0.5 * np.where(inside, u, 0.0).sum()
    return f, energy


def liquid(n_side, density=0.8442, jitter=0.05, seed=0):
    """fcc lattice at a reduced density in the box [LO, LO + n_side a)."""
    a = (4 / density) ** (1 / 3)
    g = np.stack(np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    x = ((g[:, None, :] + basis[None]) * a).reshape(-1, 3)
    x += np.random.default_rng(seed).normal(scale=jitter, size=x.shape)
    return x, n_side * a


def lj(xs, nl, f=None, rc=RC, eps=EPS, sig=SIG):
    f = np.zeros_like(xs) if f is None else f
    kp.lj_forces.pick(xs.shape[1])(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, rc * rc, eps, sig, f)
    return f


@pytest.mark.parametrize("periodic", [(False, False, False), (True, True, False)])
def test_lj_matches_brute_force(force, periodic):
    rng = np.random.default_rng(2)
    # random, with a minimum spacing so no pair is absurdly close
    x = LO + rng.random((600, 3)) * (HI - LO)
    keep = [0]
    for i in range(1, 600):
        if np.min(np.linalg.norm(x[keep] - x[i], axis=1)) > 0.85:
            keep.append(i)
    xs = soa(x[keep])
    nl = nb.build(xs, RC, SKIN, lo=LO, hi=HI, periodic=periodic)
    f = lj(xs, nl)
    fref, uref = lj_reference(xs, periodic)
    np.testing.assert_allclose(f, fref, rtol=1e-10, atol=1e-10 * np.abs(fref).max())
    e = np.empty(xs.shape[1])
    shift = kp.lj_shift(EPS, SIG, RC)
    u = kp.lj_energy.pick(xs.shape[1])(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC, EPS, SIG,
                                       shift, e)
    np.testing.assert_allclose(u, uref, rtol=1e-12)
    assert u == sum(e.tolist())  # the kernel's serial sum, in index order
    # Newton's third law: pair terms cancel to round-off
    assert np.all(np.abs(f.sum(1)) < 1e-12 * np.abs(f).sum(1))


def test_lj_pair_closed_form_and_cutoff_edge():
    # one pair: F = 24 eps (2 s^12/r^13 - s^6/r^7) along l; zero at r >= rc
    r = 1.3
    for d, expect in ((r, True), (RC, False), (np.nextafter(RC, 0), True)):
        xs = soa([[0.0, 0, 0], [d, 0, 0]])
        nl = nb.build(xs, RC, SKIN)
        assert nl.ptr[-1] == 2
        f = lj(xs, nl)
        mag = 24 * EPS * (2 * SIG**12 / d**13 - SIG**6 / d**7)
        if expect:
            np.testing.assert_allclose(f[0, 0], -mag, rtol=1e-13)
            assert f[0, 1] == -f[0, 0]
        else:  # rc^2 computed as RC*RC, r2 = RC*RC too: out (strict <)
            assert f.tolist() == np.zeros((3, 2)).tolist()
    xs = soa([[0.0, 0, 0], [r, 0, 0]])
    nl = nb.build(xs, RC, SKIN)
    e = np.empty(2)
    u = kp.lj_energy(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC, EPS, SIG, 0.0, e)
    np.testing.assert_allclose(u, 4 * EPS * ((SIG / r) ** 12 - (SIG / r) ** 6), rtol=1e-14)
    assert e[1] == 0.0  # counted once, by the lower index


def test_forces_add_into_the_accumulator(force):
    x, side = liquid(4)
    xs = soa(x + LO)
    lo, hi = LO, LO + side
    nl = nb.build(xs, RC, SKIN, lo=lo, hi=hi, periodic=(True, True, True))
    f0 = np.random.default_rng(1).normal(size=xs.shape)
    f = lj(xs, nl, f=f0.copy())
    np.testing.assert_allclose(f, f0 + lj(xs, nl), rtol=1e-12, atol=1e-12)


def test_bits_independent_of_skin_and_cell_size(force):
    x, side = liquid(5, seed=3)
    xs = soa(x + LO)
    box = dict(lo=LO, hi=LO + side, periodic=(True, True, True))
    a = nb.build(xs, RC, SKIN, **box)
    b = nb.build(xs, RC, 0.0, **box)                     # another list, same pairs < rc
    c = nb.build(xs, RC, SKIN, max_cells=5, **box)       # bigger cells, the same list
    assert a.nbr.shape != b.nbr.shape
    fa, fb, fc = lj(xs, a), lj(xs, b), lj(xs, c)
    assert np.array_equal(fa, fb) and np.array_equal(fa, fc)


def test_serial_and_parallel_bits(monkeypatch):
    x, side = liquid(6, seed=4)
    xs = soa(x)
    rad = np.random.default_rng(0).uniform(0.5, 0.62, xs.shape[1])
    vs = np.random.default_rng(1).normal(size=xs.shape)
    box = dict(lo=np.zeros(3), hi=np.full(3, side), periodic=(True, True, True))
    out = {}
    for v in ("serial", "parallel"):
        monkeypatch.setattr(_jit, "FORCE", v)
        nl = nb.build(xs, RC, SKIN, **box)
        f = lj(xs, nl)
        kp.contact_forces.pick(1)(xs, vs, rad, nl.ptr, nl.nbr, nl.L, nl.inv_L,
                                  50.0, 0.8, 0.6, 0.3, f)
        e = np.empty(xs.shape[1])
        u = kp.lj_energy.pick(1)(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC, EPS, SIG,
                                 0.1, e)
        out[v] = (f, u)
    assert np.array_equal(out["serial"][0], out["parallel"][0])
    assert out["serial"][1] == out["parallel"][1]


def contact_reference(xs, vs, rad, kn, gn, gt, mu, periodic):
    n = xs.shape[1]
    l = displacements(xs, periodic)
    f = np.zeros((3, n))
    energy = 0.0
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            r = np.linalg.norm(l[:, i, j])
            d = rad[i] + rad[j] - r
            if d <= 0:
                continue
            nrm = l[:, i, j] / r
            dv = vs[:, i] - vs[:, j]
            vn = dv @ nrm
            fn = kn * d - gn * vn
            ft = -gt * (dv - vn * nrm)
            if np.linalg.norm(ft) > mu * abs(fn):
                ft *= mu * abs(fn) / np.linalg.norm(ft)
            f[:, i] += fn * nrm + ft
            energy += 0.25 * kn * d * d  # each pair seen twice here
    return f, energy


@pytest.mark.parametrize("periodic", [(False, False, False), (True, False, True)])
def test_contact_matches_brute_force(force, periodic):
    rng = np.random.default_rng(6)
    n = 300
    xs = soa(LO + rng.random((n, 3)) * (HI - LO))
    rad = rng.uniform(0.3, 0.55, n)
    vs = rng.normal(scale=2.0, size=(3, n))
    kn, gn, gt, mu = 120.0, 1.7, 0.9, 0.25  # mu small: many contacts slide
    nl = nb.build(xs, 2 * rad.max(), 0.05, lo=LO, hi=HI, periodic=periodic)
    f = np.zeros_like(xs)
    kp.contact_forces.pick(n)(xs, vs, rad, nl.ptr, nl.nbr, nl.L, nl.inv_L, kn, gn, gt, mu, f)
    fref, uref = contact_reference(xs, vs, rad, kn, gn, gt, mu, periodic)
    assert np.abs(fref).max() > 0
    np.testing.assert_allclose(f, fref, rtol=1e-11, atol=1e-11 * np.abs(fref).max())
    e = np.empty(n)
    u = kp.contact_energy.pick(n)(xs, rad, nl.ptr, nl.nbr, nl.L, nl.inv_L, kn, e)
    np.testing.assert_allclose(u, uref, rtol=1e-12)
    assert np.all(np.abs(f.sum(1)) < 1e-12 * np.abs(f).sum(1))


def test_contact_sticking_and_sliding_pair():
    # two spheres overlapping by d, sliding past each other along y
    R1, R2, d = 0.5, 0.7, 0.04
    r = R1 + R2 - d
    xs = soa([[0.0, 0, 0], [r, 0, 0]])
    rad = np.array([R1, R2])
    nl = nb.build(xs, 2 * R2, 0.0)
    kn, gn, gt = 300.0, 2.0, 1.5
    for vy, mu in ((0.01, 10.0), (5.0, 0.2)):  # sticking: viscous; sliding: Coulomb
        vs = soa([[0.3, vy, 0], [0.0, 0, 0]])
        f = np.zeros((3, 2))
        kp.contact_forces(xs, vs, rad, nl.ptr, nl.nbr, nl.L, nl.inv_L, kn, gn, gt, mu, f)
        fn = kn * d - gn * (-0.3)  # n = -x for particle 0; vn = v . n = -0.3
        ft = min(gt * vy, mu * abs(fn))
        np.testing.assert_allclose(f[:, 0], [-fn, -ft, 0.0], rtol=1e-13)
        np.testing.assert_array_equal(f[:, 1], -f[:, 0])
    e = np.empty(2)
    u = kp.contact_energy(xs, rad, nl.ptr, nl.nbr, nl.L, nl.inv_L, kn, e)
    np.testing.assert_allclose(u, 0.5 * kn * d * d, rtol=1e-10)


@numba.njit
def _lj_user(l, dv, r):
    s6 = (SIG / r) ** 6
    c = 24 * EPS * s6 * (2 * s6 - 1) / (r * r)
    return c * l[0], c * l[1], c * l[2]


@numba.njit
def _damper(l, dv, r):
    # a radial dashpot: odd in (l, dv)
    c = -0.4 * (dv[0] * l[0] + dv[1] * l[1] + dv[2] * l[2]) / (r * r)
    return c * l[0], c * l[1], c * l[2]


def test_generic_pair_kernel(force):
    x, side = liquid(4, seed=8)
    xs = soa(x)
    vs = np.random.default_rng(2).normal(size=xs.shape)
    nl = nb.build(xs, RC, SKIN, lo=np.zeros(3), hi=np.full(3, side),
                  periodic=(True, True, True))
    f = np.zeros_like(xs)
    kp.pair_forces.pick(xs.shape[1])(xs, vs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC,
                                     _lj_user, f)
    np.testing.assert_allclose(f, lj(xs, nl), rtol=1e-11, atol=1e-11)
    g = np.zeros_like(xs)
    kp.pair_forces.pick(xs.shape[1])(xs, vs, nl.ptr, nl.nbr, nl.L, nl.inv_L, RC * RC,
                                     _damper, g)
    l = displacements(xs, (False,) * 3)  # unused axes: recompute with the box
    L = side
    l -= L * np.round(l / L)
    r2 = (l * l).sum(0)
    np.fill_diagonal(r2, np.inf)
    dv = vs[:, :, None] - vs[:, None, :]
    c = np.where(r2 < RC * RC, -0.4 * (dv * l).sum(0) / r2, 0.0)
    np.testing.assert_allclose(g, (c * l).sum(2), rtol=1e-10, atol=1e-12)
    assert np.all(np.abs(g.sum(1)) < 1e-12 * np.abs(g).sum(1))


SCRIPT = r"""
import hashlib, sys
import numpy as np, numba
from fastparticles import _jit
_jit.FORCE = "parallel"
assert numba.get_num_threads() == int(sys.argv[1])
from fastparticles.kernels import neighbors as nb, pairs as kp
rng = np.random.default_rng(0)
side = 9.0
xs = np.ascontiguousarray((rng.random((3000, 3)) * side).T)
vs = np.ascontiguousarray(rng.normal(size=(3, 3000)))
rad = rng.uniform(0.2, 0.3, 3000)
nl = nb.build(xs, 1.3, 0.2, lo=np.zeros(3), hi=np.full(3, side), periodic=(True, True, False))
f = np.zeros_like(xs)
kp.lj_forces.pick(1)(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, 1.69, 0.9, 0.8, f)
kp.contact_forces.pick(1)(xs, vs, rad, nl.ptr, nl.nbr, nl.L, nl.inv_L, 40.0, 0.7, 0.5, 0.4, f)
e = np.empty(3000)
u = kp.lj_energy.pick(1)(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, 1.69, 0.9, 0.8, 0.01, e)
h = hashlib.sha256()
for a in (nl.ptr, nl.nbr, nl.order, f, np.array([u])):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs 2 CPUs for 2 threads")
def test_one_and_two_threads_same_bits():
    out = []
    for threads in (1, 2):
        env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
        res = subprocess.run([sys.executable, "-c", SCRIPT, str(threads)], env=env,
                             capture_output=True, text=True, timeout=900)
        assert res.returncode == 0, res.stderr
        out.append(res.stdout.split())
    assert len(out[0]) == 1 and out[0] == out[1]


def test_float32_positions_follow_float64():
    x, side = liquid(4, seed=5)
    box = dict(lo=np.zeros(3), hi=np.full(3, side), periodic=(True, True, True))
    out = []
    for dt in (np.float64, np.float32):
        xs = np.ascontiguousarray(x.T.astype(dt))
        nl = nb.build(xs, RC, SKIN, **box)
        assert nl.L.dtype == dt
        f = np.zeros_like(xs)
        kp.lj_forces(xs, nl.ptr, nl.nbr, nl.L, nl.inv_L, dt(RC) * dt(RC), EPS, SIG, f)
        out.append(f.astype(np.float64))
    scale = np.abs(out[0]).max()
    np.testing.assert_allclose(out[1], out[0], atol=1e-4 * scale)
