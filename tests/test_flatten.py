"""``gymnasium.make(id, flatten=True)``: 1-D spaces, the same numbers, stock wrappers."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import swarm_envs  # noqa: F401
from swarm_envs import coverage_v0, coverage_v1, coverage_v2

IDS = ["swarm_envs/Coverage-v0", "swarm_envs/Coverage-v1", "swarm_envs/Coverage-v2"]
N = 30


@pytest.mark.parametrize("env_id", IDS)
def test_flat_spaces_hold_the_raveled_bounds(env_id):
    env = gym.make(env_id, n_agents=N)
    flat = gym.make(env_id, n_agents=N, flatten=True)
    for a, b in (
        (env.observation_space, flat.observation_space),
        (env.action_space, flat.action_space),
    ):
        assert b.shape == (int(np.prod(a.shape)),) and b.dtype == np.float32
        assert np.array_equal(b.low, a.low.ravel())
        assert np.array_equal(b.high, a.high.ravel())
    assert flat.unwrapped.flatten is True and env.unwrapped.flatten is False


@pytest.mark.parametrize("env_id", IDS)
def test_the_same_trajectory_with_and_without_flatten(env_id):
    env = gym.make(env_id, n_agents=N, max_steps=6)
    flat = gym.make(env_id, n_agents=N, max_steps=6, flatten=True)
    o, info = env.reset(seed=5)
    of, info_f = flat.reset(seed=5)
    assert np.array_equal(of, o.reshape(-1)) and info["distance"] == info_f["distance"]
    rng = np.random.default_rng(0)
    m = env.action_space.shape[1]
    for _ in range(6):
        a = rng.uniform(-1, 2, size=(N, m)).astype(np.float32)  # some clipped
        o, r, term, trunc, info = env.step(a)
        of, rf, term_f, trunc_f, info_f = flat.step(a.reshape(-1))
        assert np.array_equal(of, o.reshape(-1))
        assert of.shape == flat.observation_space.shape
        assert (r, term, trunc) == (rf, term_f, trunc_f)
        assert info["distance"] == info_f["distance"]
    assert trunc_f
    assert np.array_equal(env.unwrapped.positions, flat.unwrapped.positions)


def test_graph_coverage_flattens_too():
    env = gym.make("swarm_envs/GraphCoverage-v1", n_agents=N)
    flat = gym.make("swarm_envs/GraphCoverage-v1", n_agents=N, flatten=True)
    o, _ = env.reset(seed=1)
    of, _ = flat.reset(seed=1)
    assert np.array_equal(of, o.reshape(-1))
    a = env.action_space.sample()
    assert np.array_equal(flat.step(a.reshape(-1))[0], env.step(a)[0].reshape(-1))


def test_bad_flat_actions_raise_the_same_errors_and_change_nothing():
    env = gym.make(IDS[2], n_agents=N)
    flat = gym.make(IDS[2], n_agents=N, flatten=True)
    env.reset(seed=0)
    flat.reset(seed=0)
    before = flat.unwrapped.positions
    m = env.action_space.shape[1]
    with pytest.raises(ValueError, match=rf"shape \({N * m},\) \(flattened"):
        flat.step(np.zeros(N * m - 1, np.float32))
    with pytest.raises(ValueError, match="flattened"):
        flat.step(np.zeros((N, m), np.float32))  # the unflattened shape
    bad = np.zeros((N, m), np.float32)
    bad[3, 0] = np.nan
    with pytest.raises(ValueError) as e_flat:
        flat.step(bad.reshape(-1))
    with pytest.raises(ValueError) as e_rows:
        env.step(bad)
    assert str(e_flat.value) == str(e_rows.value) and "agent 3" in str(e_flat.value)
    with pytest.raises(TypeError) as t_flat:
        flat.step(["a"] * (N * m))
    assert isinstance(t_flat.value, TypeError)
    assert np.array_equal(flat.unwrapped.positions, before)
    assert flat.unwrapped.task.steps[0] == 0
    with pytest.raises(TypeError, match="flatten must be True or False"):
        gym.make(IDS[2], flatten=1)


def test_check_env_passes_on_the_flat_env():
    env = gym.make(IDS[2], n_agents=N, flatten=True, max_steps=20)
    check_env(env.unwrapped, skip_render_check=True)


def test_gymnasium_wrappers_on_the_flat_env():
    env = gym.make(IDS[2], n_agents=N, flatten=True)
    fo = gym.wrappers.FlattenObservation(env)
    assert fo.observation_space == env.observation_space  # a no-op on 1-D Boxes
    env = gym.wrappers.TimeLimit(fo, max_episode_steps=5)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env = gym.wrappers.RescaleAction(env, -1.0, 1.0)
    env = gym.wrappers.ClipAction(env)
    env = gym.wrappers.NormalizeObservation(env)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (N * env.unwrapped.obs_layout.size,)
    for _ in range(5):
        obs, r, term, trunc, info = env.step(np.full(env.action_space.shape, 3.0))
        assert np.isfinite(obs).all() and isinstance(r, float)
    assert trunc and not term  # TimeLimit ended it (max_steps is longer)
    assert info["episode"]["l"] == 5
    # Clipped to 1, rescaled: 3.0 became each control's upper bound.
    ref = gym.make(IDS[2], n_agents=N, flatten=True)
    ref.reset(seed=0)
    for _ in range(5):
        ref.step(ref.action_space.high)
    # (up to the rounding of the affine map)
    assert np.allclose(env.unwrapped.positions, ref.unwrapped.positions, atol=1e-5)


def _cleanrl_env(env_id, gamma=0.99):
    """CleanRL's ppo_continuous_action.py make_env (Gymnasium 1.x signatures)."""

    def thunk():
        env = gym.make(env_id, n_agents=N, max_steps=8, flatten=True)
        env = gym.wrappers.FlattenObservation(env)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = gym.wrappers.ClipAction(env)
        env = gym.wrappers.NormalizeObservation(env)
        env = gym.wrappers.TransformObservation(
            env, lambda obs: np.clip(obs, -10, 10), env.observation_space
        )
        env = gym.wrappers.NormalizeReward(env, gamma=gamma)
        return gym.wrappers.TransformReward(env, lambda r: np.clip(r, -10, 10))

    return thunk


