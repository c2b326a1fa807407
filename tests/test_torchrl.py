"""Native TorchRL env: specs, trajectories equal to the Gymnasium VectorEnv, resets,
bad actions and TorchRL's own machinery (rollout, transforms, collectors, ParallelEnv)."""

import functools
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs import ParallelEnv, RewardSum, StepCounter, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

import swarm_envs  # noqa: E402, F401  (registers the Gymnasium ids)
from swarm_envs.torchrl import SwarmTorchEnv, make_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"n_agents": 40, "max_steps": 6}

OPTIONS = {
    "team_distance": {"reward": "distance"},
    "v0_defaults": {"version": 0},
    "team_improvement": {"reward": "improvement"},
    "difference": {"reward": "difference"},
    "switching": {"controls": ("diffusion", "switching"), "reward": "difference"},
    "all_controls_obs": {
        "controls": ("diffusion", "drift", "switching"),
        "observations": ("field", "gradient", "state", "time"),
    },
    "1d": {"dim": 1, "reward": "difference"},
    "3d": {"dim": 3, "controls": ("diffusion", "drift")},
    "normalized": {"reward": "difference", "normalize_actions": True},
}


def test_default_is_coverage_v2_and_its_difference_reward():
    """make_env's defaults are Coverage-v2's (the per-agent difference reward);
    version=0 keeps the settings and team reward it had before."""
    from swarm_envs import CoverageConfig

    env = make_env(num_envs=1)
    assert env.task.config == CoverageConfig.defaults(2)
    assert env.task.agent_reward_mode and env.task.config.reward == "difference"
    old = make_env(num_envs=1, version=0)
    assert old.task.config == CoverageConfig.defaults(0)
    assert not old.task.agent_reward_mode
    assert make_env(num_envs=1, version=1).task.config == CoverageConfig.defaults(1)
    with pytest.raises(ValueError, match="versions"):
        make_env(num_envs=1, version=7)


@pytest.mark.parametrize("name", list(OPTIONS))
def test_check_env_specs(name):
    env = make_env(num_envs=3, seed=0, **SMALL, **OPTIONS[name])
    check_env_specs(env, seed=1)
    td = env.reset()
    b, n = 3, SMALL["n_agents"]
    k, m = env.task.obs_size, env.task.action_size
    assert td["agents", "observation"].shape == (b, n, k)
    assert env.full_action_spec["agents", "action"].shape == (b, n, m)
    assert td["state"].shape == (b, env.task.coverage_metric.target.size + 1)
    assert td["done"].shape == (b, 1) and td["agents", "done"].shape == (b, n, 1)
    if OPTIONS[name].get("normalize_actions"):
        assert torch.all(env.full_action_spec["agents", "action"].space.high == 1)


def _gym_and_torch(b, seed, version=2, **kw):
    """The Gymnasium VectorEnv of Coverage-v{version} and make_env(version=...):
    make_env without a version is Coverage-v2 (the default this round)."""
    genv = gym.make_vec(f"swarm_envs/Coverage-v{version}", num_envs=b, **kw)
    tenv = (
        make_env(num_envs=b, **kw)
        if version == 2
        else make_env(num_envs=b, version=version, **kw)
    )
    obs, _ = genv.reset(seed=seed)
    tenv.set_seed(seed)
    td = tenv.reset()
    return genv, tenv, obs, td


