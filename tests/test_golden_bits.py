"""Results stay bit for bit those of the stored reference (``golden.py``)."""

import numpy as np
import pytest

import golden

STORED = np.load(golden.PATH)


@pytest.mark.parametrize("name", sorted(golden.cases()))
def test_same_bits_as_stored(name):
    got = golden.cases()[name]()
    want = STORED[name]
    assert got.shape == want.shape
    diff = np.flatnonzero(got.view(np.uint64) != want.view(np.uint64))
    assert diff.size == 0, (f"{name}: {diff.size} values differ from the stored bits, "
                            f"first at {diff[0]}: {got[diff[0]]!r} != {want[diff[0]]!r}")


def test_stored_cases_are_all_checked():
    assert sorted(STORED.files) == sorted(golden.cases())
