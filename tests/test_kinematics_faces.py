"""The kinematic models through every face, unchanged (a smoke test per face).

Each face builds Coverage-v2 with ``dynamics="unicycle"`` (and the model's default
controls), resets, steps with SpeedLaw's actions or random ones, and shows the
state's heading; the shapes are the model's, the observations in their space.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import coverage_v2
from swarm_envs.policies import SpeedLaw
from swarm_envs.wrappers import AgentVecEnv

KW = {
    "n_agents": 50,
    "dynamics": "unicycle",
    "observations": ("field", "heading", "wall_contact"),
    "max_steps": 4,
}
#: The faces without an env id take the v2 engine by its streams.
ENGINE = {**KW, "streams": "engine"}


def _check_unwrapped(u):
    assert u.max_steps == 4 and u.dt > 0
    assert u.domain.contains(np.asarray(u.positions).reshape(-1, 2)).all()


def face_gym():
    env = gym.make("swarm_envs/Coverage-v2", **KW)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (50, 4) and env.action_space.shape == (50, 2)
    law = SpeedLaw.for_env(env)
    for _ in range(3):
        obs, _, _, _, info = env.step(law(obs))
        assert env.observation_space.contains(obs) and info["distance"] > 0
    _check_unwrapped(env.unwrapped)
    task = env.unwrapped.task
    h = task.headings()
    assert h.shape == (50, 2) and h.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(obs[:, 1:3], h)


def face_vector():
    env = gym.make_vec("swarm_envs/Coverage-v2", num_envs=3, **KW)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (3, 50, 4)
    law = SpeedLaw.for_env(env)
    for _ in range(5):  # (past max_steps: an autoreset)
        act = law(obs)
        assert act.shape == (3, 50, 2)
        obs, *_ = env.step(act)
    assert np.asarray(env.positions).shape == (3, 50, 2)
    _check_unwrapped(env.unwrapped)


def face_parallel():
    env = coverage_v2.parallel_env(**KW)
    obs, _ = env.reset(seed=2)
    law = SpeedLaw.for_env(env)
    for _ in range(3):
        obs, *_ = env.step(law.act(obs))
    assert len(obs) == 50 and all(o.shape == (4,) for o in obs.values())
    _check_unwrapped(env.unwrapped)


def face_aec():
    env = coverage_v2.env(**KW)
    env.reset(seed=3)
    for agent in env.agent_iter(150):
        _, _, term, trunc, _ = env.last()
        env.step(None if term or trunc else env.action_space(agent).sample())
    _check_unwrapped(env.unwrapped)


def face_agent_vec():
    env = AgentVecEnv(2, **ENGINE)
    obs = env.reset()
    assert obs.shape == (100, 4)
    law = SpeedLaw.for_env(env)
    for _ in range(3):
        obs, rew, *_ = env.step(law(obs))
        assert rew.shape == (100,)
    assert np.abs(law(obs)).max() <= 1.0  # (normalised actions)


def face_torchrl():
    pytest.importorskip("torchrl")
    from swarm_envs.torchrl import make_env

    env = make_env(num_envs=2, **ENGINE)
    td = env.rollout(3)
    assert td["next", "agents", "observation"].shape[-2:] == (50, 4)


def face_benchmarl():
    pytest.importorskip("benchmarl")
    from swarm_envs.benchmarl import SwarmTask

    task = SwarmTask.COVERAGE.get_from_yaml()
    task.config.update(
        **{k: list(v) if isinstance(v, tuple) else v for k, v in ENGINE.items()}
    )
    task.config["controls"] = ["speed", "turn"]
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    td = env.rollout(3)
    assert td["next", "agents", "reward"].shape[:3] == (2, 3, 50)


def face_rllib_slots():
    from swarm_envs.wrappers.agent_slot_vector_env import AgentSlotVectorEnv

    env = AgentSlotVectorEnv(2, **ENGINE)
    obs, _ = env.reset(seed=4)
    assert obs.shape == (100, 4) and env.single_action_space.shape == (2,)
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)


FACES = [
    face_gym,
    face_vector,
    face_parallel,
    face_aec,
    face_agent_vec,
    face_torchrl,
    face_benchmarl,
    face_rllib_slots,
]


@pytest.mark.parametrize("face", FACES, ids=[f.__name__ for f in FACES])
def test_unicycle_on_every_face(face):
    face()


def test_unicycle_frames_draw_headings():
    env = gym.make("swarm_envs/Coverage-v2", render_mode="rgb_array", **KW)
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.dtype == np.uint8
    plain = gym.make(
        "swarm_envs/Coverage-v2", render_mode="rgb_array", n_agents=50, max_steps=4
    )
    plain.reset(seed=0)
    assert env.unwrapped.task.headings() is not None
    assert plain.unwrapped.task.headings() is None
