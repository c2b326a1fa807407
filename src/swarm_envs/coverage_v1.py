"""The PettingZoo coverage environment, version 1: ``coverage_v1``.

As :mod:`swarm_envs.coverage_v0` with the v1 defaults: ``dt`` and ``max_steps``
chosen from N so the reference laws stay within 1.5× the sampling floor
(``docs/defaults.md``), and chunked random streams stepped on threads
(``threads=``; trajectories do not depend on it)::

    from swarm_envs import coverage_v1

    env = coverage_v1.parallel_env(n_agents=100_000)
"""

from typing import Any

from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_envs.envs.coverage_parallel import CoverageParallelEnvV1
from swarm_envs.envs.parallel_env import aec_of

raw_env = CoverageParallelEnvV1
metadata = CoverageParallelEnvV1.metadata

__all__ = ["env", "metadata", "parallel_env", "raw_env"]


def parallel_env(**kwargs: Any) -> CoverageParallelEnvV1:
    """The PettingZoo parallel coverage env, v1 defaults."""
    return CoverageParallelEnvV1(**kwargs)


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The AEC coverage env, v1 defaults."""
    return aec_of(CoverageParallelEnvV1(**kwargs))
