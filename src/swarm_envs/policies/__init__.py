"""Policies: the paper's analytic laws, and learned policies as numpy-only networks.

All of them map a batch of per-agent observations (n, k) to actions (n, m) by
``policy(obs)``, act on PettingZoo observation dicts by ``policy.act(obs_dict)``, and
are built for an env by ``Policy.for_env(env)`` (learned ones by ``load_policy(name)``).
"""

from swarm_envs.policies.deepsets import DeepSetsPolicy
from swarm_envs.policies.feedback_laws import (
    DensityDiffusionLaw,
    DensityDriftLaw,
    DensityFeedbackLaw,
    FeedbackLaw,
)
from swarm_envs.policies.graph_laws import GraphDiffusionLaw
from swarm_envs.policies.kinematic_laws import (
    KinematicLaw,
    LangevinLaw,
    SpeedLaw,
    TumbleLaw,
)
from swarm_envs.policies.laws import (
    AdvectionDiffusionLaw,
    AnalyticLaw,
    DiffusionLaw,
    ReactionLaw,
)
from swarm_envs.policies.learned import (
    MLPPolicy,
    PolicyFileError,
    available_policies,
    load_policy,
)

__all__ = [
    "AdvectionDiffusionLaw",
    "AnalyticLaw",
    "DeepSetsPolicy",
    "DensityDiffusionLaw",
    "DensityDriftLaw",
    "DensityFeedbackLaw",
    "DiffusionLaw",
    "FeedbackLaw",
    "GraphDiffusionLaw",
    "KinematicLaw",
    "LangevinLaw",
    "MLPPolicy",
    "PolicyFileError",
    "ReactionLaw",
    "SpeedLaw",
    "TumbleLaw",
    "available_policies",
    "load_policy",
]
