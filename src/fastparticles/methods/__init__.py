"""The stepping methods and their registry.

``get(name)`` gives the shared instance of a method; ``Scene`` resolves the
name once per call and passes the method object down (nothing below it looks
a name up).  Each method is written once against the system protocol
(``methods.base``); see docs/design.md for the layering.

The public ``fastparticles.methods()`` (the list of method names) is this
module called: ``fp.methods()`` is ``fp.methods.names()``.
"""

import sys
import types

from ..guard import CHECK_EVERY, GROWTH, Guard
from .base import MAX_STEPS, Method, ParticleSystem, record_times, step_count, step_time
from .registry import DEFAULT, get, names, register
from . import explicit as _explicit  # noqa: F401  (registers euler .. verlet)
from . import adaptive as _adaptive  # noqa: F401  (registers rk45)
from . import implicit as _implicit  # noqa: F401  (registers implicit_euler)
from . import dop853 as _dop853  # noqa: F401  (registers dop853)
from . import symplectic as _symplectic  # noqa: F401  (registers pefrl)
from .adaptive import MAX_REJECT, AdaptiveRK, DormandPrince
from .dop853 import DOP853
from .explicit import ExplicitRK
from .implicit import ImplicitEuler
from .symplectic import PEFRL

__all__ = ["Method", "ExplicitRK", "AdaptiveRK", "DormandPrince", "DOP853", "PEFRL",
           "ImplicitEuler", "ParticleSystem", "Guard",
           "register", "get", "names", "record_times", "step_count", "CHECK_EVERY", "GROWTH",
           "MAX_STEPS", "MAX_REJECT", "DEFAULT", "step_time"]


class _CallableModule(types.ModuleType):
    """This module's type: calling it lists the method names."""

    def __call__(self) -> list[str]:
        """Registered method names, in registration order."""
        return names()


sys.modules[__name__].__class__ = _CallableModule
