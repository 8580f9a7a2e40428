"""The guard's scans (kernels.guard) against a plain NumPy reference.

The scans find max|x| by an integer maximum of bit patterns, with a slow
float path for slices holding NaN or inf: both paths, both dtypes, every
block layout, serial and parallel copies.
"""

import numpy as np
import pytest

from fastparticles.kernels import guard as kg


def reference(xs, vs):
    def amax(a):
        a = np.abs(a.astype(np.float64))
        a = a[~np.isnan(a)]
        return float(a.max()) if a.size else 0.0
    bad = int((~np.isfinite(xs) | ~np.isfinite(vs)).any(axis=0).sum())
    return amax(xs), amax(vs), bad


def state(n, dtype, seed):
    rng = np.random.default_rng(seed)
    # Spread over many binades, both signs, subnormals and -0.0 included.
    xs = (rng.standard_normal((3, n)) * 10.0 ** rng.integers(-40, 30, (3, n))).astype(dtype)
    vs = (rng.standard_normal((3, n)) * 10.0 ** rng.integers(-300, 30, (3, n))).astype(dtype)
    if n:
        xs[1, 0] = -0.0
    return xs, vs


SIZES = [1, 7, kg.BLOCK - 1, kg.BLOCK, kg.BLOCK + 3, 5 * kg.BLOCK + 11]


@pytest.mark.parametrize("copy", ["serial", "parallel"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("poison", [None, "nan", "inf", "-inf", "both"])
def test_scan_matches_reference(n, dtype, copy, poison):
    xs, vs = state(n, dtype, seed=n + 17)
    if poison:
        rng = np.random.default_rng(n)
        for k, val in enumerate({"nan": [np.nan], "inf": [np.inf], "-inf": [-np.inf],
                                 "both": [np.nan, np.inf]}[poison]):
            tgt = xs if k % 2 == 0 else vs
            tgt[rng.integers(3), rng.integers(n)] = val
    out = np.zeros((kg.blocks(n), 3))
    got = getattr(kg.scan, copy)(xs, vs, out)
    assert tuple(got) == reference(xs, vs)
    sx, sv = np.empty_like(xs), np.empty_like(vs)
    got = getattr(kg.scan_copy, copy)(xs, vs, sx, sv, out)
    assert tuple(got) == reference(xs, vs)
    np.testing.assert_array_equal(sx, xs)
    np.testing.assert_array_equal(sv, vs)


def test_scan_empty():
    xs = np.zeros((3, 0))
    assert tuple(kg.scan.serial(xs, xs, np.zeros((1, 3)))) == (0.0, 0.0, 0)
