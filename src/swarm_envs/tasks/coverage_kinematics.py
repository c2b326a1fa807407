"""The kinematic dynamics models' part of the coverage config and task.

:func:`check_kinematics` validates a :class:`~swarm_envs.tasks.CoverageConfig`'s
``dynamics``, ``walls``, controls and observation features against the model it
names (a config that names no controls gets the model's own, see
:attr:`~swarm_envs.core.engine.model.Dynamics.default_controls`);
:func:`control_bounds` and :func:`feature_bounds` are the bounds of the models'
controls and features, from the config's actuation bounds.
"""

from __future__ import annotations

import math
from typing import Any

from swarm_envs.core.dynamics import dynamics_class
from swarm_envs.core.dynamics._kinematics import WALLS
from swarm_envs.core.layout import (
    CONTROL_NAMES,
    KINEMATIC_OBSERVATION_NAMES,
    OBSERVATION_NAMES,
)
from swarm_envs.core.validate import check_choice, check_float

__all__ = [
    "KINEMATIC_PARAMETERS",
    "check_kinematics",
    "check_turn_step",
    "control_bounds",
    "feature_bounds",
]

#: The config fields of the kinematic models, with what they bound.
KINEMATIC_PARAMETERS = (
    "speed_max",
    "turn_max",
    "d_rot",
    "tumble_max",
    "force_max",
    "friction",
    "noise",
)
# (features every model has; "state" is the active flag, always 1 for the
# kinematic models)
_BASE_FEATURES = tuple(n for n in OBSERVATION_NAMES)


def check_kinematics(cfg: Any) -> None:
    """Validate the dynamics-dependent fields of a coverage config (sets controls).

    Raises:
        ValueError: On a bad value, ``walls="slide"`` for the diffusive model, a
            control or an observation feature the model does not have, naming it.
    """
    check_choice("walls", cfg.walls, WALLS)
    for name in ("speed_max", "turn_max", "tumble_max", "force_max", "friction"):
        cfg._set(name, check_float(name, getattr(cfg, name)))
    for name in ("d_rot", "noise"):
        cfg._set(name, check_float(name, getattr(cfg, name), allow_low=True))
    model = dynamics_class(cfg.dynamics)
    if cfg.dynamics == "diffusive":
        if cfg.walls != "specular":
            raise ValueError(
                f"walls={cfg.walls!r} is a rule of the kinematic models; "
                "dynamics='diffusive' reflects specularly (walls='specular')"
            )
    elif tuple(cfg.controls) == CONTROL_NAMES and model.default_controls:
        # (the diffusive default, i.e. no controls named: the model's own)
        cfg._set("controls", tuple(model.default_controls))
    unknown = [c for c in cfg.controls if c not in model.controls]
    if unknown:
        raise ValueError(
            f"controls {unknown} are not controls of dynamics={cfg.dynamics!r} "
            f"(its controls: {list(model.controls)})"
        )
    if "speed" in model.controls and "speed" not in cfg.controls:
        raise ValueError(
            f"dynamics={cfg.dynamics!r} needs the control 'speed' in controls, got "
            f"{list(cfg.controls)}"
        )
    known = _BASE_FEATURES + tuple(model.features)
    lacking = [o for o in cfg.observations if o not in known]
    if lacking:
        have = [n for n in known if n in KINEMATIC_OBSERVATION_NAMES] or "none"
        raise ValueError(
            f"observations {lacking} are not features of dynamics={cfg.dynamics!r} "
            f"(its state features: {have})"
        )


def check_turn_step(cfg: Any, dt: float) -> None:
    """A turn of at most half a revolution per step.

    Raises:
        ValueError: If ``turn_max · dt > π`` for a model with a turn rate.
    """
    if "turn" in cfg.controls and cfg.turn_max * dt > math.pi:
        raise ValueError(
            f"turn_max={cfg.turn_max:g} turns up to {cfg.turn_max * dt:.3g} rad per "
            f"step of dt={dt:g}; at most π (lower turn_max or dt)"
        )


def control_bounds(cfg: Any) -> dict[str, tuple[float, float]]:
    """The kinematic controls' bounds (per column) from the config."""
    return {
        "speed": (0.0, cfg.speed_max),
        "turn": (-cfg.turn_max, cfg.turn_max),
        "tumble": (0.0, cfg.tumble_max),
        "force": (-cfg.force_max, cfg.force_max),
    }


def velocity_bound(cfg: Any) -> float:
    """The velocity feature's bound: force_max/γ + 8 σ/√(2γ) (observations clipped)."""
    return cfg.force_max / cfg.friction + 8.0 * cfg.noise / math.sqrt(
        2.0 * cfg.friction
    )


def feature_bounds(cfg: Any) -> dict[str, tuple[float, float]]:
    """The kinematic features' bounds (per column) from the config."""
    u = velocity_bound(cfg)
    return {"heading": (-1.0, 1.0), "velocity": (-u, u), "wall_contact": (0.0, 1.0)}
