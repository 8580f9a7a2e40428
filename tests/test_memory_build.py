"""Building a scene holds no temporary copy of its particle arrays: the
positions and velocities are checked straight into the (3, N) arrays the state
keeps (issue: building peaked at 1.66x-2.2x the state)."""

import tracemalloc

import numpy as np
import pytest

import fastparticles as fp


@pytest.mark.parametrize("with_v", [False, True])
def test_first_particles_build_within_1_3x_of_the_state(with_v):
    n = 300_000
    rng = np.random.default_rng(5)
    x = rng.random((n, 3))
    v = rng.random((n, 3)) if with_v else None
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        s = fp.Scene()
        s.add_particles(x, v=v, mass=0.7)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    state = (3 + 3 + 3 + 1 + 1) * 8 * n  # x, v, f, m, 1/m in float64
    assert peak <= 1.3 * state, peak / state
    # and the values are the caller's, in the caller's order
    np.testing.assert_array_equal(s.x, x)
    np.testing.assert_array_equal(s.v, v if with_v else np.zeros_like(x))


def test_later_particles_append_in_order():
    s = fp.Scene(dtype=np.float32)
    a = np.arange(12.0).reshape(4, 3)
    b = -np.arange(6.0).reshape(2, 3)
    s.add_particles(a, v=a * 2)
    s.add_particles(b)
    np.testing.assert_array_equal(s.x, np.vstack([a, b]).astype(np.float32))
    np.testing.assert_array_equal(s.v, np.vstack([a * 2, 0 * b]).astype(np.float32))
    with pytest.raises(ValueError, match=r"x: must be finite in float32.*at index \(1, 2\)"):
        s.add_particles([[0.0, 0.0, 0.0], [0.0, 0.0, 1e39]])
    assert s.n == 6
