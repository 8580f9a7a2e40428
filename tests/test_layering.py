"""The package's import structure: no cycle among module-level imports, and
the layering of docs/design.md (kernels import only ``_jit`` and each other;
``plan`` and ``stability`` import no method module; ``forces`` imports
nothing above the kernels)."""

import ast
import pathlib
import subprocess
import sys

import pytest

import fastparticles

ROOT = pathlib.Path(fastparticles.__file__).parent


def _modules():
    out = {}
    for p in sorted(ROOT.rglob("*.py")):
        rel = p.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(["fastparticles"] + parts)] = p
    return out


MODULES = _modules()


def _imports(name, path):
    """Modules of the package that ``name`` imports at module level."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    got = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            cands = [mod] + [f"{mod}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            cands = [a.name for a in node.names]
        else:
            continue
        got.update(c for c in cands if c in MODULES and c != name)
    return got


# Edges to a package that contains the importer are left out: Python
# initialises every parent package before its submodules (``from .. import
# _checks`` imports ``_checks``, not the whole package).
GRAPH = {m: {d for d in _imports(m, p) if not m.startswith(d + ".")}
         for m, p in MODULES.items()}


def _reach(start):
    seen, todo = set(), [start]
    while todo:
        for nxt in GRAPH[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_no_import_cycle():
    assert sorted(m for m in GRAPH if m in _reach(m)) == []


@pytest.mark.parametrize("low, high", [
    ("fastparticles.plan", "fastparticles.methods"),
    ("fastparticles.stability", "fastparticles.methods"),
    ("fastparticles.guard", "fastparticles.methods"),
    ("fastparticles.forces", "fastparticles.plan"),
    ("fastparticles.forces", "fastparticles.scene"),
    ("fastparticles.methods", "fastparticles.scene"),
])
def test_lower_layer_does_not_import_higher(low, high):
    bad = sorted(d for m in GRAPH if m == low or m.startswith(low + ".")
                 for d in _reach(m) if d == high or d.startswith(high + "."))
    assert bad == []


def test_kernels_import_only_jit_and_kernels():
    for m in GRAPH:
        if m.startswith("fastparticles.kernels"):
            assert all(d.startswith("fastparticles.kernels") or d == "fastparticles._jit"
                       for d in GRAPH[m]), m


ALONE = sorted(m for m in MODULES if "kernels" not in m)

# One interpreter imports each module first in turn: the package's modules
# are dropped from sys.modules before each import (numpy and numba stay
# loaded), so an import that works only after another module fails here.
_EACH_ALONE = """
import importlib, sys
for name in sys.argv[1:]:
    for m in [m for m in sys.modules if m == "fastparticles" or m.startswith("fastparticles.")]:
        del sys.modules[m]
    importlib.import_module(name)
"""


def test_each_module_imports_first_in_a_fresh_package():
    subprocess.run([sys.executable, "-c", _EACH_ALONE, *ALONE], check=True, timeout=300)


@pytest.mark.slow
@pytest.mark.parametrize("name", ALONE)
def test_each_module_imports_alone(name):
    # The same in a fresh interpreter per module (about 0.5 s each).
    subprocess.run([sys.executable, "-c", f"import {name}"], check=True, timeout=300)
