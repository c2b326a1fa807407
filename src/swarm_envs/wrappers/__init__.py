"""Wrappers for training: :class:`AgentVecEnv`, an SB3 VecEnv with one slot per agent.

``AgentVecEnv`` needs stable-baselines3 (the extra ``baselines``); it is imported on
first use, so ``import swarm_envs.wrappers`` works without it.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["AgentVecEnv"]


def __getattr__(name: str) -> Any:
    if name == "AgentVecEnv":
        try:
            module = importlib.import_module("swarm_envs.wrappers.agent_vec_env")
        except ImportError as e:
            if "stable_baselines3" not in str(e):
                raise
            raise ImportError(
                "AgentVecEnv needs stable-baselines3 (pip install swarm-envs[baselines])"
            ) from e
        return module.AgentVecEnv
    raise AttributeError(f"module 'swarm_envs.wrappers' has no attribute {name!r}")
