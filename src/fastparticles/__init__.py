"""fastparticles: a particle-system simulator with Numba kernels.

Point masses, force objects, the derivative loop and ODE solvers of Witkin &
Baraff's *Physically Based Modeling* notes, plus point-plane collisions.
"""

from . import _jit  # noqa: F401  (sets NUMBA_CACHE_DIR before numba loads)
from . import builders
from .errors import InstabilityError, StabilityWarning
from .forces import Contact, Drag, ForceField, Gravity, LennardJones, PairForce, Springs
from . import methods  # fp.methods() lists the method names
from .planes import Plane
from .box import Box
from .scene import Scene
from .scenefile import LoadedScene, load_scene
from .threads import get_threads, set_threads
from .trajectory import Energy, Trajectory, load_trajectory, trajectory_energies
from .tracers import Tracers

__version__ = "0.1.0"

__all__ = ["Scene", "Gravity", "Drag", "Springs", "ForceField", "Plane",
           "Box", "LennardJones", "Contact", "PairForce",
           "Trajectory", "Energy", "Tracers", "InstabilityError", "StabilityWarning", "methods",
           "builders", "load_scene", "LoadedScene", "load_trajectory", "trajectory_energies",
           "set_threads", "get_threads", "__version__"]