def test_cleanrl_ppo_continuous_pipeline_steps_with_1d_action_buffers():
    envs = gym.vector.SyncVectorEnv([_cleanrl_env(IDS[2]) for _ in range(2)])
    assert isinstance(envs.single_action_space, gym.spaces.Box)
    assert len(envs.single_action_space.shape) == 1
    num_steps = 10
    actions = np.zeros((num_steps, 2, *envs.single_action_space.shape), np.float32)
    obs_buf = np.zeros((num_steps, 2, *envs.single_observation_space.shape))
    next_obs, _ = envs.reset(seed=1)
    rng = np.random.default_rng(0)
    episodes = []
    for step in range(num_steps):
        obs_buf[step] = next_obs
        actions[step] = rng.normal(size=actions[step].shape)
        next_obs, reward, _, _, infos = envs.step(actions[step])
        assert reward.shape == (2,) and np.isfinite(next_obs).all()
        assert np.abs(next_obs).max() <= 10
        if "episode" in infos:
            episodes.extend(infos["episode"]["l"][infos["_episode"]].tolist())
    assert episodes == [8, 8]
    envs.close()


def test_sync_vector_env_with_vector_wrappers():
    envs = gym.vector.SyncVectorEnv(
        [lambda: gym.make(IDS[2], n_agents=N, flatten=True, max_steps=4)] * 2
    )
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs = gym.wrappers.vector.NormalizeObservation(envs)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, envs.single_observation_space.shape[0])
    lengths = []
    for _ in range(5):
        a = np.zeros((2, *envs.single_action_space.shape), np.float32)
        obs, *_, infos = envs.step(a)
        if "episode" in infos:
            lengths.extend(infos["episode"]["l"][infos["_episode"]].tolist())
    assert lengths == [4, 4]
    envs.close()


def test_native_flat_vector_env_with_vector_wrappers():
    envs = gym.make_vec(IDS[2], num_envs=2, n_agents=N, flatten=True, max_steps=3)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs = gym.wrappers.vector.NormalizeObservation(envs)
    envs.reset(seed=0)
    lengths = []
    for _ in range(4):
        _, _, _, _, infos = envs.step(np.zeros(envs.action_space.shape, np.float32))
        if "episode" in infos:
            lengths.extend(infos["episode"]["l"][infos["_episode"]].tolist())
    assert lengths == [3, 3]


def _faces(module, env_id):
    yield "gym", gym.make(env_id, n_agents=N)
    yield "flat gym", gym.make(env_id, n_agents=N, flatten=True)
    yield "vector", gym.make_vec(env_id, num_envs=2, n_agents=N)
    yield "flat vector", gym.make_vec(env_id, num_envs=2, n_agents=N, flatten=True)
    yield "parallel", module.parallel_env(n_agents=N)
    yield "aec", module.env(n_agents=N)


@pytest.mark.parametrize(
    ("module", "env_id"), list(zip((coverage_v0, coverage_v1, coverage_v2), IDS))
)
def test_every_face_exposes_the_design_attributes_on_unwrapped(module, env_id):
    """DESIGN §4: max_steps, dt, domain (with contains) and positions on .unwrapped."""
    for name, face in _faces(module, env_id):
        face.reset(seed=0)
        u = face.unwrapped
        assert isinstance(u.max_steps, int) and u.max_steps > 0, name
        assert isinstance(u.dt, float) and u.dt > 0, name
        pos = np.asarray(u.positions)
        assert pos.shape[-2:] == (N, 2), name
        assert np.asarray(u.domain.contains(pos)).all(), name
        assert not u.domain.contains(np.array([[2.0, 2.0]])).any(), name
        face.close()


def test_make_vec_sync_mode_builds_flat_envs_and_takes_the_render_backend():
    envs = gym.make_vec(
        IDS[2], num_envs=2, vectorization_mode="sync", n_agents=N, flatten=True
    )
    assert isinstance(envs, gym.vector.SyncVectorEnv)
    m = envs.unwrapped.envs[0].unwrapped.task.action_size
    assert envs.single_action_space.shape == (N * m,)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, envs.single_observation_space.shape[0])
    envs.step(np.zeros(envs.action_space.shape, np.float32))
    native = gym.make_vec(
        IDS[2],
        num_envs=2,
        n_agents=N,
        render_mode="rgb_array",
        render_backend="matplotlib",
    )
    assert native.unwrapped.render_backend == "matplotlib"


def test_check_env_with_its_render_check_on_the_flat_env():
    env = gym.make(IDS[2], n_agents=N, flatten=True, render_mode="rgb_array")
    check_env(env.unwrapped)


@pytest.mark.parametrize("env_id", [IDS[0], IDS[2]])
def test_the_flat_env_passes_the_door_checks(env_id):
    from swarm_envs.testing import check_door

    check_door(lambda: gym.make(env_id, n_agents=8, max_steps=5, flatten=True))