@pytest.mark.parametrize(
    ("reward", "version"), [("distance", 2), ("difference", 2), ("distance", 0)]
)
def test_trajectories_equal_gymnasium_vector_env_across_an_episode_end(reward, version):
    b, n = 3, 30
    kw = {
        "n_agents": n,
        "max_steps": 4,
        "controls": ("diffusion", "drift"),
        "reward": reward,
    }
    genv, tenv, obs, td = _gym_and_torch(b, 123, version=version, **kw)
    np.testing.assert_array_equal(td["agents", "observation"].numpy(), obs)
    act_rng = np.random.default_rng(7)
    low, high = genv.single_action_space.low, genv.single_action_space.high
    steps = 0
    for _ in range(11):
        a = act_rng.uniform(low, high, size=(b, *low.shape)).astype(np.float32)
        td["agents", "action"] = torch.from_numpy(a)
        out, td = tenv.step_and_maybe_reset(td)
        obs, rew, term, trunc, infos = genv.step(a)
        steps += 1
        nxt = out["next"]
        np.testing.assert_array_equal(nxt["agents", "observation"].numpy(), obs)
        if reward == "difference":
            np.testing.assert_array_equal(
                nxt["agents", "reward"].numpy()[..., 0], infos["agent_rewards"]
            )
        else:
            r = nxt["agents", "reward"].numpy()[..., 0]
            np.testing.assert_allclose(
                r, np.repeat(rew[:, None], n, 1).astype(np.float32)
            )
        np.testing.assert_array_equal(nxt["truncated"].numpy()[:, 0], trunc)
        assert not nxt["terminated"].any() and not term.any()
        if not trunc.any():
            np.testing.assert_array_equal(tenv.task.positions, genv.unwrapped.positions)
        else:
            # Gymnasium resets on the next step (next-step autoreset, action ignored);
            # TorchRL has already reset: both draw the same fresh swarms.
            obs, rew, *_ = genv.step(a)
            np.testing.assert_array_equal(td["agents", "observation"].numpy(), obs)
            np.testing.assert_array_equal(tenv.task.positions, genv.unwrapped.positions)
    assert steps == 11


def test_normalised_actions_match_physical_ones():
    b = 2
    kw = {"n_agents": 25, "max_steps": 5, "controls": ("diffusion", "switching")}
    genv = gym.make_vec("swarm_envs/Coverage-v2", num_envs=b, **kw)
    tenv = make_env(num_envs=b, normalize_actions=True, **kw)
    genv.reset(seed=3)
    tenv.set_seed(3)
    td = tenv.reset()
    low, high = genv.single_action_space.low, genv.single_action_space.high
    rng = np.random.default_rng(0)
    for _ in range(4):
        u = rng.choice([-1.0, 0.0, 1.0], size=(b, *low.shape)).astype(np.float32)
        td["agents", "action"] = torch.from_numpy(u)
        td = step_mdp(tenv.step(td))
        obs, *_ = genv.step(low + 0.5 * (u + 1.0) * (high - low))
        np.testing.assert_array_equal(td["agents", "observation"].numpy(), obs)


def test_state_is_fractions_and_clock():
    env = make_env(num_envs=2, seed=0, n_agents=200, max_steps=10)
    td = env.rollout(3)
    state = td["next", "state"][:, -1].numpy()
    np.testing.assert_allclose(state[:, :-1].sum(-1), 1.0, rtol=1e-6)
    np.testing.assert_allclose(state[:, -1], 3 / 10)
    task = env.task
    q = task.coverage_metric.fractions(task.positions)
    np.testing.assert_allclose(state[:, :-1], q, rtol=1e-6)
    np.testing.assert_allclose(task.fractions, q)


def test_partial_reset_resets_only_the_masked_swarms():
    b = 3
    env = make_env(num_envs=b, seed=5, n_agents=50, max_steps=20)
    td = env.rollout(4, break_when_any_done=False)
    before = env.task.positions
    # TorchRL's contract: a partial reset keeps the input's entries where not reset.
    cur = step_mdp(td[:, -1])
    cur.set("_reset", torch.tensor([[False], [True], [False]]))
    out = env.reset(cur)
    after = env.task.positions
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])
    assert not np.array_equal(after[1], before[1])
    np.testing.assert_allclose(out["state"][:, -1].numpy(), [4 / 20, 0.0, 4 / 20])
    np.testing.assert_array_equal(
        out["agents", "observation"].numpy(), env.task.observe()
    )
    assert not out["done"].any()
    # A per-agent mask in the group resets the same way.
    agents_mask = torch.zeros(b, 50, 1, dtype=torch.bool)
    agents_mask[2] = True
    out.set(("agents", "_reset"), agents_mask)
    out = env.reset(out)
    np.testing.assert_allclose(out["state"][:, -1].numpy(), [4 / 20, 0.0, 0.0])
    np.testing.assert_array_equal(env.task.positions[:2], after[:2])


def _gym_error(actions, b, **kw):
    genv = gym.make_vec("swarm_envs/Coverage-v0", num_envs=b, **kw)
    genv.reset(seed=0)
    with pytest.raises(ValueError) as e:
        genv.step(actions)
    return str(e.value)


