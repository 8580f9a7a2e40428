"""Python access to what ``fastparticles run`` builds: :func:`load_scene`."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .build import build
from .schema import RunSettings

if TYPE_CHECKING:
    from ..scene import Scene
    from ..trajectory import Trajectory


@dataclass(frozen=True)
class LoadedScene:
    """A scene file as ``fastparticles run`` builds it; unpacks as ``scene,
    settings = load_scene(path)``.

    Attributes
    ----------
    scene : Scene
        The built scene, at t = 0.
    settings : RunSettings
        The file's [run] table (with any overrides): method, dt, t_end or
        steps, record_every, record_v, rtol, atol.
    """

    scene: Scene
    settings: RunSettings

    def __iter__(self) -> Iterator[Scene | RunSettings]:
        return iter((self.scene, self.settings))

    def run(self) -> Trajectory:
        """Run the scene as ``fastparticles run`` does; returns a :class:`Trajectory`.

        Takes ``settings.n_steps()`` steps of ``settings.dt`` with
        ``settings.method`` and records the frames the command writes (the
        start, every ``settings.every()`` steps and the end; velocities when
        ``settings.record_v``).  ``settings.rtol``/``atol`` go to an adaptive
        method when set.
        """
        s, scene = self.settings, self.scene
        tol = {k: getattr(s, k) for k in ("rtol", "atol") if getattr(s, k) is not None}
        # Ends on the file's t_end itself (Scene.run lands on it), not n dt.
        span = s.t_end if s.t_end is not None else s.n_steps() * s.dt
        return scene.run(scene.t + span, dt=s.dt, method=s.method,
                         record_every=s.every(), record_v=bool(s.record_v), **tol)


def load_scene(path: str | os.PathLike[str], **overrides: Any) -> LoadedScene:
    """Read, check and build the scene file ``path`` as ``fastparticles run`` does.

    Parameters
    ----------
    path : str or os.PathLike
        A scene file (TOML).
    **overrides
        Values replacing the file's [run] ones, as the command's options do:
        ``method``, ``dt``, ``t_end``, ``steps`` (one of ``t_end``/``steps``
        replaces the other), ``record_every``, ``record_v``.  None keeps
        the file's value.

    Returns
    -------
    LoadedScene
        ``(scene, settings)``; ``.run()`` runs it as the command would.

    Raises
    ------
    SceneFileError
        The file is invalid (every problem named, with its key and a fix),
        or the scene cannot be built.
    TypeError
        An unknown override.
    """
    from ..runner import with_overrides
    from . import load

    known = ("method", "dt", "t_end", "steps", "record_every", "record_v")
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise TypeError(f"load_scene: unknown override {unknown[0]!r}; use one of "
                        f"{', '.join(known)}")
    spec = load(path)
    settings = with_overrides(spec.run, **overrides)
    settings.n_steps()  # a ValueError for too many steps now, not at run
    scene, _ = build(spec)  # a SceneFileError names the file and the key
    return LoadedScene(scene, settings)
