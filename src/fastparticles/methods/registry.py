"""The method registry: name -> the one shared instance of each method."""

from __future__ import annotations

from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from .base import Method

    _M = TypeVar("_M", bound=type[Method])

__all__ = ["register", "get", "names", "first_order_names", "DEFAULT"]

#: The method ``Scene.step``, ``Scene.run``, scene files' ``[run] method`` and
#: the CLI use when none is named: symplectic Euler suits most scenes (first
#: order like Euler at the same cost, but stable on undamped springs below
#: ``stable_dt``, where forward Euler is unstable at any dt).
DEFAULT = "symplectic_euler"

_REGISTRY: dict[str, Method] = {}


def register(cls: _M) -> _M:
    """Class decorator: add a method to the registry under its name."""
    inst = cls()
    _REGISTRY[inst.name] = inst
    return cls


def names() -> list[str]:
    """Registered method names, in registration order."""
    return list(_REGISTRY)


def first_order_names() -> list[str]:
    """Names of the methods that can step a first-order system (tracers)."""
    return [n for n, m in _REGISTRY.items() if m.first_order_ok]


def get(method: str) -> Method:
    """The method called ``method``; ValueError listing the valid ones."""
    if not isinstance(method, str):
        raise TypeError(f"method: must be a string, one of {', '.join(names())}; "
                        f"got {type(method).__name__}")
    try:
        return _REGISTRY[method]
    except KeyError:
        raise ValueError(f"method: unknown method {method!r}; valid methods are "
                         f"{', '.join(names())}") from None