@pytest.mark.parametrize("bad", ["nan", "inf", "shape"])
def test_bad_actions_raise_the_same_value_error_as_gymnasium(bad):
    b, n = 2, 20
    kw = {"n_agents": n, "controls": ("diffusion", "drift")}
    env = make_env(num_envs=b, seed=0, **kw)
    td = env.reset()
    a = np.full((b, n, 3), 0.5, dtype=np.float32)
    if bad == "shape":
        a = np.zeros((b, n, 4), dtype=np.float32)
    else:
        a[1, 7, 2] = np.nan if bad == "nan" else np.inf
    before = env.task.positions
    td.set(("agents", "action"), torch.from_numpy(a))
    with pytest.raises(ValueError) as e:
        env.step(td)
    assert str(e.value) == _gym_error(a, b, **kw)
    np.testing.assert_array_equal(env.task.positions, before)  # no state change
    if bad != "shape":
        assert "agent 7 of swarm 1" in str(e.value) and "drift[1]" in str(e.value)


def test_rollout_with_transforms():
    env = TransformedEnv(
        make_env(num_envs=2, seed=0, n_agents=30, max_steps=5, reward="difference"),
        StepCounter(),
    )
    env.append_transform(
        RewardSum(in_keys=[("agents", "reward")], reset_keys=["_reset"])
    )
    check_env_specs(env)
    td = env.rollout(12, break_when_any_done=False)
    assert td.batch_size == (2, 12)
    np.testing.assert_array_equal(
        td["next", "step_count"][0, :, 0].numpy(), [1, 2, 3, 4, 5, 1, 2, 3, 4, 5, 1, 2]
    )
    ep = td["next", "agents", "episode_reward"]
    r = td["next", "agents", "reward"]
    torch.testing.assert_close(ep[:, 4], r[:, :5].sum(1))
    torch.testing.assert_close(ep[:, 5], r[:, 5])
    # break_when_any_done stops at the first truncation.
    assert env.rollout(50).batch_size == (2, 5)


def test_collector():
    try:  # torchrl >= 0.11 (SyncDataCollector, its old name, is gone in 0.13)
        from torchrl.collectors import Collector
    except ImportError:  # pragma: no cover
        from torchrl.collectors import SyncDataCollector as Collector

    env = make_env(num_envs=2, seed=0, n_agents=30, max_steps=4)
    collector = Collector(env, None, frames_per_batch=2 * 6, total_frames=24)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    b = batches[0]
    assert b.batch_size == (2, 6)
    assert b["next", "agents", "observation"].shape == (2, 6, 30, 1)
    # Episodes of 4 steps, reset by the collector: done at steps 4 (index 3).
    assert b["next", "done"][:, 3].all() and not b["next", "done"][:, 4].any()
    assert b["collector", "traj_ids"][0, 4] != b["collector", "traj_ids"][0, 3]


def test_parallel_env():
    make = functools.partial(make_env, num_envs=2, n_agents=20, max_steps=5)
    penv = ParallelEnv(2, make)
    try:
        penv.set_seed(0)
        check_env_specs(penv)
        td = penv.rollout(7, break_when_any_done=False)
        assert td["next", "agents", "observation"].shape == (2, 2, 7, 20, 1)
        assert td["next", "done"][:, :, 4].all()
    finally:
        penv.close()


def test_seeding_is_reproducible_and_seed_dependent():
    def traj(seed):
        env = make_env(num_envs=2, n_agents=30, max_steps=8)
        env.set_seed(seed)
        return env.rollout(5)["next", "agents", "observation"]

    torch.manual_seed(0)
    a = traj(1)
    torch.manual_seed(0)
    assert torch.equal(a, traj(1))
    torch.manual_seed(0)
    assert not torch.equal(a, traj(2))


def test_config_and_bad_arguments():
    env = make_env(2, config={"n_agents": 11, "dim": 1}, max_steps=3)
    assert isinstance(env, SwarmTorchEnv) and env.task.n_agents == 11
    assert env.task.dim == 1 and env.task.max_steps == 3
    with pytest.raises(ValueError, match="unknown task"):
        make_env(2, task="maze")
    with pytest.raises(TypeError, match="config"):
        make_env(2, config=3)
    from swarm_envs.tasks import CoverageConfig

    env = make_env(2, config=CoverageConfig(n_agents=12), max_steps=4)
    assert env.task.n_agents == 12 and env.task.max_steps == 4
    with pytest.raises(ValueError, match="reward"):
        make_env(2, n_agents=10, reward="bogus")
    with pytest.raises(TypeError):
        make_env(2, n_agents=10, n_agentz=3)


