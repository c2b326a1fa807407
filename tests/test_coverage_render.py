"""Frames: agents over the field, passive agents coloured, the distance so far."""

import warnings

import gymnasium as gym
import matplotlib
import numpy as np
import pytest

import swarm_envs  # noqa: F401
from swarm_envs import coverage_v0
from swarm_envs.core import as_field
from swarm_envs.render import SwarmRenderer, render_swarm

matplotlib.use("Agg")


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_rgb_frames_change_as_the_swarm_moves(dim):
    env = coverage_v0.parallel_env(n_agents=300, dim=dim, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for _ in range(20):
        env.step({a: env.action_space(a).high for a in env.agents})
    second = env.render()
    assert second.shape == first.shape
    assert np.abs(second.astype(int) - first).sum() > 0
    env.close()


def test_passive_agents_are_drawn_in_their_colour():
    field = as_field("constant", dim=2)
    x = np.random.default_rng(0).random((400, 2))
    red = np.array([0xE4, 0x57, 0x2E])

    def reddish(frame):
        return int((np.abs(frame.astype(int) - red).sum(-1) < 60).sum())

    all_active = render_swarm(field, x, np.ones(400, bool))
    all_passive = render_swarm(field, x, np.zeros(400, bool))
    assert reddish(all_passive) > reddish(all_active) + 200


def test_human_mode_returns_none_and_renders_in_step():
    env = gym.make("swarm_envs/Coverage-v0", n_agents=50, render_mode="human")
    env.reset(seed=0)
    assert env.render() is None
    env.step(env.action_space.sample())
    renderer = env.unwrapped._renderer
    assert renderer is not None and renderer.render_mode == "human"
    assert len(env.unwrapped.task.history[0]) == 2  # distance at reset and after 1 step
    env.close()
    env.close()


def test_render_without_mode_warns():
    env = coverage_v0.parallel_env(n_agents=5)
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert env.render() is None
    assert any("render_mode" in str(x.message) for x in w)


def test_renderer_checks_input():
    r = SwarmRenderer(as_field("case1"))
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        r.draw(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="active"):
        r.draw(np.zeros((5, 2)), np.ones(4, bool))
    with pytest.raises(ValueError, match="render_mode"):
        SwarmRenderer(as_field("case1"), "ansi")
