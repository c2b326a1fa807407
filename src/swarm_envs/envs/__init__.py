"""The env faces: Gymnasium Env/VectorEnv and PettingZoo ParallelEnv/AEC.

Each face is written once over the task protocol (:mod:`swarm_envs.tasks.base`):
:mod:`~swarm_envs.envs.gym_env` (:class:`TaskEnv`), :mod:`~swarm_envs.envs.vector_env`
(:class:`TaskVectorEnv`), :mod:`~swarm_envs.envs.parallel_env`
(:class:`TaskParallelEnv`, its AEC form). The documented env classes of each task
subclass them: ``coverage`` (``CoverageEnv``, ``CoverageVectorEnv``),
``coverage_parallel``, ``graph_coverage`` and ``field_estimation``. Modules are
imported on use, so ``import swarm_envs.envs`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "CoverageTask": "swarm_envs.envs.coverage",
    "CoverageEnv": "swarm_envs.envs.coverage",
    "CoverageVectorEnv": "swarm_envs.envs.coverage",
    "CoverageParallelEnv": "swarm_envs.envs.coverage_parallel",
    "CoverageAECEnv": "swarm_envs.envs.coverage_parallel",
    "GraphCoverageEnv": "swarm_envs.envs.graph_coverage",
    "GraphCoverageVectorEnv": "swarm_envs.envs.graph_coverage",
    "GraphCoverageParallelEnv": "swarm_envs.envs.graph_coverage",
    "FieldEstimationEnv": "swarm_envs.envs.field_estimation",
    "TaskEnv": "swarm_envs.envs.gym_env",
    "TaskVectorEnv": "swarm_envs.envs.vector_env",
    "TaskParallelEnv": "swarm_envs.envs.parallel_env",
    "TaskAECEnv": "swarm_envs.envs.parallel_env",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'swarm_envs.envs' has no attribute {name!r}")
