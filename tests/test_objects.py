"""Force and plane objects are immutable once made; Scene.remove, Scene.forces
and Scene.planes.

Every parameter value below differs from the constructors' defaults, so an
assignment or a removal that were silently ignored would show.
"""

import copy
import pickle

import numba
import numpy as np
import pytest

import fastparticles as fp

DT = 1e-3
METHOD = "symplectic_euler"


@numba.njit
def swirl(x, v, t):
    return (-0.3 * x[1], 0.3 * x[0], 0.05)


X0 = [[0.0, 0.0, 0.4], [0.3, 0.0, 0.5], [0.3, 0.3, 0.6], [0.0, 0.3, 0.7]]
V0 = [[0.1, 0.0, -0.5], [0.0, 0.2, -0.3], [-0.1, 0.0, -0.4], [0.0, -0.2, -0.2]]


def parts():
    """One of each object, parameters all different from the defaults."""
    return {
        "gravity": fp.Gravity((0.5, -0.25, -3.0)),
        "drag": fp.Drag(0.37),
        "springs": fp.Springs([[0, 1], [1, 2], [2, 3]], ks=[40.0, 55.0, 70.0], kd=0.21,
                              rest=[0.25, 0.35, 0.3]),
        "field": fp.ForceField(swirl),
        "plane": fp.Plane(point=(0.0, 0.0, 0.05), normal=(0.1, 0.0, 2.0), restitution=0.7,
                          friction=0.3),
    }


def scene(items, dtype=np.float64):
    s = fp.Scene(dtype=dtype)
    s.add_particles(X0, v=V0, mass=[1.5, 2.0, 2.5, 3.0])
    for it in items:
        s.add(it)
    return s


def bits(s, n=60):
    s.step(DT, n=n, method=METHOD)
    return s.x.copy(), s.v.copy(), s.t


def assert_same(a, b):
    for p, q in zip(a, b):
        np.testing.assert_array_equal(p, q)


# -- immutability -------------------------------------------------------------

ASSIGN = [
    ("gravity", "g", (0.0, 0.0, -1.0)),
    ("gravity", "g", "banana"),
    ("drag", "k", 5.0),
    ("springs", "pairs", [[0, 2]]),
    ("springs", "ks", 9.0),
    ("springs", "kd", 3.0),
    ("springs", "rest", None),
    ("field", "fn", None),
    ("plane", "point", (0.0, 0.0, 1.0)),
    ("plane", "normal", (1.0, 0.0, 0.0)),
    ("plane", "restitution", 0.1),
    ("plane", "friction", 0.9),
]


@pytest.mark.parametrize("kind, name, value", ASSIGN,
                         ids=[f"{k}.{n}-{i}" for i, (k, n, _) in enumerate(ASSIGN)])
def test_assignment_raises_and_changes_nothing(kind, name, value):
    ref = parts()
    got = parts()
    s = scene(got.values())
    s.step(DT, n=5, method=METHOD)
    obj = got[kind]
    before = getattr(obj, name)
    cls = type(obj).__name__
    with pytest.raises(AttributeError) as info:
        setattr(obj, name, value)
    msg = str(info.value)
    for word in (f"{cls}.{name}", "immutable", "scene.remove", "replace"):
        assert word in msg, (word, msg)
    with pytest.raises(AttributeError, match="immutable"):
        delattr(obj, name)
    assert getattr(obj, name) is before
    # The scene runs exactly as one that was never touched.
    r = scene(ref.values())
    r.step(DT, n=5, method=METHOD)
    assert_same(bits(s), bits(r))


def test_new_attributes_refused():
    for obj in parts().values():
        with pytest.raises(AttributeError, match="immutable"):
            obj.anything = 1
        assert not hasattr(obj, "__dict__")


ARRAYS = [("gravity", "g"), ("springs", "pairs"), ("springs", "ks"), ("springs", "kd"),
          ("springs", "rest"), ("plane", "point"), ("plane", "normal")]


