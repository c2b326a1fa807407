"""The PettingZoo coverage environment, ``coverage_v0``.

PettingZoo's module convention::

    from swarm_envs import coverage_v0

    env = coverage_v0.parallel_env(n_agents=500)   # ParallelEnv
    aec = coverage_v0.env(n_agents=500)            # AEC, via parallel_to_aec

Both take the keywords of :class:`~swarm_envs.envs.coverage_parallel.CoverageParallelEnv`
(PettingZoo's ``max_cycles`` is accepted as the name of ``max_steps``).
``raw_env`` is the parallel class itself. The Gymnasium faces of the same simulator
are ``gymnasium.make("swarm_envs/Coverage-v0")`` and ``gymnasium.make_vec(...)``.
"""

from swarm_envs.envs.coverage import CoverageEnv, CoverageTask, CoverageVectorEnv
from swarm_envs.envs.coverage_parallel import (
    CoverageAECEnv,
    CoverageParallelEnv,
    env,
    parallel_env,
)

raw_env = CoverageParallelEnv
metadata = CoverageParallelEnv.metadata

__all__ = [
    "CoverageAECEnv",
    "CoverageEnv",
    "CoverageParallelEnv",
    "CoverageTask",
    "CoverageVectorEnv",
    "env",
    "metadata",
    "parallel_env",
    "raw_env",
]
