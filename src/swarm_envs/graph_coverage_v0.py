"""The PettingZoo graph coverage env: ``parallel_env(**kw)`` and ``env(**kw)`` (AEC).

Example:
    >>> from swarm_envs import graph_coverage_v0
    >>> from swarm_envs.policies import GraphDiffusionLaw
    >>> env = graph_coverage_v0.parallel_env(graph="grid", field="case1", n_agents=200)
    >>> law = GraphDiffusionLaw.for_env(env)
    >>> obs, infos = env.reset(seed=0)
    >>> obs, rewards, terms, truncs, infos = env.step(law.act(obs))
    >>> env.positions.shape  # each agent's node index
    (200,)
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_envs.envs.graph_coverage import GraphCoverageParallelEnv
from swarm_envs.envs.parallel_env import aec_of

__all__ = ["GraphCoverageParallelEnv", "env", "metadata", "parallel_env", "raw_env"]

raw_env = GraphCoverageParallelEnv
metadata = GraphCoverageParallelEnv.metadata


def parallel_env(**kwargs: Any) -> GraphCoverageParallelEnv:
    """The graph coverage env, Parallel API (:class:`GraphCoverageParallelEnv`)."""
    return GraphCoverageParallelEnv(**kwargs)


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The graph coverage env, AEC API (``parallel_to_aec(parallel_env(...))``)."""
    return aec_of(GraphCoverageParallelEnv(**kwargs))
