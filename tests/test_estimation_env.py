"""The observer's Gymnasium env and the reference observer policies (issue 4)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import swarm_envs  # noqa: F401 - registers the ids
from swarm_envs.core import CellGrid, as_field
from swarm_envs.envs.field_estimation import FieldEstimationEnv
from swarm_envs.estimation import estimation_error, observer_policy

ENV_ID = "swarm_envs/FieldEstimation-v0"
# Small and quick: a short phase 1 with a coarse step.
QUICK = dict(n_agents=300, t1=0.05, dt=2e-3, n_snapshots=10)


def run_episode(env, policy, seed):
    obs, info = env.reset(seed=seed)
    rewards, observations = [], [obs]
    done = False
    while not done:
        obs, reward, done, truncated, info = env.step(policy(obs))
        assert not truncated
        rewards.append(reward)
        observations.append(obs)
    return np.array(observations), rewards, info


@pytest.mark.parametrize("kw", [{}, {"dim": 2, "field": "gaussian_mixture"}])
def test_gymnasium_checker_with_warnings_as_errors(kw):
    env = gym.make(ENV_ID, **QUICK, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_stable_baselines3_checker():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(ENV_ID, **QUICK).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env)
    # The only advice is SB3's preference for [−1, 1] actions; cell probabilities
    # in [0, 1] follow Gymnasium's advice instead.
    assert all("symmetric and normalized" in str(w.message) for w in caught)


def test_spaces_and_episode_structure():
    env = gym.make(ENV_ID, **QUICK, cell_width=0.1, grid=20)
    base = env.unwrapped
    assert env.observation_space.shape == (4,) and env.action_space.shape == (20,)
    uniform = np.full(20, 0.05, dtype=np.float32)
    obs, rewards, info = run_episode(env, lambda o: uniform, seed=0)
    assert len(rewards) == 11 and rewards[:-1] == [0.0] * 10
    np.testing.assert_allclose(obs[:-1, -1], base.times, rtol=1e-6)
    assert all(env.observation_space.contains(o) for o in obs)
    assert isinstance(rewards[-1], float)
    want = estimation_error(uniform, base.field, base.grid)
    assert rewards[-1] == pytest.approx(-want, rel=1e-6)
    assert info["relative_l2_error"] == pytest.approx(
        estimation_error(uniform, base.field, base.grid, relative=True), rel=1e-6
    )
    # The record holds what was observed.
    rec = base.count_record()
    np.testing.assert_allclose(rec.fractions, obs[:-1, :-1], atol=1e-7)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(uniform)


def test_same_seed_same_episode():
    env = gym.make(ENV_ID, **QUICK)
    a = run_episode(env, lambda o: env.action_space.sample(), seed=5)[0]
    b = run_episode(env, lambda o: env.action_space.sample(), seed=5)[0]
    c = run_episode(env, lambda o: env.action_space.sample(), seed=6)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_estimate_is_clipped_and_normalised_and_checked():
    env = FieldEstimationEnv(**QUICK, grid=10)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="one probability per reconstruction cell"):
        env.step(np.ones(9))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(10, np.nan))
    for _ in range(10):
        env.step(np.zeros(10))
    # Out of range → clipped to 1 everywhere → normalised: the uniform estimate.
    *_, info = env.step(np.full(10, 7.0))
    uniform = estimation_error(np.full(10, 0.1), env.field, env.grid)
    assert info["l2_error"] == pytest.approx(uniform)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"observed": (0.7, 1.3)}, "outside the domain"),
        ({"cell_width": 0.07}, "does not partition"),
        ({"n_agents": 0}, "n_agents"),
        ({"t1": 1.0, "t2": 0.5}, "t2"),
        ({"diffusivity": -1.0}, "diffusivity"),
        ({"init": "ring"}, "init"),
        ({"field": "nope"}, "unknown field preset"),
        ({"render_mode": "ascii"}, "render_mode"),
    ],
)
def test_bad_env_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        FieldEstimationEnv(**{**QUICK, **kw})


@pytest.mark.parametrize("method", ["spectral", "adjoint"])
def test_observer_policies_estimate_the_field(method):
    kw = dict(n_agents=5000, t1=0.3, dt=5e-4, n_snapshots=20, init="gaussian")
    env = gym.make(ENV_ID, field="quadratic", cell_width=0.1, **kw)
    policy = observer_policy(env, method=method)
    *_, info = run_episode(env, policy, seed=3)
    base = env.unwrapped
    uniform = estimation_error(np.full(50, 0.02), base.field, base.grid, relative=True)
    # Uniform guess: 0.66. Measured over seeds 3–8: 0.08–0.16 (spectral, L-curve)
    # and 0.07–0.09 (adjoint, λ = 0.1).
    assert info["relative_l2_error"] < 0.25
    assert info["relative_l2_error"] < 0.4 * uniform
    assert policy.result is not None and policy.result.method == method
    # A second episode starts afresh (recognised from the time T1).
    run_episode(env, policy, seed=4)
    assert policy.result is not None


def test_policy_in_2d_and_its_checks():
    env = gym.make(ENV_ID, dim=2, field="sin", **QUICK)
    policy = observer_policy(env)
    _, _, info = run_episode(env, policy, seed=0)
    assert np.isfinite(info["l2_error"])
    with pytest.raises(ValueError, match="1-D only"):
        observer_policy(env, method="adjoint")
    with pytest.raises(ValueError, match="method"):
        observer_policy(env, method="kalman")
    # Skipping observations is caught at the end.
    obs, _ = env.reset(seed=1)
    policy(obs)
    for _ in range(10):
        obs, *_ = env.step(env.action_space.sample())
    with pytest.raises(ValueError, match="missed snapshots"):
        policy(obs)


@pytest.mark.parametrize("dim", [1, 2])
def test_rgb_array_render(dim):
    env = gym.make(ENV_ID, render_mode="rgb_array", dim=dim, **QUICK)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something is drawn
    env.close()


def test_field_object_and_observed_box():
    f = as_field("sin", dim=2)
    env = FieldEstimationEnv(
        field=f,
        observed=((0.5, 0.0), (1.0, 0.5)),
        cell_width=0.25,
        grid=(8, 4),
        **QUICK,
    )
    assert env.dim == 2 and env.cells.shape == (2, 2)
    assert env.grid == CellGrid(f.domain, (8, 4))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5,) and env.positions.shape == (300, 2)


def test_pickled_env_continues_the_same_episode():
    import pickle

    env = FieldEstimationEnv(**QUICK)
    env.reset(seed=0)
    env.step(np.zeros(50))
    copy = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(env.step(np.zeros(50))[0], copy.step(np.zeros(50))[0])
