"""Exceptions and warnings."""

__all__ = ["InstabilityError", "StabilityWarning"]


class InstabilityError(RuntimeError):
    """The state became non-finite or grew without bound during a call.

    The scene is left at the last good state (the last check that passed);
    a smaller ``dt`` (see ``Scene.stable_dt``) or ``method="implicit_euler"``
    is the usual fix.

    Attributes
    ----------
    step : int or None
        Steps of the call taken when the blow-up was found.
    good_step : int or None
        Steps of the call taken at the state the scene was left at.
    t : float or None
        The scene's time [s] at that state.
    particle : int or None
        A particle that blew up (the first non-finite one, or the fastest).
    stable_dt : float or None
        The method's stable-step estimate [s] for the scene, where known.
    """

    def __init__(self, message: str, step: int | None = None, good_step: int | None = None,
                 t: float | None = None, particle: int | None = None,
                 stable_dt: float | None = None) -> None:
        super().__init__(message)
        self.step = step
        self.good_step = good_step
        self.t = t
        self.particle = particle
        self.stable_dt = stable_dt


class StabilityWarning(RuntimeWarning):
    """A fixed step ``dt`` above the method's stable-step estimate
    (``Scene.stable_dt``): the run is likely to blow up."""
