"""RLlib on the coverage task: env checks, the env runner, export, training end to end."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.utils.pre_checks.env import check_multiagent_environments
from ray.tune.registry import ENV_CREATOR, _global_registry

import swarm_envs.rllib as sr
from swarm_envs.policies import MLPPolicy

ROOT = Path(__file__).resolve().parents[1]
KW = dict(n_agents=100, controls=["diffusion"], max_steps=5)


def test_register_names_both_creators():
    names = sr.register()
    assert names == (sr.AGENT_SLOT_GYM_ID, sr.MULTI_AGENT_ENV)
    for name in names:
        assert _global_registry.contains(ENV_CREATOR, name)


def test_multi_agent_env_passes_rllib_check():
    sr.register()
    env = _global_registry.get(ENV_CREATOR, sr.MULTI_AGENT_ENV)(
        {"n_agents": 20, "reward": "difference"}
    )
    check_multiagent_environments(env)
    obs, _ = env.reset(seed=0)
    assert len(obs) == 20


def test_agent_slot_env_through_rllib_env_runner():
    """RLlib's SingleAgentEnvRunner builds the env by name and samples it."""
    config = sr.agent_slot_config(PPOConfig(), n_swarms=2, **KW)
    config.env_runners(rollout_fragment_length=3)
    runner = SingleAgentEnvRunner(config=config)
    assert runner.num_envs == 200
    env = runner.env.unwrapped
    assert isinstance(env, sr.AgentSlotVectorEnv) and env.n_swarms == 2
    episodes = runner.sample(num_timesteps=200 * 7, random_actions=False)
    assert sum(len(e) for e in episodes) == 200 * 7
    done = [e for e in episodes if e.is_done]
    # every slot's episode ends at max_steps = 5 by truncation, never terminated
    assert len(done) == 200 and all(e.is_truncated and len(e) == 5 for e in done)
    space = runner.env.single_observation_space
    for e in episodes[:20]:
        assert all(space.contains(o) for o in e.get_observations())
    runner.stop()


def test_agent_slot_rewards_are_difference_rewards():
    config = sr.agent_slot_config(PPOConfig(), n_swarms=1, **KW)
    runner = SingleAgentEnvRunner(config=config)
    eps = runner.sample(num_timesteps=100, random_actions=True)
    env = runner.env.unwrapped
    # the last step's rewards, slot by slot, are the task's per-agent rewards
    last = np.array([e.get_rewards(-1) for e in sorted(eps, key=lambda e: e.id_)])
    assert last.shape == (100,)
    got = np.sort(last)
    np.testing.assert_allclose(
        got, np.sort(env.task.agent_rewards().ravel()), atol=1e-6
    )
    runner.stop()


def _tiny_algo(features="log", normalize=True, controls=("diffusion", "switching")):
    config = PPOConfig().framework("torch").debugging(seed=0)
    sr.agent_slot_config(
        config,
        n_swarms=1,
        features=features,
        normalize_obs=normalize,
        n_agents=100,
        controls=list(controls),
        max_steps=8,
    )
    config.env_runners(num_env_runners=0, rollout_fragment_length=4)
    config.training(train_batch_size_per_learner=400, minibatch_size=200, num_epochs=1)
    config.rl_module(model_config={"fcnet_hiddens": [8, 8], "vf_share_layers": False})
    return config.build_algo()


