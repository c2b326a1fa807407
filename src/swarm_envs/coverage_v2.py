"""The PettingZoo coverage environment, version 2: ``coverage_v2``.

As :mod:`swarm_envs.coverage_v1` (the faithful ``dt`` and ``max_steps``) on the
stepping engine's own random streams, with the per-agent difference reward by
default (a trajectory depends on the config and the seed only, not on ``threads``
nor on numba being installed)::

    from swarm_envs import coverage_v2

    env = coverage_v2.parallel_env(n_agents=100_000)
"""

from typing import Any

from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_envs.envs.coverage_parallel import CoverageParallelEnvV2
from swarm_envs.envs.parallel_env import aec_of

raw_env = CoverageParallelEnvV2
metadata = CoverageParallelEnvV2.metadata

__all__ = ["env", "metadata", "parallel_env", "raw_env"]


def parallel_env(**kwargs: Any) -> CoverageParallelEnvV2:
    """The PettingZoo parallel coverage env, v2 defaults."""
    return CoverageParallelEnvV2(**kwargs)


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The AEC coverage env, v2 defaults."""
    return aec_of(CoverageParallelEnvV2(**kwargs))
