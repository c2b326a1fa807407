"""The stepping engine: one boundary between the tasks and the simulation.

A task builds an :class:`Engine` over a dynamics model
(:mod:`swarm_envs.core.dynamics`) and a domain, seeds it, places agents, names its
cell lookup and steps it with raw action rows; it never touches the backends, the
chunks or the random streams. A model is a :class:`Dynamics`: a readable numpy
reference step and, optionally, its compiled twin (the same bits), see
:mod:`swarm_envs.core.engine.model`.
"""

from swarm_envs.core.engine.backend import (
    BACKENDS,
    fast_available,
    fast_enabled,
    use_backend,
)
from swarm_envs.core.engine.engine import DEFAULT_CHUNK, Engine
from swarm_envs.core.engine.lookup import grid_lookup
from swarm_envs.core.engine.model import (
    ActionBounds,
    BoxWalls,
    Dynamics,
    Lookup,
    NonFiniteActions,
    StepJob,
    clip_actions,
)
from swarm_envs.core.parallel import default_threads

__all__ = [
    "BACKENDS",
    "DEFAULT_CHUNK",
    "ActionBounds",
    "BoxWalls",
    "Dynamics",
    "Engine",
    "Lookup",
    "NonFiniteActions",
    "StepJob",
    "clip_actions",
    "default_threads",
    "fast_available",
    "fast_enabled",
    "grid_lookup",
    "use_backend",
]
