"""The built-in demo scene that ``fastparticles run`` runs without a file."""

import numpy as np

from . import builders
from .forces import Drag, Gravity, Springs
from .planes import Plane
from .scene import Scene

__all__ = ["demo_scene", "DEMO_RUN"]

#: Default run settings of the demo: method, step [s], end time [s].
DEMO_RUN = {"method": "symplectic_euler", "dt": 1e-3, "t_end": 1.0}


def demo_scene(rain=20_000, cloth_shape=(40, 40), dtype=np.float64):
    """A cloth pinned at two corners, dropping onto the ground in the rain.

    The rain is ``rain`` particles falling from a box above the cloth; the
    ground is a plane with some bounce and friction.
    """
    scene = Scene(dtype=dtype)
    x, structural, shear, corners = builders.cloth(cloth_shape, spacing=0.025,
                                                   origin=(0.0, 0.0, 0.6))
    base = scene.add_particles(x, mass=0.01)[0]
    scene.add(Springs(base + structural, ks=200.0, kd=0.05))
    scene.add(Springs(base + shear, ks=50.0, kd=0.02))
    scene.pin(base + corners[:2])
    side = 0.025 * (cloth_shape[0] - 1)
    drops = builders.box(rain, low=(-0.2, -0.2, 0.8), high=(side + 0.2, side + 0.2, 1.6), seed=1)
    scene.add_particles(drops, v=np.tile([0.0, 0.0, -1.0], (rain, 1)), mass=0.001)
    scene.add(Gravity((0.0, 0.0, -9.81)))
    scene.add(Drag(k=0.0005))
    scene.add(Plane(point=(0, 0, 0), normal=(0, 0, 1), restitution=0.3, friction=0.4))
    return scene
