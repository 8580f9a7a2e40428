"""Tiers of the stress suite.

- quick tier: every test here *not* marked ``stress``; runs in the default
  ``pytest`` (CI), about a minute in all on 2 cores.
- full tier: tests marked ``stress`` (the long horizons and big counts of the
  issue: 10^6 steps, 10^4 particles x 10^4 steps, ...).  Deselected unless
  selected with ``pytest -m stress tests/stress`` or ``FP_STRESS=1 pytest``.
"""

import os

import pytest


def full_tier(config):
    return bool(os.environ.get("FP_STRESS")) or "stress" in (config.getoption("-m") or "")


def pytest_collection_modifyitems(config, items):
    if full_tier(config):
        return
    keep, drop = [], []
    for item in items:
        (drop if item.get_closest_marker("stress") else keep).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


@pytest.fixture(autouse=True)
def _no_dt_warnings():
    # The suite steps on and past the limits on purpose.
    import warnings

    import fastparticles as fp

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fp.StabilityWarning)
        yield
