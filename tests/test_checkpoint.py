"""Checkpoints: exact round trip, bit-for-bit resume for every method,
atomic writes, clear errors for truncated or foreign files."""

import os
from pathlib import Path

import numba
import numpy as np
import pytest

import fastparticles as fp


@numba.njit
def breeze(x, v, t):
    return (0.2 * np.cos(3.0 * t), 0.05 * x[2], 0.0)


def rich_scene(dtype=np.float64):
    rng = np.random.default_rng(7)
    s = fp.Scene(dtype=dtype)
    x, structural, shear, corners = fp.builders.cloth((5, 4), spacing=0.1, origin=(0, 0, 0.5))
    s.add_particles(x, v=rng.normal(scale=0.1, size=x.shape), mass=rng.uniform(0.5, 1.5, len(x)))
    s.add_particles(rng.uniform(0, 0.5, (30, 3)) + [0, 0, 0.6], v=rng.normal(size=(30, 3)))
    s.add(fp.Springs(structural, ks=80.0, kd=0.2))
    s.add(fp.Springs(shear, ks=rng.uniform(10, 30, len(shear)), kd=0.05, rest=0.13))
    s.add(fp.Gravity())
    s.add(fp.Gravity((0.1, 0, 0)))
    s.add(fp.Drag(0.05))
    s.add(fp.ForceField(breeze))
    s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0.2, 1), restitution=0.6, friction=0.3))
    s.add(fp.Plane(point=(2, 0, 0), normal=(-1, 0, 0), restitution=1.0))
    s.pin(corners[:1])
    return s


def free_scene():
    s = fp.Scene()
    rng = np.random.default_rng(3)
    s.add_particles(rng.uniform(0, 1, (50, 3)), v=rng.normal(size=(50, 3)))
    s.add(fp.Gravity())
    s.add(fp.Drag(0.1))
    s.add(fp.Plane(restitution=0.7, friction=0.2))
    return s


def run_kwargs(method):
    return {"rtol": 1e-6, "atol": 1e-9} if fp.methods.get(method).adaptive else {"dt": 2e-3}


@pytest.mark.parametrize("make", [rich_scene, free_scene], ids=["coupled", "independent"])
@pytest.mark.parametrize("method", fp.methods())
def test_resume_is_bit_exact(method, make, tmp_path):
    a = make()
    a.run(0.1, method=method, **run_kwargs(method))
    path = a.save(tmp_path / "ck.npz")
    a.run(0.2, method=method, **run_kwargs(method))
    b = fp.Scene.load(path, fields=[breeze])
    b.run(0.2, method=method, **run_kwargs(method))
    assert a.t == b.t
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.v, b.v)
    assert a.x.tobytes() == b.x.tobytes() and a.v.tobytes() == b.v.tobytes()


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_round_trip_keeps_everything(dtype, tmp_path):
    a = rich_scene(dtype)
    a.step(1e-3, n=5, method="symplectic_euler")
    b = fp.Scene.load(a.save(tmp_path / "s.npz"), fields={0: breeze})
    assert b.dtype == a.dtype and b.t == a.t and b.n == a.n
    for name in ("x", "v", "mass", "inv_mass", "pinned"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    assert str(a.plan("euler")) == str(b.plan("euler"))
    assert a.energy() == b.energy()
    assert a.f.tobytes() == b.f.tobytes()


def test_atomic_write_leaves_old_file_on_failure(tmp_path, monkeypatch):
    a = free_scene()
    path = tmp_path / "ck.npz"
    a.save(path)
    good = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    a.step(1e-3, n=3, method="euler")
    with pytest.raises(OSError, match="disk full"):
        a.save(path)
    assert path.read_bytes() == good
    assert os.listdir(tmp_path) == ["ck.npz"]  # no temporary left behind


def test_truncated_and_foreign_files(tmp_path):
    a = free_scene()
    path = a.save(tmp_path / "ck.npz")
    data = Path(path).read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated"):
        fp.Scene.load(cut)
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    with pytest.raises(ValueError, match="checkpoint"):
        fp.Scene.load(text)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="not a fastparticles checkpoint"):
        fp.Scene.load(other)


def test_field_from_main_needs_to_be_passed(tmp_path):
    ns = {}
    exec("import numba\n@numba.njit\ndef f(x, v, t):\n    return (0.0, 0.0, 1.0)\n", ns)
    ns["f"].__module__ = "__main__"
    s = fp.Scene()
    s.add_particles([[0, 0, 0]])
    s.add(fp.ForceField(ns["f"]))
    path = s.save(tmp_path / "f.npz")
    with pytest.raises(ValueError, match="fields="):
        fp.Scene.load(path)
    b = fp.Scene.load(path, fields={0: ns["f"]})
    b.step(0.1, method="euler")
    assert b.v[0, 2] == pytest.approx(0.1)
