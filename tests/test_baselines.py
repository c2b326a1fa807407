"""Training script, export round-trip, shipped policies and the benchmark."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_envs.benchmark import run_benchmark
from swarm_envs.policies import DiffusionLaw, MLPPolicy, available_policies, load_policy
from swarm_envs.policies.learned import log_features

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_training_script_end_to_end_and_export_round_trip(tmp_path):
    out = tmp_path / "policy.npz"
    cmd = [
        sys.executable,
        str(ROOT / "baselines" / "train_ppo.py"),
        "--setting",
        "diffusion_switching",
        "--total-timesteps",
        "6000",
        "--n-agents",
        "100",
        "--n-swarms",
        "1",
        "--max-steps",
        "40",
        "--eval-swarms",
        "1",
        "--eval-every",
        "3000",
        "--run-dir",
        str(tmp_path / "runs"),
        "--run-name",
        "smoke",
        "--export",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "runs" / "smoke"
    assert (run / "model.zip").exists() and (run / "eval.csv").exists()
    rows = (run / "eval.csv").read_text().strip().splitlines()
    assert len(rows) >= 3  # header + at least two evaluations
    info = json.loads((run / "train_info.json").read_text())
    assert info["agent_steps"] >= 6000 and info["seed"] == 0

    # The exported (best) checkpoint loads and has the layout of the setting.
    best = MLPPolicy.load(out)
    assert best.controls == ("diffusion", "switching") and best.info["selected_eval"]
    # The numpy export of the final network gives the SB3 policy's deterministic
    # actions, rescaled to the physical bounds.
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from swarm_envs.wrappers import AgentVecEnv

    pol = MLPPolicy.load(run / "final_policy.npz")
    assert pol.controls == ("diffusion", "switching") and pol.observations == ("field",)
    venv = AgentVecEnv(
        1, n_agents=100, controls=pol.controls, observations=pol.observations
    )
    vn = VecNormalize.load(str(run / "vecnormalize.pkl"), venv)
    vn.training = False
    model = PPO.load(run / "model.zip", device="cpu")
    obs = np.random.default_rng(0).uniform(0.01, 0.38, size=(500, 1)).astype(np.float32)
    net_in = (
        log_features(obs, pol.observations, pol.dim) if pol.features == "log" else obs
    )
    sb3, _ = model.predict(
        vn.normalize_obs(net_in.astype(np.float32)), deterministic=True
    )
    sb3 = np.clip(sb3, -1, 1)
    # Same network in float32 (torch) and float64 (numpy, float32 weights on disk).
    np.testing.assert_allclose(pol.normalized_action(obs), sb3, atol=1e-5)
    phys = pol.action_low + 0.5 * (sb3 + 1) * (pol.action_high - pol.action_low)
    span = pol.action_high - pol.action_low
    assert np.all(np.abs(pol(obs) - phys) <= 1e-5 * span)
    assert out.stat().st_size < 100_000


def test_mlp_policy_save_load_and_layout_checks(tmp_path):
    rng = np.random.default_rng(0)
    w = [rng.normal(size=(3, 8)), rng.normal(size=(8, 3))]
    b = [rng.normal(size=8), rng.normal(size=3)]
    pol = MLPPolicy(
        w,
        b,
        "tanh",
        [0, -1, -1],
        [1, 1, 1],
        observations=("field", "gradient"),
        controls=("diffusion", "drift"),
        dim=2,
        env_kwargs={"n_agents": 7},
        name="t",
    )
    path = tmp_path / "p.npz"
    pol.save(path)
    back = MLPPolicy.load(path)
    obs = rng.normal(size=(20, 3))
    np.testing.assert_allclose(
        back(obs), pol(obs), rtol=1e-5, atol=1e-6
    )  # float32 on disk
    a = pol(obs)
    assert a.shape == (20, 3) and a[:, 0].min() >= 0 and a[:, 0].max() <= 1
    assert back.env_kwargs == {"n_agents": 7}
    with pytest.raises(ValueError, match="shape \\(n, 3\\)"):
        pol(np.ones((4, 2)))
    with pytest.raises(ValueError, match="network input"):
        MLPPolicy(
            w,
            b,
            "tanh",
            [0],
            [1],
            observations=("field",),
            controls=("diffusion",),
            dim=2,
        )


def test_load_policy_unknown_name_lists_known_ones():
    with pytest.raises(ValueError, match="known: ") as err:
        load_policy("no_such_policy")
    for name in available_policies():
        assert name in str(err.value)


@pytest.mark.parametrize("name", available_policies())
def test_shipped_policies_load_and_act_like_the_laws(name):
    from swarm_envs.envs.coverage import CoverageEnv

    pol = load_policy(name)
    assert pol.env_kwargs and pol.info.get("script") in (
        "baselines/train_ppo.py",
        "baselines/train_es.py",
        "baselines/train_es_fields.py",
        "baselines/train_es_kinematic.py",
        "baselines/train_deepsets.py",
    )
    env = CoverageEnv(**{**pol.env_kwargs, "n_agents": 50})
    acting = pol.for_env(env)
    # A log_rel policy is given the field's minimum (a copy); others act as they are.
    # (the DeepSets neighbour policy too: it senses log(F / f_min)).
    assert acting is pol or (
        getattr(pol, "features", "log_rel") == "log_rel" and acting.f_min is not None
    )
    obs, _ = env.reset(seed=0)
    act = acting(obs)
    assert act.shape == env.action_space.shape and env.action_space.contains(act)
    # Shipped files stay small.
    assert (
        Path(__import__("swarm_envs").__file__).parent
        / "policies"
        / "weights"
        / f"{name}.npz"
    ).stat().st_size < 200_000


def test_benchmark_is_reproducible_for_a_fixed_seed(tmp_path):
    kw = {"n_agents": 300, "max_steps": 300}
    names = ["diffusion law", "reaction law", "random actions"]
    a = run_benchmark(
        names, seeds=3, seed=5, env_kwargs=kw, out=tmp_path / "a", verbose=False
    )
    b = run_benchmark(
        names,
        seeds=3,
        seed=5,
        env_kwargs=kw,
        out=tmp_path / "b",
        figure=False,
        verbose=False,
    )
    for ra, rb in zip(a, b):
        row_a, row_b = ra.row(), rb.row()
        for key in row_a:
            if key != "wall_s":
                assert row_a[key] == row_b[key] or (
                    row_a[key] != row_a[key] and row_b[key] != row_b[key]
                ), key
    assert (tmp_path / "a" / "benchmark.csv").read_text().count("\n") == 4
    assert (tmp_path / "a" / "benchmark.png").exists()
    c = run_benchmark(names, seeds=3, seed=6, env_kwargs=kw, out=None, verbose=False)
    assert c[0].final_mean != a[0].final_mean
    # The diffusion law beats random actions; analytic rows carry a spectral gap.
    assert a[0].final_mean < a[2].final_mean
    assert a[0].spectral_gap > 0 and np.isnan(a[2].spectral_gap)
    with pytest.raises(ValueError, match="unknown policy"):
        run_benchmark(["nope"], seeds=1, env_kwargs=kw, out=None, verbose=False)


def test_diffusion_law_for_env_matches_from_bounds():
    from swarm_envs.envs.coverage import CoverageEnv

    env = CoverageEnv(n_agents=10, controls=("diffusion",), d_max=0.5)
    law = DiffusionLaw.for_env(env)
    assert law.c == pytest.approx(0.5 * np.sqrt(env.field.min))
