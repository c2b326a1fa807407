"""The agent-slot Gymnasium VectorEnv and swarm_envs.rllib's ray-free parts.

These run in the main venv (no ray); the RLlib tests proper live in tests_rllib/ and
run in .venv-rllib (`make test-rllib`).
"""

import subprocess
import sys

import numpy as np
import pytest

from swarm_envs.envs.coverage import CoverageVectorEnv
from swarm_envs.policies import DiffusionLaw
from swarm_envs.wrappers.agent_slot_vector_env import AgentSlotVectorEnv

KW = dict(n_agents=200, controls=("diffusion", "switching"), max_steps=4)


def test_spaces_and_shapes():
    env = AgentSlotVectorEnv(3, **KW)
    assert env.num_envs == 600
    assert env.single_action_space.shape == (2,)
    assert env.single_observation_space.shape == (1,)
    assert env.action_space.shape == (600, 2)
    obs, infos = env.reset(seed=1)
    assert obs.shape == (600, 1) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert infos["distance"].shape == (600,) and infos["_distance"].all()
    obs, rew, term, trunc, infos = env.step(env.action_space.sample())
    assert rew.shape == term.shape == trunc.shape == (600,)
    assert rew.dtype == np.float32 and not term.any() and not trunc.any()
    assert env.observation_space.contains(obs)
    # slot b·N + i reports its own swarm's distance
    np.testing.assert_array_equal(infos["distance"], np.repeat(env.distance, 200))


def test_matches_vector_env_with_difference_rewards():
    """Same seed and (physical) actions: same trajectory; slot rewards = agent rewards."""
    slots = AgentSlotVectorEnv(2, **KW)  # Coverage-v2's defaults
    ref = CoverageVectorEnv(2, version=2, reward="difference", **KW)
    o1, _ = slots.reset(seed=5)
    o2, _ = ref.reset(seed=5)
    np.testing.assert_array_equal(o1, o2.reshape(-1, 1))
    rng = np.random.default_rng(0)
    for _ in range(3):
        u = rng.uniform(-1, 1, size=(400, 2)).astype(np.float32)
        o1, r1, _, _, _ = slots.step(u)
        o2, _, _, _, info = ref.step(slots.physical_actions(u).reshape(2, 200, 2))
        np.testing.assert_allclose(slots.positions, ref.positions, atol=1e-6)
        np.testing.assert_array_equal(o1, o2.reshape(-1, 1))
        np.testing.assert_allclose(r1, info["agent_rewards"].reshape(-1), atol=1e-6)


def test_version_0_keeps_the_old_defaults():
    """version=0: Coverage-v0's settings (with the difference reward, as before)."""
    old = AgentSlotVectorEnv(2, version=0, **KW)
    ref = CoverageVectorEnv(2, reward="difference", **KW)  # Coverage-v0
    assert old.task.config == ref.task.config
    assert AgentSlotVectorEnv(1).task.config.streams == "engine"
    o1, _ = old.reset(seed=5)
    o2, _ = ref.reset(seed=5)
    u = np.random.default_rng(0).uniform(-1, 1, size=(400, 2)).astype(np.float32)
    o1, r1, *_ = old.step(u)
    o2, _, _, _, info = ref.step(old.physical_actions(u).reshape(2, 200, 2))
    np.testing.assert_array_equal(o1, o2.reshape(-1, 1))
    np.testing.assert_allclose(r1, info["agent_rewards"].reshape(-1), atol=1e-6)


def test_shared_reward_is_repeated_per_slot():
    env = AgentSlotVectorEnv(2, reward="distance", **KW)
    env.reset(seed=0)
    _, rew, *_ = env.step(np.zeros((400, 2), np.float32))
    expected = np.broadcast_to(-env.distance[:, None], (2, 200))
    np.testing.assert_allclose(rew.reshape(2, 200), expected, rtol=1e-6)


