"""Policies: the paper's analytic laws, and learned policies as numpy-only networks."""

from swarm_envs.policies.graph_laws import GraphDiffusionLaw
from swarm_envs.policies.laws import (
    AdvectionDiffusionLaw,
    AnalyticLaw,
    DiffusionLaw,
    ReactionLaw,
)

__all__ = [
    "AdvectionDiffusionLaw",
    "AnalyticLaw",
    "DiffusionLaw",
    "GraphDiffusionLaw",
    "ReactionLaw",
]
