import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))  # tests/naive.py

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
