"""The springs' structures built in O(M) (``SpringSet``): the same arrays as
the sort-based construction, the same rest lengths and stiffness rows, and
no temporary copies of the per-spring or per-incidence arrays."""

import tracemalloc

import numpy as np
import pytest

import fastparticles as fp
from fastparticles.scene import model_of


def _scene(rng, dtype, n=300, uniform=True, springs=400):
    x = rng.normal(0.0, 0.3, (n, 3))
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, mass=rng.uniform(0.5, 2.0, n))
    for k in range(3):
        m = springs + 37 * k
        a = rng.integers(0, n, m)
        b = (a + rng.integers(1, n, m)) % n  # never a self-spring
        ks = 120.0 + 10 * k if uniform else rng.uniform(50, 300, m)
        s.add(fp.Springs(np.stack([a, b], axis=1), ks=ks, kd=0.03 + 0.01 * k))
        if k == 0:
            s.add(fp.Springs(np.zeros((0, 2), np.int64), ks=99.0))  # an empty set between
    return s


def _reference(model, dtype):
    """The structure as the sort-based construction made it."""
    pairs = np.concatenate([p for p, *_ in model.springs])
    m = pairs.shape[0]
    a, b = pairs[:, 0], pairs[:, 1]
    rest = np.concatenate([r for *_, r in model.springs]).astype(dtype)
    ends = np.concatenate([a, b])
    springs = np.concatenate([np.arange(m)] * 2)
    signs = np.concatenate([np.ones(m), -np.ones(m)]).astype(dtype)
    order = np.lexsort((springs, ends))
    ptr = np.zeros(model.n + 1, np.int64)
    np.cumsum(np.bincount(ends, minlength=model.n), out=ptr[1:])
    other = np.concatenate([b, a])[order]
    return ptr, springs[order], signs[order], other, rest[springs[order]]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("uniform", [True, False])
def test_incidence_as_the_sorted_construction(dtype, uniform):
    s = _scene(np.random.default_rng(11), dtype, uniform=uniform)
    sp = s.plan().springs
    ptr, spring, sign, other, rest_inc = _reference(model_of(s), dtype)
    assert np.array_equal(sp.ptr, ptr)
    assert np.array_equal(sp.spring, spring)
    assert sp.sign.dtype == dtype and np.array_equal(sp.sign, sign)
    assert np.array_equal(sp.other, other)
    assert np.array_equal(sp.rest_inc.view(np.uint8), rest_inc.view(np.uint8))
    # every incidence names its spring's (ks, kd) through its class
    assert np.array_equal(sp.ks_t[sp.cls], sp.ks[spring])
    assert np.array_equal(sp.kd_t[sp.cls], sp.kd[spring])


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_rest_lengths_are_the_norms(dtype):
    rng = np.random.default_rng(5)
    s = fp.Scene(dtype=dtype)
    s.add_particles(rng.normal(0.0, 2.0, (50, 3)))
    pairs = np.stack([np.arange(49), np.arange(1, 50)], axis=1)
    s.add(fp.Springs(pairs, ks=77.0))
    x64 = s.x.T.astype(np.float64)
    want = np.linalg.norm(x64[:, pairs[:, 0]] - x64[:, pairs[:, 1]], axis=0)
    got = model_of(s).springs[0][3]
    assert got.dtype == np.float64
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))


def test_stiffness_rows_as_bincount():
    s = _scene(np.random.default_rng(3), np.float64, uniform=False)
    plan = s.plan()
    st = next(f for f in plan.forces if f.name == "springs")
    w = np.asarray(plan.inv_mass, np.float64)
    got = st.stiffness(w, plan.mass)
    sp, n = st.set, s.n
    a, b = sp.a.astype(np.int64), sp.b.astype(np.int64)
    g = np.sqrt(w[a] * w[b])
    rows = np.bincount(a, sp.ks * (w[a] + g), n) + np.bincount(b, sp.ks * (w[b] + g), n)
    drows = np.bincount(a, sp.kd * (w[a] + g), n) + np.bincount(b, sp.kd * (w[b] + g), n)
    assert np.array_equal(got.rows, rows) and got.rate == drows.max()
    i = int(np.argmax(rows))
    at = np.flatnonzero((a == i) | (b == i))
    assert got.detail["particle"] == i and got.detail["spring"] == int(at[np.argmax(sp.ks[at])])


