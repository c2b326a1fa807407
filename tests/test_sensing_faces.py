"""The sensing observations through the client integrations (TorchRL, BenchMARL, RLlib).

The Gymnasium, VectorEnv, PettingZoo and AgentVecEnv faces are in test_sensing.py;
here the batched TorchRL env, BenchMARL's task and the RLlib agent-slot env build
Coverage-v2 with the density and neighbour observations, and the neighbour columns
come back as a tensor of offsets and its mask.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarm_envs.core.sensing import neighbour_blocks

K = 4
KW = {
    "n_agents": 40,
    "observations": ("field", "density", "neighbours"),
    "k_neighbours": K,
    "sensing_radius": 0.2,
    "max_steps": 4,
    "streams": "engine",
}
WIDTH = 1 + 1 + K * 3  # field, density, k blocks of (offset (2), mask)


def _check_blocks(obs: np.ndarray, layout, r: float) -> None:
    offsets, mask = neighbour_blocks(obs, layout, 2)
    assert offsets.shape == (*obs.shape[:-1], K, 2) and mask.shape[-1] == K
    dist = np.linalg.norm(offsets, axis=-1)
    assert mask.any()  # 40 agents, radius 0.2: some have neighbours
    assert (dist[mask] <= r + 1e-6).all() and (dist[~mask] == 0).all()


def test_torchrl_neighbours_as_a_tensor_with_its_mask():
    pytest.importorskip("torchrl")
    import torch

    from swarm_envs.torchrl import make_env

    env = make_env(num_envs=2, **KW)
    td = env.rollout(3)
    obs = td["next", "agents", "observation"]
    assert obs.shape[-2:] == (40, WIDTH)
    layout = env.task.obs_layout
    offsets, mask = (
        torch.as_tensor(a) for a in neighbour_blocks(obs.numpy(), layout, 2)
    )
    assert offsets.shape == (*obs.shape[:-1], K, 2) and mask.dtype == torch.bool
    _check_blocks(obs.numpy(), layout, 0.2)


def test_benchmarl_task_with_sensing_observations():
    pytest.importorskip("benchmarl")
    from swarm_envs.benchmarl import SwarmTask

    task = SwarmTask.COVERAGE.get_from_yaml()
    task.config.update(
        **{k: list(v) if isinstance(v, tuple) else v for k, v in KW.items()}
    )
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    td = env.rollout(3)
    assert td["next", "agents", "observation"].shape[:3] == (2, 3, 40)
    assert td["next", "agents", "observation"].shape[-1] >= WIDTH


def test_rllib_agent_slots_with_sensing_observations():
    from swarm_envs.wrappers.agent_slot_vector_env import AgentSlotVectorEnv

    env = AgentSlotVectorEnv(2, **KW)
    obs, _ = env.reset(seed=4)
    assert obs.shape == (80, WIDTH)
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    _check_blocks(obs, env.task.obs_layout, 0.2)
