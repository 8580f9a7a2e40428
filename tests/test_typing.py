"""The public API carries type hints, and the package says so (PEP 561).

A regression here (an annotation dropped, ``py.typed`` not shipped) leaves
editors and type checkers seeing nothing of the API.
"""

import inspect
import pathlib
import textwrap

import pytest

import fastparticles as fp

EMPTY = inspect.Signature.empty


def test_py_typed_is_in_the_package():
    pkg = pathlib.Path(fp.__file__).parent
    assert (pkg / "py.typed").is_file()


def test_py_typed_is_package_data():
    # setuptools only puts non-Python files into the wheel when told to.
    tomllib = pytest.importorskip("tomllib")
    root = pathlib.Path(__file__).resolve().parents[1]
    conf = tomllib.loads((root / "pyproject.toml").read_text())
    assert "py.typed" in conf["tool"]["setuptools"]["package-data"]["fastparticles"]


@pytest.mark.parametrize("fn, params", [
    (fp.Scene.__init__, ["dtype"]),
    (fp.Scene.step, ["dt", "n", "method", "rtol", "atol", "check_every", "max_steps"]),
    (fp.Scene.run, ["t_end", "dt", "method", "record_every", "record_v"]),
    (fp.Scene.add_particles, ["x", "v", "mass"]),
    (fp.Scene.add, ["item"]),
    (fp.Scene.remove, ["item"]),
    (fp.Scene.pin, ["indices"]),
    (fp.Scene.stable_dt, ["method"]),
    (fp.Scene.save, ["path"]),
    (fp.Scene.load, ["path", "fields"]),
    (fp.Gravity.__init__, ["g"]),
    (fp.Drag.__init__, ["k"]),
    (fp.Springs.__init__, ["pairs", "ks", "kd", "rest"]),
    (fp.ForceField.__init__, ["fn"]),
    (fp.Plane.__init__, ["point", "normal", "restitution", "friction"]),
    (fp.Tracers.__init__, ["x0", "field", "dtype", "t0"]),
    (fp.Tracers.step, ["dt", "n", "method"]),
    (fp.Tracers.run, ["t_end", "dt", "method", "record_every"]),
    (fp.Trajectory.save, ["path", "format", "springs", "meta", "force", "mass", "radius"]),
    (fp.Trajectory.with_energies, ["scene"]),
    (fp.load_trajectory, ["path"]),
    (fp.trajectory_energies, ["scene", "traj"]),
    (fp.load_scene, ["path", "overrides"]),
    (fp.set_threads, ["n"]),
    (fp.builders.box, ["count", "low", "high", "seed"]),
    (fp.builders.grid, ["shape", "spacing", "origin"]),
    (fp.builders.cloth, ["shape", "spacing", "origin"]),
    (fp.InstabilityError.__init__, ["message", "step", "good_step", "t", "particle",
                                    "stable_dt"]),
    (fp.methods.get, ["method"]),
])
def test_parameters_are_annotated(fn, params):
    sig = inspect.signature(fn)
    missing = [p for p in params if sig.parameters[p].annotation is EMPTY]
    assert not missing, f"{fn.__qualname__}: no annotation on {missing}"
    assert sig.return_annotation is not EMPTY, f"{fn.__qualname__}: no return annotation"


@pytest.mark.parametrize("fn", [
    fp.Scene.energy, fp.Scene.plan, fp.Scene.__len__, fp.Gravity.replace,
    fp.LoadedScene.run, fp.get_threads, fp.methods.names,
])
def test_return_annotated(fn):
    assert inspect.signature(fn).return_annotation is not EMPTY, fn.__qualname__


@pytest.mark.parametrize("prop", ["x", "v", "f", "t", "n", "dtype", "mass", "inv_mass",
                                  "pinned", "forces", "planes"])
def test_scene_properties_annotated(prop):
    fget = getattr(fp.Scene, prop).fget
    assert inspect.signature(fget).return_annotation is not EMPTY, prop


def test_step_keeps_its_signature_through_the_lock():
    # ``exclusive`` wraps the method: the signature seen is the method's own.
    sig = inspect.signature(fp.Scene.step)
    assert list(sig.parameters)[:3] == ["self", "dt", "n"]
    assert sig.parameters["dt"].annotation in (float, "float")


@pytest.mark.slow
def test_a_type_checker_sees_the_api(tmp_path):
    """A user's script is checked against the annotations: a wrong argument
    type is reported, correct use is not."""
    api = pytest.importorskip("mypy.api")
    good = tmp_path / "good.py"
    good.write_text(textwrap.dedent("""
        import numpy as np
        import fastparticles as fp

        s = fp.Scene()
        idx = s.add_particles(np.zeros((2, 3)), mass=2.5)
        g = s.add(fp.Gravity((0.0, -3.5, 0.0)))
        g2: fp.Gravity = g.replace(g=(1.0, 0.0, 0.0))
        traj: fp.Trajectory = s.run(0.25, dt=0.0125, method="rk4")
        e: fp.Energy = s.energy()
        t: float = s.step(0.0125, n=3).t
    """))
    bad = tmp_path / "bad.py"
    bad.write_text(textwrap.dedent("""
        import fastparticles as fp

        fp.Scene().step("0.01")
        n: str = fp.Scene().n
    """))
    # This checkout's package (first on mypy's path); numba as in pyproject.
    conf = tmp_path / "mypy.ini"
    conf.write_text(textwrap.dedent(f"""
        [mypy]
        mypy_path = {pathlib.Path(fp.__file__).parents[1]}
        ignore_missing_imports = True
        follow_imports = silent
        [mypy-numba,numba.*]
        follow_imports = skip
    """))
    flags = ["--no-incremental", "--config-file", str(conf)]
    out_good, _, rc_good = api.run(flags + [str(good)])
    out_bad, _, rc_bad = api.run(flags + [str(bad)])
    assert rc_good == 0, out_good
    assert rc_bad == 1, out_bad
    assert "bad.py:4" in out_bad and "bad.py:5" in out_bad, out_bad
