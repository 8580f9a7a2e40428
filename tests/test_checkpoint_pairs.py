"""Checkpoints of scenes with particle interactions (issue 11): radii, the Box,
LennardJones, Contact and PairForce survive ``save``/``load`` and a resumed
run has the bits of the uninterrupted one; the new members are untrusted
input like the others.  Values differ from every default."""

import zipfile

import numba
import numpy as np
import pytest
from tiers import F32_SLOW

import fastparticles as fp
from fastparticles.checkpoint import archive


@numba.njit
def soft(l, dv, r):
    # an odd pair force: a soft repulsion with a velocity damping
    c = 2.5 * (0.9 - r) - 0.3 * (l[0] * dv[0] + l[1] * dv[1] + l[2] * dv[2]) / r
    return c * l[0] / r, c * l[1] / r, c * l[2] / r


LO, HI = np.array([-0.5, 0.25, 0.0]), np.array([3.5, 4.75, 4.0])


def pair_scene(dtype=np.float64, user=True):
    """Spheres of several radii in a box periodic on x and y, on the ground,
    with LJ (shifted, own skin), contact and (optionally) a user pair force."""
    rng = np.random.default_rng(11)
    g = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = LO + 0.2 + 0.72 * g + rng.uniform(-0.05, 0.05, g.shape)
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, v=rng.normal(0, 0.4, x.shape), mass=rng.uniform(0.7, 1.3, len(x)),
                    radius=rng.uniform(0.2, 0.33, len(x)))
    s.add(fp.Box(LO, HI, periodic=(True, True, False)))
    s.add(fp.Gravity((0.0, 0.0, -3.0)))
    s.add(fp.LennardJones(0.35, 0.55, 1.3, shift=True, skin=0.21))
    s.add(fp.Contact(900.0, 1.5, 0.4))
    if user:
        s.add(fp.PairForce(soft, 0.9, skin=0.15))
    s.add(fp.Plane((0, 0, 0), (0, 0, 1), restitution=0.4, friction=0.2))
    return s


def same_records(a, b):
    assert [type(f) for f in a.forces] == [type(f) for f in b.forces]
    for fa, fb in zip(a.forces, b.forces):
        if isinstance(fa, fp.PairForce):
            assert fa.fn is fb.fn and fa.cutoff == fb.cutoff and fa.skin == fb.skin
        else:
            assert repr(fa) == repr(fb)
            for name in fa._FIELDS:
                assert np.array_equal(getattr(fa, name), getattr(fb, name))


@pytest.mark.parametrize("dtype", [np.float64, F32_SLOW])
def test_round_trip_keeps_radius_box_and_records(tmp_path, dtype):
    s = pair_scene(dtype)
    s.step(2e-3, 7, method="verlet")
    t = fp.Scene.load(s.save(tmp_path / "c.npz"), pair_forces=[soft])
    assert t.radius.dtype == s.radius.dtype and t.radius.tobytes() == s.radius.tobytes()
    assert t.box is not None
    assert t.box.lo.tobytes() == s.box.lo.tobytes() and t.box.hi.tobytes() == s.box.hi.tobytes()
    assert t.box.periodic == (True, True, False)
    same_records(s, t)
    lj = next(f for f in t.forces if isinstance(f, fp.LennardJones))
    assert (lj.epsilon, lj.sigma, lj.cutoff, lj.shift, lj.skin) == (0.35, 0.55, 1.3, True, 0.21)
    c = next(f for f in t.forces if isinstance(f, fp.Contact))
    assert (c.stiffness, c.damping, c.friction, c.skin) == (900.0, 1.5, 0.4, None)
    assert str(t.plan()) == str(s.plan())
    assert t.energy() == s.energy()


@pytest.mark.parametrize("method", ["verlet", "symplectic_euler", "rk4"])
def test_resume_has_the_bits_of_the_uninterrupted_run(tmp_path, method):
    a = pair_scene()
    a.step(1e-3, 15, method=method)
    b = fp.Scene.load(a.save(tmp_path / "mid.npz"), pair_forces={0: soft})
    a.step(1e-3, 300, method=method)
    b.step(1e-3, 300, method=method)
    assert a.x.tobytes() == b.x.tobytes() and a.v.tobytes() == b.v.tobytes() and a.t == b.t
    # the lists were built at other times (b's at the load), and rebuilt during the run
    stage, = [st for st in a.plan().forces if st.name == "pairs"]
    assert stage.builds >= 3


