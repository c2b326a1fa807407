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
    with torch.no_grad():  # a random actor whose mean spans the clipping range
        net = [p for n, p in experiment.policy.named_parameters() if "weight" in n]
        for w in net:
            w.mul_(3.0)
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