GRAPH_OPTIONS = {
    "distance": {"reward": "distance"},
    "improvement": {"reward": "improvement"},
    "difference": {"reward": "difference"},
    "node_mode_time": {
        "action_mode": "node",
        "observations": ("field", "time"),
        "reward": "difference",
    },
    "normalized": {"reward": "difference", "normalize_actions": True},
}


@pytest.mark.parametrize("name", list(GRAPH_OPTIONS))
def test_graph_coverage_task(name):
    pytest.importorskip("networkx")
    opts = GRAPH_OPTIONS[name]
    env = make_env(3, task="graph_coverage", seed=0, n_agents=60, **opts)
    check_env_specs(env)
    td = env.rollout(4)
    task = env.task
    assert td["next", "agents", "observation"].shape == (
        3,
        4,
        task.n_rows,
        task.obs_size,
    )
    assert td["next", "state"].shape == (3, 4, task.fractions.shape[1] + 1)
    rows = task.graph.n_nodes if opts.get("action_mode") == "node" else 60
    assert task.n_rows == rows and env.n_agents == rows
    if opts.get("normalize_actions"):
        assert torch.all(env.full_action_spec["agents", "action"].space.high == 1)
    np.testing.assert_allclose(
        td["next", "state"][:, -1, :-1].sum(-1).numpy(), 1.0, rtol=1e-6
    )


@pytest.mark.parametrize("bad", ["nan", "shape"])
def test_graph_bad_actions_raise_the_same_value_error_as_gymnasium(bad):
    pytest.importorskip("networkx")
    b, n = 2, 20
    env = make_env(num_envs=b, task="graph_coverage", seed=0, n_agents=n)
    td = env.reset()
    a = np.full((b, n, 1), 0.5, dtype=np.float32)
    if bad == "shape":
        a = np.zeros((b, n, 2), dtype=np.float32)
    else:
        a[0, 3, 0] = np.nan
    genv = gym.make_vec("swarm_envs/GraphCoverage-v0", num_envs=b, n_agents=n)
    genv.reset(seed=0)
    with pytest.raises(ValueError) as want:
        genv.step(a)
    before = env.task.positions
    td.set(("agents", "action"), torch.from_numpy(a))
    with pytest.raises(ValueError) as got:
        env.step(td)
    assert str(got.value) == str(want.value)
    np.testing.assert_array_equal(env.task.positions, before)  # no state change


def test_graph_trajectories_equal_gymnasium_vector_env():
    pytest.importorskip("networkx")
    b = 2
    kw = {"n_agents": 50, "max_steps": 5, "reward": "difference"}
    genv = gym.make_vec("swarm_envs/GraphCoverage-v0", num_envs=b, **kw)
    tenv = make_env(num_envs=b, task="graph_coverage", **kw)
    obs, _ = genv.reset(seed=9)
    tenv.set_seed(9)
    td = tenv.reset()
    np.testing.assert_array_equal(td["agents", "observation"].numpy(), obs)
    low, high = genv.single_action_space.low, genv.single_action_space.high
    rng = np.random.default_rng(1)
    for _ in range(4):
        a = rng.uniform(low, high, size=(b, *low.shape)).astype(np.float32)
        td["agents", "action"] = torch.from_numpy(a)
        out = tenv.step(td)
        td = step_mdp(out)
        obs, _, _, _, infos = genv.step(a)
        np.testing.assert_array_equal(td["agents", "observation"].numpy(), obs)
        np.testing.assert_array_equal(tenv.task.positions, genv.unwrapped.positions)
        np.testing.assert_array_equal(  # float32, as the reward spec says
            out["next", "agents", "reward"].numpy()[..., 0],
            infos["agent_rewards"].astype(np.float32),
        )


def test_import_swarm_envs_needs_no_torch():
    code = "import sys, swarm_envs; assert 'torch' not in sys.modules, 'torch'"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_torchrl_gym_env_single_swarm_passes_the_spec_check():
    """TorchRL's GymEnv over the single-swarm face (it retries without `frameskip`)."""
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("swarm_envs/Coverage-v0", n_agents=30, max_steps=5)
    check_env_specs(env)


