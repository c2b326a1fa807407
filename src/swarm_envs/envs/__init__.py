"""The env faces: PettingZoo ParallelEnv/AEC and Gymnasium Env/VectorEnv.

Modules are imported on use, so ``import swarm_envs.envs`` stays cheap and one env's
optional dependencies never block another: ``swarm_envs.envs.coverage`` (the shared
:class:`~swarm_envs.envs.coverage.CoverageTask`, ``CoverageEnv``,
``CoverageVectorEnv``), ``swarm_envs.envs.coverage_parallel`` (the PettingZoo face),
and the other envs' modules.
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
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'swarm_envs.envs' has no attribute {name!r}")
