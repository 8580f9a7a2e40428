"""Python access to what the command line does: load_scene, Trajectory.save in
every output format, load_trajectory, per-frame energies."""

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import outputs, runner, scenefile

G = (0.3, -0.2, -7.5)  # not the default gravity
KS, KD, REST = 37.0, 0.0, 0.27
MASS = np.array([0.7, 1.3, 2.1, 0.9])


def make_scene(dtype=np.float64):
    s = fp.Scene(dtype=dtype)
    x = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.1], [0.6, 0.1, 0.9], [0.9, 0.0, 1.2]])
    v = np.array([[0.1, 0.0, 0.2], [0.0, -0.3, 0.0], [0.2, 0.1, -0.1], [0.0, 0.0, 0.4]])
    s.add_particles(x, v=v, mass=MASS)
    s.add(fp.Gravity(G))
    s.add(fp.Springs(np.array([[0, 1], [1, 2], [2, 3]]), ks=KS, kd=KD, rest=REST))
    return s


def recorded(dtype=np.float64, record_v=True):
    s = make_scene(dtype)
    return s, s.run(0.037, dt=0.001, method="symplectic_euler", record_every=4,
                    record_v=record_v)


FORMATS = [("npz", "r.npz"), ("hdf5", "r.h5"), ("vtk", "r.pvd")]


@pytest.mark.parametrize("fmt, name", FORMATS)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_save_and_load_round_trip_every_format(tmp_path, fmt, name, dtype):
    scene, traj = recorded(dtype)
    traj = traj.with_energies(scene)
    assert traj.steps == 37 and len(traj) == 11
    p = tmp_path / name
    assert traj.save(p) == str(p)
    got = fp.load_trajectory(p)
    assert isinstance(got, fp.Trajectory) and got.steps == 37
    # bit for bit: float64 times, positions and velocities in their dtype
    assert got.x.dtype == np.dtype(dtype) and got.v.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(got.t, traj.t)
    np.testing.assert_array_equal(got.x, traj.x)
    np.testing.assert_array_equal(got.v, traj.v)
    np.testing.assert_array_equal(got.energy, traj.energy)
    if fmt == "vtk":
        assert sorted(os.listdir(tmp_path)) == ["r", "r.pvd"]
        stamps = [d.get("timestep") for d in ET.parse(p).getroot().iter("DataSet")]
        assert stamps == [format(t, ".15g") for t in traj.t]  # readable in ParaView
    else:
        assert os.listdir(tmp_path) == [name]


@pytest.mark.parametrize("fmt, name", FORMATS)
def test_without_velocities_or_energies_nothing_is_invented(tmp_path, fmt, name):
    _, traj = recorded(record_v=False)
    traj.save(tmp_path / name, springs=[[0, 1]], meta={"note": "mine"})
    got = fp.load_trajectory(tmp_path / name)
    assert got.v is None and got.energy is None
    np.testing.assert_array_equal(got.x, traj.x)
    r = outputs.load(tmp_path / name)
    assert r.meta == {"note": "mine", "steps": 37}
    np.testing.assert_array_equal(r.springs, [[0, 1]])


def test_format_argument_overrides_the_suffix(tmp_path):
    _, traj = recorded()
    traj.save(tmp_path / "r.bin", format="hdf5")
    import h5py
    with h5py.File(tmp_path / "r.bin", "r") as f:
        np.testing.assert_array_equal(f["x"][()], traj.x)
    with pytest.raises(ValueError, match="cannot tell the format"):
        traj.save(tmp_path / "r.dat")
    with pytest.raises(ValueError, match="name its index"):
        traj.save(tmp_path / "r.vtk")


@pytest.mark.parametrize("fmt, name", FORMATS)
def test_save_refuses_an_existing_output_unless_force(tmp_path, fmt, name):
    _, traj = recorded()
    p = tmp_path / name
    traj.save(p)
    before = sorted(os.listdir(tmp_path))
    with pytest.raises(outputs.OutputRefused, match="exists; pass --force"):
        traj.save(p)
    assert sorted(os.listdir(tmp_path)) == before
    short = fp.Trajectory(t=traj.t[:3], x=traj.x[:3], v=traj.v[:3], steps=8)
    short.save(p, force=True)
    got = fp.load_trajectory(p)
    assert len(got) == 3 and got.steps == 8
    assert sorted(os.listdir(tmp_path)) == before


