"""Cold start: a second fresh process loads every kernel from the disk cache;
and the cache key changes with every kernel source (``_jit.source_tag``), so
an edit to an inlined callee in another file is not hidden by a stale entry.

Checked through the dispatchers' cache statistics, not with a timing.
"""

import importlib
import json
import os
import pkgutil
import shutil
import subprocess
import sys

import numba
import pytest

import fastparticles
from fastparticles import _jit, kernels

SCRIPT = r"""
import io, json, contextlib, warnings
import numpy as np
import numba
import fastparticles as fp
from fastparticles import cli
from fastparticles.kernels import collisions, energy, forces, fused, guard, linalg, stepping
from fastparticles._jit import Twin

with contextlib.redirect_stdout(io.StringIO()):
    cli.main(["run", "--steps", "2", "--rain", "3000"])       # the demo: cloth + rain
for dtype in (np.float64, np.float32):                      # the time-fused path
    s = fp.Scene(dtype=dtype)
    s.add_particles(np.random.default_rng(0).random((100, 3)))
    s.add(fp.Gravity((0, 0, -9.81))); s.add(fp.Plane(point=(0, 0, 0), normal=(0, 0, 1)))
    s.step(1e-3, 5, method="euler")
    # above the drag limit the fused path runs inside the guard's kernel
    # (k dt / m = 3: it grows, but by far too little in one step to raise)
    u = fp.Scene(dtype=dtype)
    u.add_particles(np.random.default_rng(0).random((100, 3)))
    u.add(fp.Drag(k=3.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u.step(1.0, 1, method="euler")

hits, misses, used = 0, {}, []
for mod in (collisions, energy, forces, fused, guard, linalg, stepping):
    for name, obj in vars(mod).items():
        ds = obj.dispatchers if isinstance(obj, Twin) else (
            (obj,) if isinstance(obj, numba.core.registry.CPUDispatcher) else ())
        for d in ds:
            st = d.stats
            h, m = sum(st.cache_hits.values()), sum(st.cache_misses.values())
            hits += h
            if h or m:
                used.append(d.py_func.__name__)
            if m:
                misses[d.py_func.__name__] = m
print(json.dumps({"hits": hits, "misses": misses, "used": sorted(used)}))
"""