@pytest.mark.parametrize("kind, name", ARRAYS, ids=[f"{k}.{n}" for k, n in ARRAYS])
def test_arrays_read_only_for_good(kind, name):
    arr = getattr(parts()[kind], name)
    with pytest.raises(ValueError, match="read-only"):
        arr[0] = arr[0] * 2 + 1
    # On an array that owns its data this would succeed and reopen it.
    with pytest.raises(ValueError, match="WRITEABLE"):
        arr.setflags(write=True)


def test_inputs_are_copied():
    """Changing the arrays passed in, after construction, changes nothing."""
    g = np.array([0.5, -0.25, -3.0])
    pairs = np.array([[0, 1], [1, 2], [2, 3]])
    ks = np.array([40.0, 55.0, 70.0])
    kd = np.full(3, 0.21)
    rest = np.array([0.25, 0.35, 0.3])
    point = np.array([0.0, 0.0, 0.05])
    normal = np.array([0.1, 0.0, 2.0])
    objs = [fp.Gravity(g), fp.Springs(pairs, ks=ks, kd=kd, rest=rest),
            fp.Plane(point=point, normal=normal, restitution=0.7, friction=0.3)]
    for a in (g, ks, kd, rest, point, normal):
        a *= 3.0
    pairs[:] = pairs[:, ::-1] + 0  # still valid pairs, but others
    pairs[0] = [3, 0]
    p = parts()
    assert_same(bits(scene(objs)), bits(scene([p["gravity"], p["springs"], p["plane"]])))


@pytest.mark.parametrize("make, exc, words", [
    (lambda: fp.Gravity("banana"), TypeError, ["Gravity.g", "real numbers"]),
    (lambda: fp.Gravity([0, 0, "x"]), TypeError, ["Gravity.g"]),
    (lambda: fp.Drag("banana"), TypeError, ["Drag.k"]),
    (lambda: fp.Drag(None), TypeError, ["Drag.k"]),
    (lambda: fp.Springs([[0, 1]], ks="stiff"), TypeError, ["Springs.ks"]),
    (lambda: fp.Springs([[0, 1]], kd=[0.1, 0.2]), ValueError, ["Springs.kd", "(1,)"]),
    (lambda: fp.Springs([[0, 1]], rest="long"), TypeError, ["Springs.rest"]),
    (lambda: fp.Springs("pairs"), TypeError, ["Springs.pairs"]),
    (lambda: fp.ForceField("fn"), TypeError, ["ForceField.fn", "njit"]),
    (lambda: fp.Plane(point="origin"), TypeError, ["Plane.point"]),
    (lambda: fp.Plane(normal=(0, 1)), ValueError, ["Plane.normal", "(3,)"]),
    (lambda: fp.Plane(restitution="bouncy"), TypeError, ["Plane.restitution"]),
    (lambda: fp.Plane(friction=True), TypeError, ["Plane.friction"]),
], ids=["g-str", "g-mixed", "k-str", "k-none", "ks-str", "kd-len", "rest-str", "pairs-str",
        "fn-str", "point-str", "normal-shape", "kr-str", "mu-bool"])
def test_bad_values_at_construction(make, exc, words):
    with pytest.raises(exc) as info:
        make()
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_replace():
    p = parts()
    g2 = p["gravity"].replace(g=(0.0, 1.5, 0.0))
    assert g2 is not p["gravity"] and type(g2) is fp.Gravity
    np.testing.assert_array_equal(g2.g, [0.0, 1.5, 0.0])
    np.testing.assert_array_equal(p["gravity"].g, [0.5, -0.25, -3.0])  # unchanged
    assert p["drag"].replace(k=0.9).k == 0.9
    sp = p["springs"].replace(kd=[0.4, 0.5, 0.6])
    np.testing.assert_array_equal(sp.kd, [0.4, 0.5, 0.6])
    np.testing.assert_array_equal(sp.ks, p["springs"].ks)
    np.testing.assert_array_equal(sp.rest, p["springs"].rest)
    assert p["field"].replace().fn is swirl
    pl = p["plane"].replace(friction=0.8)
    assert (pl.restitution, pl.friction) == (0.7, 0.8)
    # The normal is normalised again from the one passed: the same bits.
    assert pl.normal.tobytes() == p["plane"].normal.tobytes()
    with pytest.raises(ValueError, match="Drag.k"):
        p["drag"].replace(k=-1.0)
    with pytest.raises(ValueError, match="Plane.restitution"):
        p["plane"].replace(restitution=2.0)
    with pytest.raises(TypeError, match="unknown parameter 'mu'"):
        p["plane"].replace(mu=0.1)


