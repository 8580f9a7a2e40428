"""Small shared pieces for the tests."""

import numba
import numpy as np

import fastparticles as fp

#: The two methods of the core engine; later methods get their own tests.
EULERS = ["euler", "symplectic_euler"]


@numba.njit
def zero_field(x, v, t):
    """Adds nothing; its presence makes the plan take the generic
    (non-fused) path, so both paths can be checked on one scene."""
    return (0.0, 0.0, 0.0)


def force_generic(scene):
    scene.add(fp.ForceField(zero_field))
    assert not scene.plan().independent
    return scene
