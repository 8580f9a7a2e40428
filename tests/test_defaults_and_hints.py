"""One default method for the API, scene files and the CLI; blow-up hints
that name the methods that would work, with their stable_dt."""

import inspect
import math
import re
import warnings

import numpy as np
import pytest

import fastparticles as fp
from fastparticles import methods, runner
from fastparticles.scenefile import load_scene
from fastparticles.scenefile.schema import RunSettings, defaults


def undamped_pair(ks=2.5e3, m=0.7):
    """Two masses on one undamped spring, stretched: omega^2 = 2 ks / m;
    forward Euler and midpoint are unstable on it at any dt."""
    s = fp.Scene()
    s.add_particles([[0.0, 0.0, 0.0], [1.3, 0.0, 0.0]], mass=m)
    s.add(fp.Springs([[0, 1]], ks=ks, kd=0.0, rest=1.0))
    return s


def down2(x):
    """``x`` rounded down to 2 significant digits, as the hint writes it."""
    scale = 10.0 ** (math.floor(math.log10(x)) - 1)
    return math.floor(x / scale * (1 + 1e-12)) * scale


def fixed_with_limit(s, but):
    return {m: s.stable_dt(m) for m in fp.methods()
            if m != but and not methods.get(m).adaptive and s.stable_dt(m) > 0}


# -- one default --------------------------------------------------------------------
def test_the_default_is_one_constant_everywhere():
    assert methods.DEFAULT == "symplectic_euler"
    for fn in (fp.Scene.step, fp.Scene.run, fp.Scene.stable_dt):
        assert inspect.signature(fn).parameters["method"].default == methods.DEFAULT
    assert RunSettings().method == methods.DEFAULT
    assert defaults("run")["method"] == methods.DEFAULT


def test_api_default_steps_as_symplectic_euler(tmp_path):
    dt = 1.7e-3
    a, b, c = undamped_pair(), undamped_pair(), undamped_pair()
    a.step(dt, n=37)
    b.step(dt, n=37, method="symplectic_euler")
    c.step(dt, n=37, method="euler")
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    assert not np.array_equal(a.x, c.x)
    ta = undamped_pair().run(0.2, dt=dt, record_every=9)
    tb = undamped_pair().run(0.2, dt=dt, record_every=9, method="symplectic_euler")
    assert np.array_equal(ta.x, tb.x)
    assert a.stable_dt() == a.stable_dt("symplectic_euler")
    assert a.stable_dt() == pytest.approx(2 * math.sqrt(0.7 / (2 * 2.5e3)), rel=1e-12)


def test_scene_file_without_a_method_runs_the_same_default(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[run]\ndt = 2e-3\nsteps = 5\n"
                 '[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 1.3\nmass = 0.7\n'
                 "[[springs]]\npairs = [[0, 1]]\nks = 2.5e3\nkd = 0.0\nrest = 1.0\n")
    scene, settings = load_scene(p)
    assert settings.method == methods.DEFAULT


# -- hints that name methods that work ------------------------------------------------
def test_euler_blow_up_names_methods_with_a_limit_and_their_dt():
    s = undamped_pair()
    assert s.stable_dt("euler") == 0.0 and s.stable_dt("midpoint") == 0.0
    with pytest.raises(fp.InstabilityError) as e:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fp.StabilityWarning)
            s.step(1e-3, n=20000, method="euler", check_every=50)
    msg = str(e.value)
    fix = msg.split("Fix: ", 1)[1]
    assert "smaller dt" not in fix  # no dt makes euler stable here
    assert 'method="midpoint"' not in fix and 'method="euler"' not in fix
    for name, sdt in fixed_with_limit(s, "euler").items():
        assert f'method="{name}"' in fix
        if not math.isinf(sdt):
            group = re.search(rf'method="{name}"[^,]*? with dt <= (\S+) s', fix)
            assert group is not None, (name, fix)
            assert float(group.group(1)) == pytest.approx(down2(sdt), rel=1e-12)
            assert float(group.group(1)) <= sdt
    assert '"implicit_euler" (no step limit' in fix


def stretch_amplitudes(dt, n):
    """Max |stretch| of the undamped pair over the first and second half
    of ``n`` symplectic Euler steps of ``dt`` (every step recorded)."""
    s = undamped_pair()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        traj = s.run(n * dt, dt=dt, method="symplectic_euler", record_every=1, check_every=0)
    stretch = np.abs(traj.x[:, 1, 0] - traj.x[:, 0, 0] - 1.0)
    return stretch[: n // 2].max(), stretch[n // 2:].max()


def test_the_named_dt_is_stable():
    # The fix's symplectic_euler dt, taken as written, keeps the undamped
    # pair bounded (the step map's eigenvalues have modulus 1 below
    # omega dt = 2): no growth from the first half of the run to the second;
    # 5 % above the estimate it grows.
    s = undamped_pair()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        with pytest.raises(fp.InstabilityError) as e:
            s.step(1e-3, n=20000, method="euler", check_every=50)
    dt = float(re.search(r'symplectic_euler"[^,]*? with dt <= (\S+) s', str(e.value)).group(1))
    first, second = stretch_amplitudes(dt, 4000)
    assert second < 1.05 * first and np.isfinite(second)
    first, second = stretch_amplitudes(1.05 * s.stable_dt("symplectic_euler"), 4000)
    assert not second < 1.05 * first


def test_warning_for_euler_names_the_same_fix():
    s = undamped_pair()
    with pytest.warns(fp.StabilityWarning) as w:
        s.step(1e-4, n=1, method="euler")
    msg = str(w[0].message)
    assert "unstable for any dt" in msg
    for name in fixed_with_limit(s, "euler"):
        assert f'method="{name}"' in msg


def test_over_the_limit_names_a_smaller_dt_and_the_others():
    s = undamped_pair()
    sdt = s.stable_dt("verlet")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        with pytest.raises(fp.InstabilityError) as e:
            s.step(3 * sdt, n=5000, method="verlet", check_every=20)
    fix = str(e.value).split("Fix: ", 1)[1]
    assert f"dt = {0.5 * sdt:.3g} s (half the estimate)" in fix
    assert 'method="verlet"' not in fix and 'method="rk4"' in fix


def test_alternatives_phrase_groups_and_orders():
    from fastparticles import stability
    got = stability.alternatives([("a", 3.14e-3), ("b", 0.0), ("c", math.inf),
                                  ("d", 3.16e-3), ("e", 4.45e-3)])
    assert got == ('use method="e" with dt <= 0.0044 s, method="a" or method="d" with '
                   'dt <= 0.0031 s (their stable_dt), or method="c" (no step limit from '
                   "springs or drag)")
    assert stability.alternatives([("b", 0.0)]) == ""


def test_cli_run_failure_names_options_that_work(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text('[run]\nmethod = "euler"\ndt = 1e-2\nsteps = 2000\nrecord_every = 500\n'
                 '[[particles]]\nkind = "grid"\nshape = [2, 1, 1]\nspacing = 1.3\nmass = 0.7\n'
                 "[[springs]]\npairs = [[0, 1]]\nks = 2.5e3\nkd = 0.0\nrest = 1.0\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        with pytest.raises(runner.RunFailed) as e:
            runner.run_file(p, tmp_path / "e.npz")
    msg = str(e.value)
    assert "--method symplectic_euler" in msg and "--method implicit_euler" in msg
    assert "--dt <= " in msg and 'method="' not in msg and "smaller --dt" not in msg