def test_pickle_and_copy_stay_immutable():
    for obj in parts().values():
        for twin in (pickle.loads(pickle.dumps(obj)), copy.deepcopy(obj), copy.copy(obj)):
            assert type(twin) is type(obj)
            with pytest.raises(AttributeError, match="immutable"):
                setattr(twin, type(obj)._FIELDS[-1], None)
            for name in type(obj)._FIELDS:
                a, b = getattr(obj, name), getattr(twin, name)
                if isinstance(a, np.ndarray):
                    assert a.tobytes() == b.tobytes() and not b.flags.writeable
                else:
                    assert a == b or a is b


# -- forces / planes ------------------------------------------------------------

def test_forces_and_planes_in_add_order():
    p = parts()
    plane2 = fp.Plane(point=(0.0, 0.0, -0.2), normal=(0.0, 0.3, 1.0), restitution=0.2)
    drag2 = fp.Drag(0.11)
    order = [p["springs"], p["plane"], drag2, p["gravity"], plane2, p["field"], p["drag"]]
    s = scene(order)
    assert isinstance(s.forces, tuple) and isinstance(s.planes, tuple)
    assert [id(o) for o in s.forces] == [id(o) for o in
                                          (p["springs"], drag2, p["gravity"], p["field"], p["drag"])]
    assert [id(o) for o in s.planes] == [id(p["plane"]), id(plane2)]
    with pytest.raises(AttributeError):
        s.forces = ()
    with pytest.raises(AttributeError):
        s.planes = ()
    assert "5 forces, 2 planes" in repr(s)
    assert fp.Scene().forces == () and fp.Scene().planes == ()


def test_add_twice_refused_and_changes_nothing():
    p = parts()
    s = scene(p.values())
    for obj in p.values():
        with pytest.raises(ValueError, match="already in the scene"):
            s.add(obj)
    assert len(s.forces) == 4 and len(s.planes) == 1
    assert_same(bits(s), bits(scene(parts().values())))
    # A copy is another object: it adds (two drags of 0.37 = one of 0.74).
    s2 = scene([p["drag"], p["drag"].replace()])
    assert_same(bits(s2), bits(scene([fp.Drag(0.74)])))


def test_one_object_in_two_scenes():
    p = parts()
    a, b = scene(p.values()), scene(p.values())
    a.remove(p["drag"])
    assert b.forces[1] is p["drag"]
    assert_same(bits(b), bits(scene(parts().values())))


# -- remove ---------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["gravity", "drag", "springs", "field", "plane"])
def test_remove_equals_never_added(kind):
    p = parts()
    s = scene(p.values())
    assert s.remove(p[kind]) is p[kind]
    assert all(o is not p[kind] for o in s.forces + s.planes)
    q = parts()
    del q[kind]
    assert_same(bits(s), bits(scene(q.values())))


@pytest.mark.parametrize("kind", ["gravity", "drag", "springs", "field", "plane"])
def test_remove_then_add_back(kind):
    p = parts()
    s = scene(p.values())
    s.step(DT, n=7, method=METHOD)
    s.add(s.remove(p[kind]))
    assert s.forces[-1] is p[kind] or s.planes[-1] is p[kind]
    q = parts()
    back = q.pop(kind)
    r = scene(list(q.values()) + [back])  # fresh, in the order that results
    r.step(DT, n=7, method=METHOD)
    assert_same(bits(s), bits(r))


