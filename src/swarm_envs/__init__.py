"""swarm_envs: Gymnasium and PettingZoo environments for diffusive robot swarms.

After Elamvazhuthi, Adams & Berman, *Coverage and Field Estimation on Bounded Domains
by Diffusive Swarms* (IEEE CDC 2016). ``import swarm_envs`` registers the Gymnasium ids
``swarm_envs/Coverage-v0``, ``swarm_envs/FieldEstimation-v0`` and
``swarm_envs/GraphCoverage-v0``.
"""

from swarm_envs import core, policies
from swarm_envs._registration import register_envs

__version__ = "0.1.0"
__all__ = ["__version__", "core", "policies"]

register_envs()
