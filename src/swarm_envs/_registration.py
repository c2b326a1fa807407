"""Gymnasium registrations (imported by ``import swarm_envs``)."""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import register, registry


def register_envs() -> None:
    """Register the package's Gymnasium ids (idempotent)."""
    # Values are register()'s keywords (entry points, and kwargs for the versions).
    specs: dict[str, dict[str, Any]] = {
        "swarm_envs/Coverage-v0": {
            "entry_point": "swarm_envs.envs.coverage:CoverageEnv",
            "vector_entry_point": "swarm_envs.envs.coverage:CoverageVectorEnv",
        },
        "swarm_envs/FieldEstimation-v0": {
            "entry_point": "swarm_envs.envs.field_estimation:FieldEstimationEnv",
        },
        "swarm_envs/FieldIdentification-v0": {
            "entry_point": "swarm_envs.envs.field_identification:FieldIdentificationEnv",
        },
        "swarm_envs/GraphCoverage-v0": {
            "entry_point": "swarm_envs.envs.graph_coverage:GraphCoverageEnv",
            "vector_entry_point": (
                "swarm_envs.envs.graph_coverage:GraphCoverageVectorEnv"
            ),
        },
        # v1: faithful defaults at every N (docs/defaults.md). The old ids keep the
        # old behaviour; `version` picks the config defaults of the id.
        "swarm_envs/Coverage-v1": {
            "entry_point": "swarm_envs.envs.coverage:CoverageEnv",
            "vector_entry_point": "swarm_envs.envs.coverage:CoverageVectorEnv",
            "kwargs": {"version": 1},
        },
        # v2: the stepping engine's own random streams (trajectories depend on the
        # config and seed only) and the per-agent difference reward by default.
        "swarm_envs/Coverage-v2": {
            "entry_point": "swarm_envs.envs.coverage:CoverageEnv",
            "vector_entry_point": "swarm_envs.envs.coverage:CoverageVectorEnv",
            "kwargs": {"version": 2},
        },
        "swarm_envs/GraphCoverage-v1": {
            "entry_point": "swarm_envs.envs.graph_coverage:GraphCoverageEnv",
            "vector_entry_point": (
                "swarm_envs.envs.graph_coverage:GraphCoverageVectorEnv"
            ),
            "kwargs": {"version": 1},
        },
    }
    for env_id, kw in specs.items():
        if env_id not in registry:
            # order_enforce=False: the faces check the episode state themselves
            # (ResetNeeded, EpisodeOver: the same errors on every face), where
            # Gymnasium's OrderEnforcing wrapper would raise its own ResetNeeded
            # first, which is not a ValueError.
            register(id=env_id, order_enforce=False, **kw)
    _register_pettingzoo()


def _register_pettingzoo() -> None:
    """PettingZoo ≥ 1.25 ids: ``pettingzoo.make("parallel", "swarm_envs/coverage-v0")``."""
    try:
        from pettingzoo import aec_registry, parallel_registry
        from pettingzoo import register as pz_register
    except ImportError:  # PettingZoo without a registry: nothing to register
        return
    for env_id, module in (
        ("swarm_envs/coverage-v0", "swarm_envs.coverage_v0"),
        ("swarm_envs/coverage-v1", "swarm_envs.coverage_v1"),
        ("swarm_envs/coverage-v2", "swarm_envs.coverage_v2"),
        ("swarm_envs/graph_coverage-v0", "swarm_envs.graph_coverage_v0"),
    ):
        if env_id not in aec_registry:
            pz_register("aec", env_id, entry_point=f"{module}:env")
        if env_id not in parallel_registry:
            pz_register("parallel", env_id, entry_point=f"{module}:parallel_env")
