"""Dynamics models behind the engine, one per file, by name.

A config's ``dynamics="diffusive"`` names a model here; :func:`register_dynamics`
adds one (a :class:`~swarm_envs.core.engine.Dynamics` subclass), after which every
face steps it without any other change.
"""

from __future__ import annotations

from swarm_envs.core.dynamics.diffusive import Diffusive
from swarm_envs.core.dynamics.run_and_tumble import RunAndTumble
from swarm_envs.core.dynamics.second_order import SecondOrder
from swarm_envs.core.dynamics.unicycle import Unicycle
from swarm_envs.core.engine.model import Dynamics

__all__ = [
    "DYNAMICS",
    "Diffusive",
    "RunAndTumble",
    "SecondOrder",
    "Unicycle",
    "dynamics_class",
    "register_dynamics",
]

#: The models by name.
DYNAMICS: dict[str, type[Dynamics]] = {
    "diffusive": Diffusive,
    "unicycle": Unicycle,
    "run_and_tumble": RunAndTumble,
    "second_order": SecondOrder,
}


def register_dynamics(cls: type[Dynamics]) -> type[Dynamics]:
    """Add a model under its ``name`` (usable as a class decorator).

    Raises:
        TypeError: If ``cls`` is not a :class:`Dynamics` subclass.
        ValueError: If another model has the name.
    """
    if not (isinstance(cls, type) and issubclass(cls, Dynamics)):
        raise TypeError(f"a dynamics model must subclass Dynamics, got {cls!r}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{cls.__name__} needs a class attribute name (a string)")
    if DYNAMICS.get(name, cls) is not cls:
        raise ValueError(f"a dynamics model named {name!r} exists: {DYNAMICS[name]}")
    DYNAMICS[name] = cls
    return cls


def dynamics_class(name: str) -> type[Dynamics]:
    """The model registered as ``name``.

    Raises:
        ValueError: On an unknown name (listing the known ones).
    """
    try:
        return DYNAMICS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"dynamics must be one of {sorted(DYNAMICS)}, got {name!r}"
        ) from None
