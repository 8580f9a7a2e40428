"""Compatibility alias of :mod:`fastparticles.methods` (the stepping methods
and their registry moved there); kept for the modules that still import
``integrators.names`` / ``get``.  New code imports ``fastparticles.methods``."""

from .methods import (CHECK_EVERY, GROWTH, MAX_REJECT, MAX_STEPS, Guard, Method,  # noqa: F401
                      ParticleSystem, get, names, record_times, step_count)

__all__ = ["get", "names", "record_times", "step_count", "CHECK_EVERY", "MAX_STEPS"]