def test_building_makes_no_temporary_copies():
    """The plan's peak is its own arrays plus a little: the sort-based build
    held several (2M,) temporaries at once (about 2x its arrays)."""
    s = _scene(np.random.default_rng(9), np.float64, n=2_000, springs=30_000)
    s.plan()  # kernels compiled or loaded outside the measurement
    s.add(fp.Gravity((0.0, 0.0, -3.0)))  # contents changed: the plan is rebuilt
    tracemalloc.start()
    try:
        plan = s.plan()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    sp = plan.springs
    kept = sum(v.nbytes for v in vars(sp).values() if isinstance(v, np.ndarray))
    assert peak <= 1.15 * kept + (1 << 16)


def test_first_particles_masses_not_copied():
    s = fp.Scene()
    s.add_particles(np.zeros((4, 3)), mass=[1.0, 2.0, 3.0, 4.0])
    m1 = model_of(s).mass
    s.add_particles(np.ones((2, 3)), mass=0.5)
    assert np.array_equal(model_of(s).mass, [1.0, 2.0, 3.0, 4.0, 0.5, 0.5])
    assert np.array_equal(model_of(s).inv_mass, [1.0, 0.5, 1 / 3.0, 0.25, 2.0, 2.0])
    assert m1.shape == (4,)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_staged_range_gives_the_one_pass_bits(dtype):
    """Between ``plan.STAGED_SPRINGS`` the plan runs the staged derivative;
    the one-pass kernel on the same arrays gives the very same bits."""
    from fastparticles import plan as fplan
    from fastparticles.kernels import forces as kf
    from fastparticles.scene import state_of

    x, structural, shear, corners = fp.builders.cloth((41, 37), spacing=0.02,
                                                      origin=(0.0, 0.0, 0.3))
    assert fplan.STAGED_SPRINGS[0] <= x.shape[0] < fplan.STAGED_SPRINGS[1]
    rng = np.random.default_rng(2)
    s = fp.Scene(dtype=dtype)
    s.add_particles(x + rng.normal(scale=0.003, size=x.shape),
                    v=rng.normal(scale=0.2, size=x.shape), mass=0.015)
    s.add(fp.Springs(structural, ks=180.0, kd=0.04))
    s.add(fp.Springs(shear, ks=45.0, kd=0.015))
    s.pin(corners[:2])
    s.add(fp.Gravity((0.1, 0.0, -9.7)))
    s.add(fp.Drag(k=0.0009))
    plan, st = s.plan(), state_of(s)
    f1, a1 = np.zeros_like(st.xs), np.zeros_like(st.xs)
    ran, stages = [], plan.derivative_stages
    plan.derivative_stages = lambda *args: (ran.append(1), stages(*args))
    plan.derivative(st.xs, st.vs, 0.0, f1, a1)
    assert ran  # the staged path ran
    sp = plan.springs
    u = np.uint64 if dtype == np.float64 else np.uint32
    for kernel in (kf.derivative_springs.serial, kf.derivative_springs.parallel):
        f2, a2 = np.full_like(st.xs, np.nan), np.full_like(st.xs, np.nan)
        kernel(st.xs, st.vs, plan.mass, plan.inv_mass, plan.grav_drag_record,
               (sp.ptr, sp.other, sp.rest_inc, sp.cls, sp.ks_t, sp.kd_t), f2, a2)
        assert np.array_equal(f1.view(u), f2.view(u)) and np.array_equal(a1.view(u), a2.view(u))
