"""Exceptions."""

__all__ = ["InstabilityError"]


class InstabilityError(RuntimeError):
    """The state became non-finite or grew without bound during a call.

    The scene is left at the last good state; a smaller ``dt`` (see
    ``Scene.stable_dt``) or ``method="implicit_euler"`` is the usual fix.
    """
