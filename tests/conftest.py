import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))  # tests/naive.py


def pytest_collection_modifyitems(config, items):
    """Tests marked ``slow`` (each several seconds: subprocesses that
    compile, whole-example runs) are left out of the default ``pytest`` so
    that it stays under 5 minutes on 2 cores; ``pytest -m slow`` (CI runs
    it, ``.ci/run``) or ``FP_SLOW=1 pytest`` selects them."""
    if os.environ.get("FP_SLOW") or "slow" in (config.getoption("-m") or ""):
        return
    keep, drop = [], []
    for item in items:
        (drop if item.get_closest_marker("slow") else keep).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep

DTYPES = [np.float64, np.float32]


@pytest.fixture(params=DTYPES, ids=["f64", "f32"])
def dtype(request):
    return np.dtype(request.param)


@pytest.fixture(params=["serial", "parallel"])
def variant(request):
    return request.param


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