def test_remove_one_of_several_of_a_kind():
    s1 = fp.Springs([[0, 1]], ks=30.0, kd=0.2, rest=0.2)
    s2 = fp.Springs([[1, 2], [2, 3]], ks=[45.0, 60.0], kd=0.3, rest=0.3)
    s3 = fp.Springs([[0, 3]], ks=25.0, kd=0.1, rest=0.45)
    g1, g2 = fp.Gravity((0.0, 0.0, -2.0)), fp.Gravity((0.4, 0.0, 0.0))
    s = scene([s1, g1, s2, g2, s3])
    s.remove(s2)
    s.remove(g1)
    assert [id(o) for o in s.forces] == [id(s1), id(g2), id(s3)]
    assert s.plan().springs.count == 2
    assert_same(bits(s), bits(scene([s1, g2, s3])))
    s.remove(s1)
    s.remove(s3)
    assert s.plan().springs is None and "spring" not in str(s.plan()).lower()


def test_remove_gravity_free_flight():
    """Physics after removal: with gravity gone and nothing else, v is constant
    and x moves by n dt v (symplectic Euler)."""
    g = fp.Gravity((0.0, 0.0, -4.0))
    s = scene([g])
    s.remove(g)
    x0, v0 = s.x.copy(), s.v.copy()
    s.step(DT, n=50, method=METHOD)
    np.testing.assert_array_equal(s.v, v0)
    np.testing.assert_allclose(s.x, x0 + 50 * DT * v0, rtol=1e-12, atol=1e-14)


def test_remove_errors_change_nothing():
    p = parts()
    s = scene(p.values())
    s.step(DT, n=3, method=METHOD)
    x, v, t = s.x.copy(), s.v.copy(), s.t
    stranger = fp.Drag(0.37)  # equal parameters, another object
    with pytest.raises(ValueError, match=r"remove: Drag\(k=0.37\) is not in this scene"):
        s.remove(stranger)
    with pytest.raises(TypeError, match="remove: expected one of"):
        s.remove("drag")
    s.remove(p["plane"])
    with pytest.raises(ValueError, match="not in this scene"):
        s.remove(p["plane"])  # twice
    assert len(s.forces) == 4 and s.planes == ()
    np.testing.assert_array_equal(s.x, x)
    np.testing.assert_array_equal(s.v, v)
    assert s.t == t
    q = parts()
    del q["plane"]
    r = scene(q.values())
    r.step(DT, n=3, method=METHOD)
    assert_same(bits(s), bits(r))


def test_remove_rest_none_springs_rebinds_on_add():
    """rest=None takes the lengths when added: re-adding after the particles
    moved takes the new lengths, as a fresh add would."""
    sp = fp.Springs([[0, 1], [1, 2]], ks=35.0, kd=0.15)
    g = fp.Gravity((0.0, 0.0, -2.0))
    s = scene([sp, g])
    s.step(DT, n=20, method=METHOD)
    s.add(s.remove(sp))
    xs = s.x.T.astype(np.float64)  # (3, N), as the scene holds it
    now = np.linalg.norm(xs[:, [0, 1]] - xs[:, [1, 2]], axis=0)
    assert not np.allclose(now, np.linalg.norm(np.subtract(X0[:2], X0[1:3]), axis=1))
    np.testing.assert_array_equal(s.plan().springs.rest, now)


@pytest.mark.parametrize("name", ["mass", "inv_mass"])
def test_mass_views_cannot_be_reopened(name):
    # A read-only view of a writeable array can be made writeable again; the
    # scene's views must not, or mass and 1/mass could drift apart.
    s = fp.Scene()
    s.add_particles(np.zeros((3, 3)), mass=[1.5, 2.5, 3.5])
    view = getattr(s, name)
    with pytest.raises(ValueError):
        view.setflags(write=True)
    with pytest.raises(ValueError):
        view[0] = 7.0
    np.testing.assert_array_equal(s.mass, [1.5, 2.5, 3.5])
    assert getattr(fp.Scene(), name).shape == (0,)
