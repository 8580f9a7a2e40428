"""The README's quick start: `fastparticles run` and the API example."""

import os
import re
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fastparticles.cli", *args],
                          capture_output=True, text=True, timeout=300)


def test_run_demo_prints_the_summary():
    r = run_cli("run", "--steps", "20", "--rain", "500")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for word in ("particles", "steps", "simulated time", "wall time", "particle-steps/s",
                 "energy"):
        assert word in out, out
    n = int(re.search(r"^particles\s+(\d+)", out, re.M).group(1))
    assert n == 500 + 40 * 40
    assert re.search(r"^steps\s+20$", out, re.M)


def test_help_lists_commands():
    r = run_cli("--help")
    assert r.returncode == 0
    assert "run" in r.stdout and "info" in r.stdout


def test_readme_api_example_runs():
    text = open(os.path.join(ROOT, "README.md")).read()
    code = re.search(r"<!-- api-example -->\s*```python\n(.*?)```", text, re.S).group(1)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "Plan:" in r.stdout
