"""BenchMARL task: specs, the log-field transform, the exported actor, a tiny run."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("benchmarl")

from tensordict.nn import InteractionType, set_interaction_type  # noqa: E402
from torchrl.envs import TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from swarm_envs.benchmarl import LogField, SwarmTask  # noqa: E402
from swarm_envs.policies import MLPPolicy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "baselines"))


def _task(**overrides):
    task = SwarmTask.COVERAGE.get_from_yaml()
    task.config.update(n_agents=40, max_steps=8, **overrides)
    return task


def test_yaml_defaults_and_specs():
    task = _task()
    assert task.config["controls"] == ["diffusion"]
    assert task.config["reward"] == "difference"
    assert task.config["normalize_actions"] and task.config["log_features"]
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    assert env.batch_size == (3,) and env.normalize_actions
    assert env.task.controls == ("diffusion",) and env.task.metric_grid == (16, 16)
    assert task.group_map(env) == {"agents": [f"agent_{i}" for i in range(40)]}
    assert task.max_steps(env) == 8
    assert "state" not in task.observation_spec(env).keys()
    assert task.state_spec(env)["state"].shape == (16 * 16 + 1,)
    assert task.action_spec(env)["agents", "action"].shape == (40, 1)
    assert task.supports_continuous_actions() and not task.supports_discrete_actions()
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(3, False, 0, "cpu")


def test_log_field_transform():
    task = _task()
    env = task.get_env_fun(2, True, 0, "cpu")()
    (tf,) = task.get_env_transforms(env)
    assert isinstance(tf, LogField)
    tenv = TransformedEnv(env, tf)
    check_env_specs(tenv)
    td = tenv.reset()
    raw = env.task.observe()[..., 0].astype(np.float64)
    lo, hi = np.log(env.task.obs_low[0]), np.log(env.task.obs_high[0])
    want = (np.log(raw) - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    got = td["agents", "observation"][..., 0].numpy()
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    assert got.min() >= -1 - 1e-5 and got.max() <= 1 + 1e-5
    # No log features: no transform.
    assert _task(log_features=False).get_env_transforms(env) == []


def test_gradient_layout_is_transformed_too():
    task = _task(observations=["field", "gradient"])
    env = task.get_env_fun(2, True, 0, "cpu")()
    (tf,) = task.get_env_transforms(env)
    tenv = TransformedEnv(env, tf)
    check_env_specs(tenv)
    td = tenv.reset()
    raw = env.task.observe()
    np.testing.assert_allclose(
        td["agents", "observation"][..., 1:].numpy(),
        raw[..., 1:] / raw[..., :1],
        rtol=1e-5,
    )


def test_exported_actor_is_the_deterministic_torch_policy(tmp_path):
    import train_benchmarl as tb

    args = tb.parse_args(
        ["--n-agents", "30", "--max-steps", "10", "--agent-steps", "600",
         "--rollout-steps", "5", "--n-swarms", "2", "--eval-swarms", "1"]
    )  # fmt: skip
    experiment, recorder = tb.make_experiment(args, tmp_path)
    torch.manual_seed(0)
    with torch.no_grad():  # a random actor whose mean spans the clipping range
        net = [p for n, p in experiment.policy.named_parameters() if "weight" in n]
        for w in net:  # (the script's init gives the head a gain of 0.01)
            w.normal_(0.0, 1.0)
    pol = tb.export_actor(experiment, recorder.task_config, {"algorithm": "mappo"})
    env = experiment.test_env
    td = env.reset()
    with set_interaction_type(InteractionType.DETERMINISTIC), torch.no_grad():
        td = experiment.policy(td)
    u = td["agents", "action"].numpy().reshape(-1, 1)
    assert (np.abs(u) > 1).any() and (np.abs(u) < 1).any()
    task = env.base_env.task
    want = task.act_low + 0.5 * (np.clip(u, -1, 1) + 1) * (task.act_high - task.act_low)
    got = pol(task.observe().reshape(-1, 1))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    path = tmp_path / "p.npz"
    pol.save(path)
    np.testing.assert_allclose(MLPPolicy.load(path)(task.observe().reshape(-1, 1)), got)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_training_script_end_to_end(tmp_path, algorithm):
    out = tmp_path / "policy.npz"
    cmd = [
        sys.executable,
        str(ROOT / "baselines" / "train_benchmarl.py"),
        "--algorithm", algorithm,
        "--agent-steps", "4800",
        "--n-agents", "60",
        "--n-swarms", "2",
        "--max-steps", "20",
        "--rollout-steps", "10",
        "--minibatch-agent-steps", "600",
        "--epochs", "2",
        "--evals", "2",
        "--eval-swarms", "1",
        "--run-dir", str(tmp_path / "runs"),
        "--run-name", "smoke",
        "--export", str(out),
        "--save-checkpoints",
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "runs" / "smoke"
    result = json.loads((run / "result.json").read_text())
    assert result["agent_steps"] == 4 * 2 * 10 * 60
    assert result["algorithm"] == algorithm
    assert 0 < result["floor"] < result["law_distance"]
    assert result["agent_steps_per_s"] > 0
    rows = (run / "eval.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 3  # header, the start and two evaluations
    train = (run / "train.csv").read_text().strip().splitlines()
    assert len(train) == 1 + 4
    scales = [float(r.split(",")[4]) for r in train[1:]]
    assert scales[0] == pytest.approx(0.37, rel=1e-4) and scales == sorted(scales)[::-1]
    pol = MLPPolicy.load(out)
    assert pol.controls == ("diffusion",) and pol.features == "log"
    assert pol.env_kwargs["n_agents"] == 60 and pol.info["selected_eval"]
    obs = np.linspace(0.02, 0.3, 7)[:, None]
    d = pol(obs)
    assert d.shape == (7, 1) and (d >= 0).all() and (d <= 1).all()
    # Every evaluated actor is saved; --evaluate runs one, plain and noisy.
    ckpts = sorted((run / "checkpoints").glob("*.npz"))
    assert [int(c.stem) for c in ckpts] == [0, 2400, 4800]
    assert (run / "last_policy.npz").exists()
    import train_benchmarl as tb

    ev = tb.evaluate_policy(
        tb.parse_args(["--evaluate", str(ckpts[-1]), "--eval-std", "0.3",
                       "--eval-swarms", "2", "--eval-seed", "0"])
    )  # fmt: skip
    assert ev["law"]["excess_over_law_excess"] == pytest.approx(1.0)
    plain, noisy = ev["deterministic"], ev["noisy_std_0.3"]
    assert plain["final_distance"] > 0 and noisy["final_distance"] > 0
    assert plain["final_distance"] != noisy["final_distance"]


def _graph_task(**overrides):
    pytest.importorskip("networkx")
    task = SwarmTask.GRAPH_COVERAGE.get_from_yaml()
    task.config.update(n_agents=40, max_steps=6, **overrides)
    return task


def test_graph_task_specs_and_rollout():
    task = _graph_task()
    assert task.name == "GRAPH_COVERAGE" and task.config["reward"] == "difference"
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    check_env_specs(env)
    n_nodes = env.task.fractions.shape[1]
    assert task.state_spec(env)["state"].shape == (n_nodes + 1,)
    assert "state" not in task.observation_spec(env).keys()
    assert task.group_map(env) == {"agents": [f"agent_{i}" for i in range(40)]}
    assert task.max_steps(env) == 6 and task.get_env_transforms(env) == []
    td = env.rollout(6)
    assert td["next", "agents", "reward"].shape == (2, 6, 40, 1)
    assert td["next", "done"][:, -1].all() and not td["next", "done"][:, :-1].any()


def _tiny_experiment(task, algorithm, critic, tmp_path):
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames, cfg.max_n_iters = None, 2
    cfg.on_policy_collected_frames_per_batch = 8
    cfg.on_policy_n_envs_per_worker = 2
    cfg.on_policy_minibatch_size = 4
    cfg.on_policy_n_minibatch_iters = 1
    cfg.loggers, cfg.evaluation, cfg.render = [], False, False
    cfg.create_json, cfg.checkpoint_at_end = False, False
    cfg.save_folder = str(tmp_path)
    algo = (MappoConfig if algorithm == "mappo" else IppoConfig).get_from_yaml()
    model = MlpConfig.get_from_yaml()
    model.num_cells = [8]
    if critic is None:
        critic = MlpConfig.get_from_yaml()
        critic.num_cells = [8]
    else:
        algo.share_param_critic = False
    return Experiment(
        task=task,
        algorithm_config=algo,
        model_config=model,
        critic_model_config=critic,
        seed=0,
        config=cfg,
    )


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_graph_task_trains_in_a_tiny_experiment(tmp_path, algorithm):
    experiment = _tiny_experiment(_graph_task(), algorithm, None, tmp_path)
    before = [p.detach().clone() for p in experiment.policy.parameters()]
    experiment.run()
    assert experiment.total_frames == 2 * 8
    after = list(experiment.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True))


def _critic_config(k=1):
    from swarm_envs.benchmarl import MeanFieldCriticConfig

    return MeanFieldCriticConfig(
        num_cells=[16, 16], activation_class=torch.nn.Tanh, observation_features=k
    )


def test_mean_field_critic_is_one_mlp_of_own_observation_and_state(tmp_path):
    experiment = _tiny_experiment(_task(), "mappo", _critic_config(), tmp_path)
    critic = experiment.losses["agents"].critic_network
    assert ("agents", "observation") in critic.in_keys and "state" in critic.in_keys
    env = experiment.test_env
    td = env.reset()
    values = critic(td.clone())["agents", "state_value"]
    assert values.shape == (*env.batch_size, 40, 1)
    # The split first layer is the MLP of the concatenation [o_i, s].
    obs, state = td["agents", "observation"], td["state"]
    x = torch.cat([obs, state.unsqueeze(-2).expand(*obs.shape[:-1], -1)], -1)
    model = next(m for m in critic.modules() if hasattr(m, "state_layer"))
    w = torch.cat([model.obs_layer.weight, model.state_layer.weight], 1)
    want = model.trunk(x @ w.T + model.obs_layer.bias)
    torch.testing.assert_close(values, want, rtol=1e-5, atol=1e-6)
    # Agents of one swarm share the state but not their value.
    assert values[0].std() > 0
    # A different state changes every agent's value.
    td2 = td.clone()
    td2["state"] = torch.roll(td["state"], 1, dims=-1)
    assert not torch.allclose(critic(td2)["agents", "state_value"], values)
    before = [p.detach().clone() for p in critic.parameters()]
    experiment.run()
    after = list(critic.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True))


def test_mean_field_critic_rejects_a_shared_value_and_bad_widths(tmp_path):
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    algo = MappoConfig.get_from_yaml()  # share_param_critic: one value per swarm
    assert algo.share_param_critic
    cfg = ExperimentConfig.get_from_yaml()
    cfg.loggers, cfg.save_folder = [], str(tmp_path)
    with pytest.raises(ValueError, match="share_param_critic=False"):
        Experiment(
            task=_task(),
            algorithm_config=algo,
            model_config=MlpConfig.get_from_yaml(),
            critic_model_config=_critic_config(),
            seed=0,
            config=cfg,
        )
    with pytest.raises(ValueError, match="observation_features"):
        _tiny_experiment(_task(), "mappo", _critic_config(k=0), tmp_path)


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_training_script_uses_the_sb3_recipe(tmp_path, algorithm):
    import train_benchmarl as tb
    from torchrl.modules import MultiAgentMLP

    from swarm_envs.benchmarl import MeanFieldCritic

    args = tb.parse_args(
        ["--n-agents", "30", "--max-steps", "10", "--agent-steps", "600",
         "--rollout-steps", "5", "--n-swarms", "2", "--eval-swarms", "1",
         "--algorithm", algorithm]
    )  # fmt: skip
    experiment, _ = tb.make_experiment(args, tmp_path)
    assert experiment.config.clip_grad_val == 0.5
    tb.orthogonal_init(experiment)
    (actor,) = [m for m in experiment.policy.modules() if isinstance(m, MultiAgentMLP)]
    params = actor.params
    keys = sorted(params.keys(), key=int)
    hidden = params[keys[1], "weight"].detach()  # 32 x 32, orthogonal with gain sqrt 2
    torch.testing.assert_close(hidden @ hidden.T, 2.0 * torch.eye(32))
    head = params[keys[-1], "weight"].detach()
    torch.testing.assert_close(head.norm(dim=1), torch.full((2,), 0.01))
    assert all(not params[k, "bias"].any() for k in keys)
    critic = experiment.losses["agents"].critic_network
    if algorithm == "mappo":  # the default critic is the mean-field one
        assert any(isinstance(m, MeanFieldCritic) for m in critic.modules())
    else:
        (net,) = [m for m in critic.modules() if isinstance(m, MultiAgentMLP)]
        last = max(net.params.keys(), key=int)
        torch.testing.assert_close(
            net.params[last, "weight"].detach().norm(), torch.tensor(1.0)
        )