def test_next_step_autoreset():
    env = AgentSlotVectorEnv(2, **KW)
    env.reset(seed=0)
    act = np.zeros((400, 2), np.float32)
    for t in range(4):
        _, _, _, trunc, _ = env.step(act)
        assert trunc.all() == (t == 3) and trunc.any() == (t == 3)
    moved = env.positions
    obs, rew, term, trunc, _ = env.step(np.full((400, 2), np.nan, np.float32))
    assert not trunc.any() and not term.any()
    np.testing.assert_array_equal(rew, 0.0)  # the reset step: actions ignored
    assert not np.allclose(env.positions, moved)
    assert env.observation_space.contains(obs)
    _, _, _, trunc, _ = env.step(act)
    assert not trunc.any()


def test_bad_input():
    env = AgentSlotVectorEnv(2, **KW)
    env.reset(seed=0)
    act = np.zeros((400, 2), np.float32)
    act[237, 1] = np.inf
    with pytest.raises(ValueError, match=r"slot 237 \(agent 37 of swarm 1\)"):
        env.step(act)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((200, 2), np.float32))
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=[1, 2])
    with pytest.raises(TypeError):
        AgentSlotVectorEnv(1, n_agnets=10)
    with pytest.raises(ValueError, match="reward"):
        AgentSlotVectorEnv(1, reward="shared")
    with pytest.raises(ValueError, match="render_mode"):
        AgentSlotVectorEnv(1, render_mode="human")


def test_law_emits_normalised_actions_and_converges():
    env = AgentSlotVectorEnv(2, n_agents=1000, controls=("diffusion",), max_steps=600)
    law = DiffusionLaw.for_env(env)
    obs, _ = env.reset(seed=3)
    start = env.distance.copy()
    a = law(obs)
    assert a.shape == (2000, 1) and a.min() >= -1 and a.max() <= 1
    np.testing.assert_allclose(
        env.physical_actions(a)[:, 0], law.c / np.sqrt(obs[:, 0]), rtol=1e-5
    )
    for _ in range(300):
        obs, *_ = env.step(law(obs))
    assert (env.distance < 0.5 * start).all()


def test_slot_infos_off():
    env = AgentSlotVectorEnv(1, slot_infos=False, **KW)
    assert env.reset(seed=0)[1] == {}
    assert env.step(np.zeros((200, 2), np.float32))[4] == {}


def test_rllib_module_imports_without_ray():
    code = (
        "import sys, swarm_envs, swarm_envs.rllib as r; "
        "assert 'ray' not in sys.modules; print(r.AGENT_SLOT_ENV)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_creator_and_feature_map():
    from swarm_envs import rllib

    with pytest.raises(ValueError, match="vector_entry_point"):
        rllib.make_agent_slot_env({"n_agents": 100})
    with pytest.raises(ValueError, match="multiple of n_agents"):
        rllib.make_agent_slot_env({"n_agents": 100, "num_envs": 150})
    env = rllib.make_agent_slot_env(
        {"n_agents": 100, "num_envs": 300, "features": "log", "normalize_obs": True}
    )
    assert env.num_envs == 300 and env.unwrapped.n_swarms == 3
    obs, _ = env.reset(seed=0)
    assert env.single_observation_space.low.tolist() == [-1.0]
    assert env.observation_space.contains(obs)
    raw = env.unwrapped.task.observe().reshape(-1, 1)
    lo, hi = (
        np.log(env.unwrapped.single_observation_space.low),
        np.log(env.unwrapped.single_observation_space.high),
    )
    np.testing.assert_allclose(obs, 2 * (np.log(raw) - lo) / (hi - lo) - 1, atol=1e-5)
    with pytest.raises(ValueError, match="features"):
        rllib.feature_map(env.unwrapped, "sqrt")
    grad = AgentSlotVectorEnv(1, n_agents=50, observations=("field", "gradient"))
    mean, std, space = rllib.feature_map(grad, "log", True)
    assert space.shape == (3,) and mean.shape == std.shape == (3,)
    o, _ = grad.reset(seed=0)
    from swarm_envs.policies.learned import log_features

    z = (log_features(o, grad.observations, grad.dim) - mean) / std
    assert np.abs(z).max() <= 1 + 1e-9
