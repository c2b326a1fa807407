"""swarm_envs: Gymnasium and PettingZoo environments for diffusive robot swarms.

After Elamvazhuthi, Adams & Berman, *Coverage and Field Estimation on Bounded Domains
by Diffusive Swarms* (IEEE CDC 2016). ``import swarm_envs`` registers the Gymnasium ids
``swarm_envs/Coverage-v0``, ``swarm_envs/FieldEstimation-v0`` and
``swarm_envs/GraphCoverage-v0`` (and the PettingZoo ids ``swarm_envs/coverage-v0``,
``swarm_envs/graph_coverage-v0``). The settings of every task are frozen configs:
:class:`CoverageConfig`, :class:`GraphCoverageConfig`, :class:`FieldEstimationConfig`.
The science and the design are in ``docs/science.md``.
"""

from swarm_envs import core, policies
from swarm_envs._registration import register_envs
from swarm_envs.tasks import (
    CoverageConfig,
    EpisodeOver,
    FieldEstimationConfig,
    GraphCoverageConfig,
    ResetNeeded,
)

__version__ = "0.2.0"
__all__ = [
    "CoverageConfig",
    "EpisodeOver",
    "FieldEstimationConfig",
    "GraphCoverageConfig",
    "ResetNeeded",
    "__version__",
    "core",
    "policies",
]

register_envs()
