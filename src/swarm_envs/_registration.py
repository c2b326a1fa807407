"""Gymnasium registrations (imported by ``import swarm_envs``)."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry


def register_envs() -> None:
    """Register the package's Gymnasium ids (idempotent)."""
    specs = {
        "swarm_envs/Coverage-v0": {
            "entry_point": "swarm_envs.envs.coverage:CoverageEnv",
            "vector_entry_point": "swarm_envs.envs.coverage:CoverageVectorEnv",
        },
        "swarm_envs/FieldEstimation-v0": {
            "entry_point": "swarm_envs.envs.field_estimation:FieldEstimationEnv",
        },
        "swarm_envs/GraphCoverage-v0": {
            "entry_point": "swarm_envs.envs.graph_coverage:GraphCoverageEnv",
        },
    }
    for env_id, kw in specs.items():
        if env_id not in registry:
            register(id=env_id, **kw)