def test_torchrl_gym_wrapper_zero_fill_quirk_is_documented():
    """TorchRL's Gym wrappers over a batched env zero-fill the final observation of
    swarms that did not end, below the field feature's lower bound (min F), so their
    spec check fails. The bound stays as it is; the documented path is the native
    ``swarm_envs.torchrl.make_env(num_envs=B)`` (docs/clients.md). If TorchRL stops
    zero-filling, this test fails and the workaround note can go.
    """
    import gymnasium as gym
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    vec = gym.make_vec(
        "swarm_envs/Coverage-v0",
        num_envs=2,
        n_agents=30,
        max_steps=5,
        autoreset_mode="same_step",
    )
    assert vec.autoreset_mode.name == "SAME_STEP"
    with pytest.raises(AssertionError, match="spec check failed"):
        check_env_specs(GymWrapper(vec))


# ------------------------------------------------- features, reward scale
def test_log_features_and_reward_scale():
    from torchrl.envs import TransformedEnv

    kw = {"n_agents": 30, "max_steps": 5, "controls": ("diffusion",)}
    raw = make_env(num_envs=2, seed=4, **kw)
    env = make_env(num_envs=2, seed=4, features="log", reward_scale=0.1, **kw)
    assert isinstance(env, TransformedEnv) and env.task is env.base_env.task
    check_env_specs(env, seed=1)
    env.set_seed(4)
    raw.set_seed(4)
    td, tr = env.reset(), raw.reset()
    f = tr["agents", "observation"][..., 0]
    lo, hi = np.log(env.task.obs_low[0]), np.log(env.task.obs_high[0])
    want = (torch.log(f) - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    torch.testing.assert_close(td["agents", "observation"][..., 0], want.float())
    assert td["agents", "observation"].abs().max() <= 1 + 1e-6
    a = torch.full((2, 30, 1), 0.5)
    td["agents", "action"], tr["agents", "action"] = a, a.clone()
    out, ref = env.step(td), raw.step(tr)
    torch.testing.assert_close(
        out["next", "agents", "reward"], 0.1 * ref["next", "agents", "reward"]
    )
    with pytest.raises(ValueError, match="features"):
        make_env(num_envs=1, features="sqrt")
    with pytest.raises(ValueError, match="reward_scale"):
        make_env(num_envs=1, reward_scale=-1.0)
    assert isinstance(make_env(num_envs=1), SwarmTorchEnv)


# ------------------------------------------- the stock multi-agent PPO tutorial
TUTORIAL = ROOT / "baselines" / "clients" / "torchrl_multiagent_ppo.py"
#: The trimmed run: 50 agents, diffusion control, log-F features, rewards x 0.1 (the
#: make_env options of the docs/clients.md table), 4 iterations of 2 swarms x 200
#: steps, 2 epochs.
TRIMMED = {
    "N_ITERS": "4",
    "FRAMES_PER_BATCH": "400",
    "MAX_STEPS": "200",
    "NUM_EPOCHS": "2",
    "SWARM_KWARGS": (
        '{"n_agents": 50, "controls": ["diffusion"], "features": "log", '
        '"reward_scale": 0.1}'
    ),
}


def run_tutorial(env: dict[str, str], timeout: float = 300) -> dict:
    """Runs baselines/clients/torchrl_multiagent_ppo.py; its SWARM_RESULT line."""
    import json
    import os

    out = subprocess.run(
        [sys.executable, str(TUTORIAL)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "MPLBACKEND": "Agg", **env},
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    line = [x for x in out.stdout.splitlines() if x.startswith("SWARM_RESULT ")]
    assert line, out.stdout[-2000:]
    return json.loads(line[-1].split(" ", 1)[1])


@pytest.mark.slow
def test_stock_multiagent_ppo_tutorial_improves():
    """TorchRL's own multi-agent PPO tutorial, VmasEnv swapped for make_env and the
    sizes trimmed, runs unchanged otherwise and its episode reward improves.

    (Only the reward: the trained policy's final distance is not yet better than
    random actions', see docs/clients.md.)"""
    res = run_tutorial(TRIMMED)
    curve = res["curve"]
    assert len(curve) == int(TRIMMED["N_ITERS"]) and np.isfinite(curve).all()
    assert np.mean(curve[-2:]) > curve[0] + 0.1 * abs(curve[0]), curve
    for key in ("policy", "policy_sampled", "law", "random"):
        assert 0 < res[key] < 2, res
    assert res["law"] < res["random"], res  # the evaluation itself tells them apart