def test_pair_force_not_handed_back_is_refused_with_the_fix(tmp_path):
    p = pair_scene().save(tmp_path / "c.npz")
    with pytest.raises(ValueError, match=r"'pair_forces': pair force 0 .*soft.*"
                                         r"pair_forces=\{0: fn\}"):
        fp.Scene.load(p)
    with pytest.raises(ValueError, match="pair_forces: key 3 is not the index of a pair force"):
        fp.Scene.load(p, pair_forces={3: soft})
    with pytest.raises(TypeError, match=r"pair_forces\[0\]: must be a function decorated"):
        fp.Scene.load(p, pair_forces=[len])
    ref = f"{soft.__module__}:{soft.__qualname__}"
    t = fp.Scene.load(p, pair_forces={ref: soft})
    assert any(isinstance(f, fp.PairForce) and f.fn is soft for f in t.forces)


def test_scene_without_pairs_loads_without_any(tmp_path):
    s = fp.Scene()
    s.add_particles(np.arange(6.0).reshape(2, 3), radius=[0.0, 0.125])
    t = fp.Scene.load(s.save(tmp_path / "c.npz"))
    assert t.radius.tolist() == [0.0, 0.125] and t.box is None and t.forces == ()


def members(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def write(path, data):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
        for k, v in data.items():
            with zf.open(k + ".npy", "w") as fh:
                np.lib.format.write_array(fh, np.asarray(v))


def test_version_1_file_loads_as_having_no_pairs(tmp_path):
    s = pair_scene(user=False)
    data = members(s.save(tmp_path / "c.npz"))
    for name in archive._SINCE:
        del data[name]
    data["version"] = np.array(1)
    write(tmp_path / "v1.npz", data)
    t = fp.Scene.load(tmp_path / "v1.npz")
    assert t.box is None and not np.any(t.radius)
    assert not any(isinstance(f, (fp.LennardJones, fp.Contact)) for f in t.forces)
    assert t.x.tobytes() == s.x.tobytes()


BAD = [
    ("radius", lambda d: d.update(radius=d["radius"][:-1]), "shape"),
    ("radius", lambda d: d.update(radius=d["radius"].astype(np.float32)), "dtype"),
    ("radius", lambda d: d["radius"].__setitem__(3, -0.1), ">= 0"),
    ("radius", lambda d: d["radius"].__setitem__(3, np.nan), "finite"),
    ("box_lo", lambda d: d.update(box_lo=d["box_lo"][:, :2]), "shape"),
    ("box_hi", lambda d: d.update(box_hi=d["box_hi"][:0]), "disagrees"),
    ("box_hi", lambda d: d.update(box_hi=d["box_lo"] - 1.0), "must be > lo"),
    ("box_periodic", lambda d: d.update(box_periodic=d["box_periodic"].astype(np.int8)), "dtype"),
    ("box_lo", lambda d: d.update(box_lo=np.repeat(d["box_lo"], 2, 0),
                                  box_hi=np.repeat(d["box_hi"], 2, 0),
                                  box_periodic=np.repeat(d["box_periodic"], 2, 0)), "Box already"),
    ("lj_sigma", lambda d: d["lj_sigma"].__setitem__(0, -1.0), "> 0"),
    ("lj_cutoff", lambda d: d["lj_cutoff"].__setitem__(0, 40.0), "half the periodic box"),
    ("lj_skin", lambda d: d["lj_skin"].__setitem__(0, -0.5), ">= 0"),
    ("lj_shift", lambda d: d.update(lj_shift=d["lj_shift"].astype(np.float64)), "dtype"),
    ("lj_epsilon", lambda d: d.update(lj_epsilon=np.zeros(3)), "disagrees"),
    ("contact_stiffness", lambda d: d["contact_stiffness"].__setitem__(0, 0.0), "> 0"),
    ("contact_damping", lambda d: d["contact_damping"].__setitem__(0, np.inf), "finite"),
    ("contact_friction", lambda d: d["contact_friction"].__setitem__(0, -2.0), ">= 0"),
    ("pair_cutoff", lambda d: d["pair_cutoff"].__setitem__(0, 0.0), "> 0"),
    ("pair_forces", lambda d: d.update(pair_forces=np.array([1.0])), "dtype"),
    ("pair_skin", lambda d: d.update(pair_skin=np.zeros((1, 1))), "shape"),
]


@pytest.mark.parametrize("field,corrupt,why", BAD, ids=[f"{b[0]}-{b[2]}" for b in BAD])
def test_bad_pair_members_name_the_file_and_field(tmp_path, field, corrupt, why):
    data = members(pair_scene().save(tmp_path / "c.npz"))
    corrupt(data)
    write(tmp_path / "bad.npz", data)
    with pytest.raises(ValueError) as e:
        fp.Scene.load(tmp_path / "bad.npz", pair_forces=[soft])
    msg = str(e.value)
    assert str(tmp_path / "bad.npz") in msg and f"'{field}'" in msg and why in msg, msg


def test_missing_pair_member_in_a_version_2_file(tmp_path):
    data = members(pair_scene().save(tmp_path / "c.npz"))
    del data["contact_damping"]
    write(tmp_path / "bad.npz", data)
    with pytest.raises(ValueError, match="'contact_damping' is missing"):
        fp.Scene.load(tmp_path / "bad.npz", pair_forces=[soft])


def stepped_checkpoint(tmp_path):
    s = pair_scene()
    s.step(1e-3, 5, method="verlet")
    return members(s.save(tmp_path / "c.npz"))


@pytest.mark.parametrize("corrupt,why", [
    (lambda d: d["pair_x_at_sort"].__setitem__((0, 1, 3), np.nan), "finite"),
    (lambda d: d.update(pair_x_at_sort=np.concatenate([d["pair_x_at_sort"]] * 2)), "at most 1"),
    (lambda d: d.update(pair_x_at_sort=d["pair_x_at_sort"][:, :, :-1]), "shape"),
], ids=["nan", "two-sets", "shape"])
def test_bad_cell_order_positions_name_the_file_and_field(tmp_path, corrupt, why):
    # The pair stage's last cell-order positions (version 3) are untrusted
    # input like every member.
    data = stepped_checkpoint(tmp_path)
    assert data["pair_x_at_sort"].shape[0] == 1
    corrupt(data)
    write(tmp_path / "bad.npz", data)
    with pytest.raises(ValueError) as e:
        fp.Scene.load(tmp_path / "bad.npz", pair_forces=[soft])
    msg = str(e.value)
    assert "'pair_x_at_sort'" in msg and why in msg, msg


def test_version_2_file_without_cell_order_loads_and_steps(tmp_path):
    data = stepped_checkpoint(tmp_path)
    del data["pair_x_at_sort"]
    data["version"] = np.array(2)
    write(tmp_path / "v2.npz", data)
    t = fp.Scene.load(tmp_path / "v2.npz", pair_forces=[soft])
    t.step(1e-3, 5, method="verlet")
    assert np.isfinite(t.x).all()


def test_cell_order_positions_for_a_scene_without_pair_forces_are_refused(tmp_path):
    # A file claiming the pair stage's sort positions for a scene that has no
    # pair stage is inconsistent: refused, naming the file and the field.
    s = fp.Scene()
    s.add_particles(np.random.default_rng(4).uniform(0.0, 1.0, (7, 3)))
    s.add(fp.Gravity((0.0, 0.0, -2.0)))
    data = members(s.save(tmp_path / "plain.npz"))
    assert data["pair_x_at_sort"].shape[0] == 0
    data["pair_x_at_sort"] = data["xs"][None].copy()
    path = tmp_path / "bad.npz"
    write(path, data)
    with pytest.raises(ValueError) as e:
        fp.Scene.load(path)
    msg = str(e.value)
    assert str(path) in msg and "'pair_x_at_sort'" in msg and "no pair forces" in msg, msg