def run(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    res = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_second_process_compiles_nothing(tmp_path):
    first = run(tmp_path)
    assert first["misses"], "the first process, on an empty cache, must compile"
    second = run(tmp_path)
    assert second["misses"] == {}, f"compiled again: {second['misses']}"
    assert second["hits"] > 0
    # the kernels of the demo (springs and the update: one compiled chunk,
    # kernels.stepping), of the fused path (a read-only scan, then
    # explicit_free) and of the guarded fused path (explicit_free inside
    # guard.fused_guarded)
    for name in ("update_chunk", "explicit_free_serial",
                 "scan_serial", "fused_guarded_serial", "scan_copy_serial", "kinetic"):
        assert name in second["used"], name


# -- the cache key follows every kernel source (fastparticles._jit.source_tag) --------
PKG = os.path.dirname(os.path.abspath(fastparticles.__file__))


def _copy_sources(dst):
    kdir = dst / "kernels"
    kdir.mkdir()
    for name in os.listdir(os.path.join(PKG, "kernels")):
        if name.endswith(".py"):
            shutil.copy(os.path.join(PKG, "kernels", name), kdir / name)
    shutil.copy(os.path.join(PKG, "_jit.py"), dst / "_jit.py")
    return kdir


def test_tag_changes_with_every_kernel_source(tmp_path):
    kdir = _copy_sources(tmp_path)
    base = _jit.source_tag(str(kdir))
    assert base == _jit.TAG  # the same sources give the installed tag
    files = sorted(kdir.glob("*.py")) + [tmp_path / "_jit.py"]
    assert len(files) >= 12
    seen = {base}
    for path in files:
        text = path.read_text()
        path.write_text(text + "\n# an edit\n")
        tag = _jit.source_tag(str(kdir))
        assert tag not in seen, f"{path.name}: an edit left the cache key unchanged"
        seen.add(tag)
        path.write_text(text)
        assert _jit.source_tag(str(kdir)) == base
    (kdir / "new_kernels.py").write_text("")  # a new module counts too
    assert _jit.source_tag(str(kdir)) not in seen


def test_every_cached_kernel_name_carries_the_tag():
    suffix = "_" + _jit.TAG
    count = 0
    for info in pkgutil.iter_modules(kernels.__path__):
        mod = importlib.import_module(f"fastparticles.kernels.{info.name}")
        for name, obj in vars(mod).items():
            if isinstance(obj, _jit.Twin):
                ds = obj.dispatchers
            elif isinstance(obj, numba.core.registry.CPUDispatcher):
                ds = (obj,)
            else:
                continue
            for d in ds:  # (the uncached ones, for user functions, are tagged too)
                assert d.py_func.__qualname__.endswith(suffix), (info.name, name)
                count += 1
    assert count > 50
    from fastparticles.kernels import guard
    assert not hasattr(guard, "_dependency_tag")  # no special case left


EDIT_SCRIPT = r"""
import numpy as np
from fastparticles.kernels import collisions
pp = np.array([[0.0, 0.0, 0.0]]); pn = np.array([[0.0, 0.0, 1.0]])
out = collisions.collide_all(0.1, 0.2, -0.05, 0.3, 0.0, -2.0, pp, pn, np.array([0.5]),
                             np.array([0.0]), 1e-3, 0.0)
st = collisions.collide_all.stats
print(repr(out[5]), sum(st.cache_hits.values()))
"""


@pytest.mark.slow
def test_an_edit_to_an_inlined_callee_recompiles_its_caller(tmp_path):
    # collisions.collide_all calls _lanes.collide_one: Numba's own check
    # sees only collisions.py, which this edit leaves alone.
    src = tmp_path / "src"
    shutil.copytree(PKG, src / "fastparticles",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    env = dict(os.environ, PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(tmp_path / "cache"))

    def vz():
        res = subprocess.run([sys.executable, "-c", EDIT_SCRIPT], env=env, cwd=tmp_path,
                             capture_output=True, text=True, timeout=900)
        assert res.returncode == 0, res.stderr
        v, hits = res.stdout.split()
        return float(v), int(hits)

    v0, _ = vz()
    assert v0 == 0.5 * 2.0  # restitution 0.5 of the normal speed 2 m/s
    v1, hits = vz()
    assert (v1, hits) == (v0, 1)  # from the cache
    lanes = src / "fastparticles" / "kernels" / "_lanes.py"
    text = lanes.read_text()
    assert text.count("vn_new = -kr * vn\n") == 1
    lanes.write_text(text.replace("vn_new = -kr * vn\n", "vn_new = -(kr + kr) * vn\n"))
    v2, _ = vz()
    assert v2 == 2 * 0.5 * 2.0  # the edited response, not stale machine code


def _save_many(cache_path, who, n, barrier, numba_own):
    from numba.core import caching

    from fastparticles import _cachelock
    if numba_own:  # the check that this test fails without the lock
        caching.IndexDataCacheFile.save = _cachelock._numba_save
    f = caching.IndexDataCacheFile(cache_path, "kernel", "stamp")
    barrier.wait()
    for k in range(n):
        f.save((who, k), f"{who}-{k}")


def test_concurrent_cache_saves_keep_every_entry_with_its_own_code(tmp_path, numba_own=False):
    # Processes compiling different signatures of one kernel at the same
    # time (batch workers sharing the cache) save into one index: every
    # signature must end up in the index, naming the file of its own data
    # (Numba's own save let two writers take the same file name, and the
    # index then pointed one signature at another's machine code).
    import multiprocessing as mp

    from numba.core import caching
    ctx = mp.get_context("fork")
    procs, n = 4, 30
    barrier = ctx.Barrier(procs)
    ps = [ctx.Process(target=_save_many, args=(str(tmp_path), w, n, barrier, numba_own))
          for w in range(procs)]
    for p in ps:
        p.start()
    for p in ps:
        p.join(120)
    assert [p.exitcode for p in ps] == [0] * procs
    f = caching.IndexDataCacheFile(str(tmp_path), "kernel", "stamp")
    index = f._load_index()
    assert sorted(index) == sorted((w, k) for w in range(procs) for k in range(n))
    assert len(set(index.values())) == len(index)
    for key in index:
        assert f.load(key) == f"{key[0]}-{key[1]}", key


def test_cache_save_without_flock_falls_back_to_numbas_own(tmp_path, monkeypatch):
    # A file system that refuses flock (ENOLCK on some NFS mounts) must not
    # turn every compile into an error: the entry is saved unlocked.
    from numba.core import caching

    from fastparticles import _cachelock

    def no_flock(fd, op):
        raise OSError(37, "No locks available")
    monkeypatch.setattr(_cachelock.fcntl, "flock", no_flock)
    f = caching.IndexDataCacheFile(str(tmp_path), "kernel", "stamp")
    f.save(("sig", 7), "code of sig 7")
    assert f.load(("sig", 7)) == "code of sig 7"