@pytest.mark.parametrize("free_log_std", [False, True])
def test_exported_policy_matches_rllib_module(ray_session, tmp_path, free_log_std):
    algo = _tiny_algo()
    if free_log_std:  # the layout train_rllib.py uses
        algo.stop()
        config = algo.config.copy(copy_frozen=False)
        config.rl_module(
            model_config={
                "fcnet_hiddens": [8, 8],
                "vf_share_layers": False,
                "free_log_std": True,
            }
        )
        algo = config.build_algo()
    algo.train()  # weights moved away from their initialisation
    module = algo.get_module()
    env = sr.make_agent_slot_env({**algo.config.env_config, "num_envs": 100})
    base = env.unwrapped
    policy = sr.policy_from_module(module, base, features="log", normalize_obs=True)
    policy.save(tmp_path / "p.npz")
    loaded = MLPPolicy.load(tmp_path / "p.npz")
    rng = np.random.default_rng(0)
    # observations from the env itself, over the whole field range
    env.reset(seed=1)
    raw = base.task.observe().reshape(100, -1)
    lo, hi = base.single_observation_space.low, base.single_observation_space.high
    raw = np.concatenate([raw, rng.uniform(lo, hi, (400, lo.size)).astype(np.float32)])
    learner_obs = env.func(raw)
    with torch.no_grad():
        out = module.forward_inference({"obs": torch.from_numpy(learner_obs)})
    mean = out["action_dist_inputs"].numpy()[:, :2]
    # RLlib's deterministic action for a Box(-1, 1) space: the mean, clipped
    expected = base.physical_actions(np.clip(mean, -1, 1))
    np.testing.assert_allclose(loaded(raw), expected, atol=1e-5)
    np.testing.assert_allclose(
        loaded.normalized_action(raw), np.clip(mean, -1, 1), atol=1e-5
    )
    # and the env runner's own deterministic actions on its own observations
    eps = algo.env_runner.sample(num_timesteps=100, explore=False, force_reset=True)
    z = np.concatenate([e.get_observations()[:1] for e in eps]).astype(np.float64)
    acts = np.concatenate([e.get_actions()[:1] for e in eps])
    raw_seen = np.exp(policy.obs_mean + policy.obs_std * z)  # inverse of the log map
    np.testing.assert_allclose(
        loaded.normalized_action(raw_seen), np.clip(acts, -1, 1), atol=1e-5
    )
    algo.stop()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One tiny train_rllib.py run (4 PPO iterations, each evaluated)."""
    out_dir = tmp_path_factory.mktemp("rllib_run")
    cmd = [
        sys.executable,
        str(ROOT / "baselines" / "train_rllib.py"),
        "--setting",
        "diffusion_field",
        "--num-env-runners",
        "1",
        "--agent-steps",
        "12800",  # 4 iterations of 32 steps x 100 slots
        "--eval-every",
        "3200",
        "--n-agents",
        "100",
        "--n-swarms",
        "1",
        "--max-steps",
        "20",
        "--eval-swarms",
        "2",
        "--out",
        str(out_dir),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    (run,) = out_dir.iterdir()
    return run


@pytest.mark.slow
def test_train_rllib_end_to_end(tiny_run):
    run = tiny_run
    result = json.loads((run / "result.json").read_text())
    for key in (
        "agent_steps_per_s",
        "wall_time_s",
        "final_distance",
        "law_distance",
        "floor",
        "last_distance",
    ):
        assert np.isfinite(result[key]), key
    assert result["agent_steps"] >= 12800 and result["agent_steps_per_s"] > 0
    assert 0 < result["floor"] < result["law_distance"]
    curve = (run / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("agent_steps,") and len(curve) == 5
    policy = MLPPolicy.load(run / "policy.npz")
    assert policy.controls == ("diffusion",) and policy.features == "log"


@pytest.mark.slow
def test_exported_policy_is_the_best_checkpoint(tiny_run):
    """policy.npz is the checkpoint result.json names, and gives its distance."""
    from swarm_envs.benchmark import rollout

    result = json.loads((tiny_run / "result.json").read_text())
    with open(tiny_run / "curve.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["late_distance"] != "nan"]
    assert len(rows) == 4  # every iteration evaluated
    late = [float(r["late_distance"]) for r in rows]
    best = rows[int(np.argmin(late))]
    assert result["best_at_agent_steps"] == int(best["agent_steps"])
    assert result["final_distance"] == pytest.approx(float(best["final_distance"]))
    assert result["last_distance"] == pytest.approx(float(rows[-1]["final_distance"]))
    # Re-run the exported numpy policy on the same evaluation swarms: it reproduces
    # the selected checkpoint's final and late distance, not the last iteration's.
    policy = MLPPolicy.load(tiny_run / "policy.npz")
    assert policy.info["best_at_agent_steps"] == result["best_at_agent_steps"]
    curve, _ = rollout(
        policy, dict(policy.env_kwargs), result["eval_swarms"], result["eval_seed"]
    )
    assert float(curve[-1].mean()) == pytest.approx(result["final_distance"], abs=1e-9)
    tail = float(curve[-max(1, len(curve) // 5) :].mean())
    assert tail == pytest.approx(result["best_late_distance"], abs=1e-9)


# ------------------------------------------------ ids in every process, restore
SLOT_KW = dict(n_agents=50, controls=["diffusion"], max_steps=4)


def _fresh(code: str, timeout: int = 240) -> subprocess.CompletedProcess:
    """Runs code in a new interpreter (nothing of swarm_envs imported yet)."""
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    return out


def test_agent_slot_id_resolves_in_a_fresh_process():
    """Gymnasium imports swarm_envs.rllib itself from the qualified id."""
    code = f"""
