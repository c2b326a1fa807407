"""The coverage env faces pass the ecosystem's own checkers unmodified."""

import types
import warnings

import gymnasium as gym
import matplotlib
import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)
from pettingzoo.test.state_test import state_test

import swarm_envs  # noqa: F401
from swarm_envs import coverage_v0
from swarm_envs.envs.coverage import CoverageEnv, CoverageVectorEnv

matplotlib.use("Agg")

SMALL = {"n_agents": 12, "max_steps": 30}


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"observations": ("field", "gradient", "state", "time")},
        {"dim": 1, "controls": ("switching", "diffusion")},
        {"dim": 3, "reward": "difference", "observations": ("time", "field")},
    ],
)
def test_parallel_api(kw):
    parallel_api_test(coverage_v0.parallel_env(**SMALL, **kw), num_cycles=40)


def test_parallel_api_sets_max_cycles():
    env = coverage_v0.parallel_env(**SMALL)
    parallel_api_test(env, num_cycles=7)
    assert env.max_steps == 7  # PettingZoo's checker sets max_cycles: it is honoured


@pytest.mark.parametrize("kw", [{}, {"observations": ("gradient", "state")}])
def test_aec_api(kw):
    with warnings.catch_warnings():
        # A one-number observation (the default, F) is legitimate here, and so is
        # an all-zero one (a passive agent where the clipped field is flat: ∇F = 0).
        warnings.filterwarnings("ignore", "Observation is a single number")
        warnings.filterwarnings("ignore", "Observation numpy array is all zeros")
        api_test(coverage_v0.env(**SMALL, **kw), num_cycles=40)


def test_upstream_seed_tests():
    parallel_seed_test(lambda: coverage_v0.parallel_env(n_agents=8, max_steps=20))
    seed_test(lambda: coverage_v0.env(n_agents=8, max_steps=20))


def test_state_api():
    par = coverage_v0.parallel_env(**SMALL)
    par.reset(seed=0)
    assert par.state() in par.state_space
    state_test(coverage_v0.env(**SMALL), par)


def test_render_test():
    render_test(
        lambda render_mode=None: coverage_v0.env(n_agents=8, render_mode=render_mode)
    )


def test_max_cycles():
    mod = types.SimpleNamespace(
        parallel_env=lambda **kw: coverage_v0.parallel_env(n_agents=6, **kw),
        env=lambda **kw: coverage_v0.env(n_agents=6, **kw),
    )
    max_cycles_test(mod)


def test_truncation_at_max_steps_for_all_agents():
    env = coverage_v0.parallel_env(n_agents=5, max_steps=4)
    env.reset(seed=0)
    for step in range(1, 5):
        acts = {a: env.action_space(a).sample() for a in env.agents}
        _, _, term, trunc, _ = env.step(acts)
        assert not any(term.values())
        assert all(trunc.values()) == (step == 4)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset()
    assert env.agents == env.possible_agents


def test_gymnasium_check_env_warnings_as_errors():
    from gymnasium.utils.env_checker import check_env

    for kw in ({}, {"observations": ("field", "gradient", "time"), "dim": 1}):
        env = gym.make("swarm_envs/Coverage-v0", **SMALL, **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped)


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("swarm_envs/Coverage-v0", **SMALL).unwrapped
    with warnings.catch_warnings():
        # SB3 recommends a flat observation and a [-1, 1] action box: advice, not errors.
        warnings.filterwarnings("ignore", ".*unconventional shape.*")
        warnings.filterwarnings("ignore", ".*symmetric and normalized Box action.*")
        check_env(env)


def test_make_without_import_and_make_vec_is_native():
    env = gym.make("swarm_envs:swarm_envs/Coverage-v0", **SMALL)
    assert isinstance(env.unwrapped, CoverageEnv)
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=3, **SMALL)
    assert isinstance(vec, CoverageVectorEnv)
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, info = vec.reset(seed=0)
    assert obs.shape == (3, 12, 1) and obs in vec.observation_space
    assert vec.action_space.shape == (3, 12, 4)
    assert info["distance"].shape == (3,) and info["_distance"].all()


def test_vector_next_step_autoreset():
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, n_agents=10, max_steps=3)
    vec.reset(seed=1)
    for step in range(3):
        obs, rew, term, trunc, info = vec.step(vec.action_space.sample())
        assert obs in vec.observation_space
        assert trunc.all() == (step == 2) and not term.any()
        assert np.all(rew == -info["distance"])
    # The step after the truncation resets: reward 0, fresh Gaussian start, t = 0.
    _, rew, term, trunc, info = vec.step(vec.action_space.sample())
    assert np.all(rew == 0) and not trunc.any() and not term.any()
    assert (vec.unwrapped.task.steps == 0).all()
    _obs, rew, *_ = vec.step(vec.action_space.sample())
    assert (vec.unwrapped.task.steps == 1).all() and np.all(rew < 0)


def test_pettingzoo_registry():
    par = pettingzoo.make(
        "parallel", "swarm_envs/coverage-v0", n_agents=5, max_cycles=3
    )
    assert par.max_steps == 3 and par.metadata["name"] == "coverage_v0"
    aec = pettingzoo.make("aec", "swarm_envs/coverage-v0", n_agents=5)
    aec.reset(seed=0)
    assert aec.num_agents == 5


def test_supersuit_vec_wrapping():
    import supersuit as ss

    venv = ss.pettingzoo_env_to_vec_env_v1(
        coverage_v0.parallel_env(n_agents=6, max_steps=3)
    )
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (6, 1)
    for step in range(4):
        acts = np.stack([venv.action_space.sample() for _ in range(6)])
        obs, rew, _term, trunc, infos = venv.step(acts)
        assert obs.shape == (6, 1) and rew.shape == (6,)
        assert bool(trunc.all()) == (step == 2)
        if step == 2:  # SuperSuit writes each agent's final observation into its info
            finals = {float(i["terminal_observation"][0]) for i in infos}
            assert len(finals) > 1  # distinct per agent: the info dicts are not shared
            assert "distance" in infos[0] and "floor" in infos[0]
    concat = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(
            coverage_v0.parallel_env(n_agents=4, max_steps=3)
        ),
        2,
        num_cpus=0,
    )
    obs, _ = concat.reset(seed=0)
    assert obs.shape == (8, 1)
    concat.close()