def test_save_checks_shapes_before_writing(tmp_path):
    _, traj = recorded()
    bad = [fp.Trajectory(t=traj.t[:2], x=traj.x, v=traj.v),
           fp.Trajectory(t=traj.t, x=traj.x, v=traj.v[:, :2]),
           fp.Trajectory(t=traj.t, x=traj.x, energy=np.zeros((len(traj), 2)))]
    for b, match in zip(bad, ["x: must have shape", "v: must have the shape", "energy: must"]):
        with pytest.raises(ValueError, match=match):
            b.save(tmp_path / "r.npz")
    assert os.listdir(tmp_path) == []


def closed_form_energy(x, v):
    kin = 0.5 * np.sum(MASS * np.sum(v * v, axis=1))
    grav = -np.sum(MASS * (x @ np.array(G)))
    springs = sum(0.5 * KS * (np.linalg.norm(x[a] - x[b]) - REST) ** 2
                  for a, b in [(0, 1), (1, 2), (2, 3)])
    return kin, grav + springs, kin + grav + springs


def test_trajectory_energies_match_the_closed_form_and_leave_the_scene_as_it_was():
    scene, traj = recorded()
    twin, _ = recorded()
    x0, v0, t0 = scene.x.copy(), scene.v.copy(), scene.t
    e = fp.trajectory_energies(scene, traj)
    assert e.shape == (len(traj), 3)
    for j in range(len(traj)):
        np.testing.assert_allclose(e[j], closed_form_energy(traj.x[j], traj.v[j]),
                                   rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(e[-1], tuple(scene.energy()))  # the last frame is now
    assert scene.t == t0
    np.testing.assert_array_equal(scene.x, x0)
    np.testing.assert_array_equal(scene.v, v0)
    # the scene goes on exactly as one whose energies were never asked for
    a = scene.run(0.05, dt=0.001, method="symplectic_euler")
    b = twin.run(0.05, dt=0.001, method="symplectic_euler")
    np.testing.assert_array_equal(a.x, b.x)


def test_trajectory_energies_needs_velocities_and_the_right_scene():
    scene, traj = recorded(record_v=False)
    with pytest.raises(ValueError, match="record_v=True"):
        fp.trajectory_energies(scene, traj)
    _, traj = recorded()
    other = fp.Scene()
    other.add_particles(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="do not fit the scene's 3 particles"):
        fp.trajectory_energies(other, traj)
    assert other.t == 0.0 and np.all(other.x == 0)


SCENE = """
[run]
method = "rk4"
dt = 0.002
steps = 23
record_every = 5
record_v = true
[gravity]
g = [0.0, 0.0, -9.5]
[[particles]]
kind = "cloth"
shape = [3, 4]
spacing = 0.1
origin = [0.0, 0.0, 0.4]
pin = "two_corners"
[[planes]]
normal = [0.0, 0.0, 1.0]
restitution = 0.3
"""


def test_load_scene_gives_what_the_command_runs(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(SCENE)
    scene, settings = fp.load_scene(path)
    assert isinstance(scene, fp.Scene) and scene.n == 12 and len(scene.pinned) == 2
    assert (settings.method, settings.dt, settings.steps, settings.record_every,
            settings.record_v) == ("rk4", 0.002, 23, 5, True)
    traj = fp.load_scene(path).run()
    assert traj.steps == 23 and len(traj) == 6
    runner.run_file(path, tmp_path / "c.npz")  # what `fastparticles run --out` writes
    cli = fp.load_trajectory(tmp_path / "c.npz")
    np.testing.assert_array_equal(traj.x, cli.x)
    np.testing.assert_array_equal(traj.v, cli.v)
    np.testing.assert_allclose(traj.t, cli.t, rtol=0, atol=1e-15)


def test_load_scene_overrides_like_the_command_options(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(SCENE)
    loaded = fp.load_scene(path, method="symplectic_euler", dt=0.004, t_end=0.06,
                           record_every=3, record_v=False)
    s = loaded.settings
    assert (s.method, s.dt, s.t_end, s.steps, s.n_steps(), s.every(), s.record_v) == \
        ("symplectic_euler", 0.004, 0.06, None, 15, 3, False)
    traj = loaded.run()
    assert traj.steps == 15 and len(traj) == 6 and traj.v is None
    with pytest.raises(TypeError, match="unknown override 'dtt'"):
        fp.load_scene(path, dtt=0.1)


def test_load_scene_reports_a_bad_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SCENE.replace("spacing", "spacng"))
    with pytest.raises(scenefile.SceneFileError, match="did you mean 'spacing'"):
        fp.load_scene(path)