import sys
import gymnasium as gym
assert "swarm_envs" not in sys.modules
env = gym.make_vec({sr.AGENT_SLOT_ENV!r}, num_envs=150,
                   vectorization_mode="vector_entry_point", n_agents=50)
assert env.num_envs == 150 and env.unwrapped.n_swarms == 3, env
obs, _ = env.reset(seed=0)
assert obs.shape == (150, 1), obs.shape
import swarm_envs.rllib as sr
try:
    gym.make(sr.AGENT_SLOT_GYM_ID)
except ValueError as e:
    assert "vector_entry_point" in str(e), e
else:
    raise AssertionError("gym.make of the vector-only id did not raise")
"""
    _fresh(code, timeout=120)


def test_check_config_names_the_missing_env_runner_settings():
    config = PPOConfig().environment(sr.AGENT_SLOT_ENV, env_config=dict(SLOT_KW))
    with pytest.raises(ValueError) as err:
        sr.build_algo(config)  # raises before RLlib starts anything
    msg = str(err.value)
    assert "gym_env_vectorize_mode" in msg and "num_envs_per_env_runner" in msg
    config.env_runners(gym_env_vectorize_mode="vector_entry_point")
    with pytest.raises(ValueError, match="num_envs_per_env_runner is 1, not"):
        sr.check_config(config)
    # agent_slot_config sets both; a later override of one is caught again
    config = sr.agent_slot_config(PPOConfig(), n_swarms=2, **SLOT_KW)
    assert sr.check_config(config) is config
    config.env_runners(num_envs_per_env_runner=75)
    with pytest.raises(ValueError, match=r"multiple of\s+n_agents \(50\)"):
        sr.check_config(config)
    # the plain Gymnasium id is checked too; other envs pass untouched
    config = PPOConfig().environment(sr.AGENT_SLOT_GYM_ID)
    with pytest.raises(ValueError, match="vector_entry_point"):
        sr.check_config(config)
    other = PPOConfig().environment("CartPole-v1")
    assert sr.check_config(other) is other


def test_restore_in_a_fresh_process(ray_session, tmp_path):
    """Train one tiny iteration with a remote env runner and no register(), save a
    checkpoint, restore it in a new process (whose env runner builds the env by
    its id) and compute the same action there."""
    config = PPOConfig().framework("torch").debugging(seed=0)
    sr.agent_slot_config(config, n_swarms=1, **SLOT_KW)
    config.env_runners(num_env_runners=1, rollout_fragment_length=4)
    config.training(train_batch_size_per_learner=200, minibatch_size=100, num_epochs=1)
    config.rl_module(model_config={"fcnet_hiddens": [8], "vf_share_layers": False})
    assert not _global_registry.contains(ENV_CREATOR, config.env)
    algo = sr.build_algo(config)
    result = algo.train()  # sampled by the remote env runner
    assert result["env_runners"]["num_env_steps_sampled"] >= 200
    ckpt = tmp_path / "ckpt"
    algo.save_to_path(str(ckpt))
    obs = np.random.default_rng(0).uniform(0.01, 0.4, (5, 1)).astype(np.float32)
    with torch.no_grad():
        out = algo.get_module().forward_inference({"obs": torch.from_numpy(obs)})
    want = out["action_dist_inputs"].numpy()
    algo.stop()
    np.save(tmp_path / "obs.npy", obs)
    code = f"""
import json, sys
import numpy as np, ray, torch
from ray.rllib.algorithms.algorithm import Algorithm
assert "swarm_envs" not in sys.modules
ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
algo = Algorithm.from_checkpoint({str(ckpt)!r})
n = algo.env_runner_group.foreach_env_runner(
    lambda r: r.env.num_envs, local_env_runner=False)
obs = torch.from_numpy(np.load({str(tmp_path / "obs.npy")!r}))
with torch.no_grad():
    out = algo.get_module().forward_inference({{"obs": obs}})
print(json.dumps({{"num_envs": n, "out": out["action_dist_inputs"].tolist()}}))
algo.stop()
ray.shutdown()
"""
    got = json.loads(_fresh(code).stdout.strip().splitlines()[-1])
    assert got["num_envs"] == [50]  # the restored remote env runner built the env
    np.testing.assert_allclose(np.array(got["out"]), want, rtol=1e-6, atol=1e-7)
