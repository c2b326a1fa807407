"""PPO from stable-baselines3 trains on AgentVecEnv (one slot per agent) without error."""

import numpy as np
import pytest

from swarm_envs.wrappers import AgentVecEnv


@pytest.mark.slow
def test_ppo_trains_on_agent_vec_env():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    env = AgentVecEnv(
        2,
        n_agents=100,
        field="sin",
        dim=1,
        controls=("diffusion",),
        d_max=0.05,
        dt=1.0,
        max_steps=8,
    )
    venv = VecMonitor(env)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=8,
        batch_size=400,
        n_epochs=2,
        policy_kwargs={"net_arch": [16, 16]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=4 * 200 * 8)  # 4 rollouts of 8 steps × 200 slots
    assert model.num_timesteps >= 6400
    # Episodes ended (truncation at 8 steps) and were recorded by the monitor.
    assert len(model.ep_info_buffer) > 0
    assert all(np.isfinite(ep["r"]) for ep in model.ep_info_buffer)
    obs = venv.reset()
    act, _ = model.predict(obs, deterministic=True)
    assert act.shape == (200, 1) and np.all(np.abs(act) <= 1)
    venv.close()
