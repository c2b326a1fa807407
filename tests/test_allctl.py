"""All three controls: residual policies on the advection–diffusion law."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_envs.envs.coverage import CoverageVectorEnv
from swarm_envs.policies import (
    AdvectionDiffusionLaw,
    MLPPolicy,
    available_policies,
    load_policy,
)
from swarm_envs.policies.learned import residual_law

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = {
    "controls": ("diffusion", "drift", "switching"),
    "observations": ("field", "gradient", "time"),
}
SHIPPED = "all_controls_residual"
PPO_SETTING = "all_controls_residual_ppo"


def _obs(n=64, seed=3):
    env = CoverageVectorEnv(1, n_agents=n, **LAYOUT)
    obs, _ = env.reset(seed=seed)
    return env, obs[0]


def _residual_policy(law, scale, seed=0, bound=2.0, window=None):
    """A random tanh MLP (4 → 8 → 4) whose output is scaled by ``scale``."""
    rng = np.random.default_rng(seed)
    env, _ = _obs(4)
    w = [rng.normal(size=(4, 8)), scale * rng.normal(size=(8, 4))]
    b = [rng.normal(size=8), scale * rng.normal(size=4)]
    return MLPPolicy(
        w,
        b,
        "tanh",
        env.task.act_layout.low,
        env.task.act_layout.high,
        observations=LAYOUT["observations"],
        controls=LAYOUT["controls"],
        residual_of={
            "law": "advection–diffusion law",
            "params": law,
            "bound": bound,
            **({} if window is None else {"window": window}),
        },
    )


def test_zero_residual_is_the_law_exactly():
    env, obs = _obs()
    law = AdvectionDiffusionLaw.for_env(env)
    pol = _residual_policy(law.params, scale=0.0)
    np.testing.assert_allclose(pol(obs), law(obs), rtol=0, atol=2e-6)
    # ... and not when the residual is not zero.
    assert np.abs(_residual_policy(law.params, scale=1.0)(obs) - law(obs)).max() > 0.01


def test_residual_policy_round_trips_through_npz(tmp_path):
    env, obs = _obs()
    pol = _residual_policy(AdvectionDiffusionLaw.for_env(env).params, scale=0.5)
    pol.save(tmp_path / "r.npz")
    back = load_policy(tmp_path / "r.npz")
    assert back.residual_of == pol.residual_of
    # Weights are stored as float32: equal to round-off.
    np.testing.assert_allclose(back(obs), pol(obs), rtol=1e-5, atol=1e-5)
    # The residual is clipped to ±bound before it is added; actions stay in bounds.
    big = _residual_policy({"c1": 0.01, "c2": 0.1}, scale=100.0, bound=0.5)
    u = big.normalized_action(obs)
    base = big.normalize_physical(big._law(obs))
    assert np.all(np.abs(u - base) <= 0.5 + 1e-6) and np.all(np.abs(u) <= 1.0)


def test_windowed_residual_is_the_law_from_the_window_on():
    env, obs = _obs()
    law = AdvectionDiffusionLaw.for_env(env)
    pol = _residual_policy(law.params, scale=1.0, window=0.2)
    late, early = obs.copy(), obs.copy()
    late[:, 3], early[:, 3] = 0.2, 0.1999
    np.testing.assert_allclose(pol(late), law(late), rtol=0, atol=2e-6)
    assert np.abs(pol(early) - law(early)).max() > 0.01


@pytest.mark.parametrize(
    "rec, match",
    [
        ({"law": "diffusion law", "params": {"c": 1.0}, "bound": 1.0}, "law"),
        ({"law": "advection–diffusion law", "params": {"c1": 1.0}, "bound": 1}, "c1"),
        (
            {
                "law": "advection–diffusion law",
                "params": {"c1": 0, "c2": 1},
                "bound": 0,
            },
            "bound",
        ),
    ],
)
def test_bad_residual_record_is_rejected(rec, match):
    with pytest.raises(ValueError, match=match):
        residual_law(rec, LAYOUT["observations"], LAYOUT["controls"], 2)
    ok = {"law": "advection–diffusion law", "params": {"c1": 0, "c2": 1}, "bound": 1}
    with pytest.raises(ValueError, match="window"):
        residual_law(
            {**ok, "window": 1.5}, LAYOUT["observations"], LAYOUT["controls"], 2
        )
    with pytest.raises(ValueError, match="time"):
        residual_law(
            {**ok, "window": 0.5}, ("field", "gradient"), LAYOUT["controls"], 2
        )


def test_residual_wrapper_matches_the_numpy_policy():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from swarm_envs.wrappers import AgentVecEnv
    from swarm_envs.wrappers.sb3 import LogFeatures, ResidualActions, build_policy

    venv = AgentVecEnv(1, n_agents=32, max_steps=5, **LAYOUT)
    rec = {
        "law": "advection–diffusion law",
        "params": AdvectionDiffusionLaw.for_env(venv).params,
        "bound": 2.0,
    }
    res = ResidualActions(venv, rec)
    assert res.action_space.high[0] == 2.0
    env = LogFeatures(res)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=32, seed=1, device="cpu")
    pol = build_policy(model, None, venv, "r", {}, {}, "log", residual_of=rec)
    raw = res.reset()
    u, _ = model.predict(env._tf(raw), deterministic=True)
    np.testing.assert_allclose(
        pol.normalized_action(raw), res.compose(raw, u), rtol=1e-5, atol=1e-5
    )
    # With a window, training episodes are cut after ⌈w · max_steps⌉ steps.
    cut = ResidualActions(venv, {**rec, "window": 0.4})
    assert cut.episode_steps == 2
    obs = cut.reset()
    zero = np.zeros((venv.num_envs, 4), dtype=np.float32)
    for step in (1, 2, 3):
        cut.step_async(zero)
        obs, _, done, infos = cut.step_wait()
        assert done.all() == (step == 2) and done.any() == (step == 2)
        if step == 2:
            assert infos[0]["TimeLimit.truncated"] is True
            assert infos[0]["terminal_observation"][3] == pytest.approx(2 / 5)
            assert obs[0, 3] == 0.0  # a new episode from t = 0
    assert obs[0, 3] == pytest.approx(1 / 5)


@pytest.mark.slow
def test_residual_training_end_to_end(tmp_path):
    pytest.importorskip("stable_baselines3")
    import yaml

    out = tmp_path / "p.npz"
    table = yaml.safe_load((ROOT / "baselines" / "hyperparams" / "ppo.yml").read_text())
    table[PPO_SETTING]["eval_env"] = {"n_agents": 40, "max_steps": 20}
    table[PPO_SETTING]["batch_size"] = 256
    hp = tmp_path / "hp.yml"
    hp.write_text(yaml.safe_dump(table))
    cmd = [sys.executable, str(ROOT / "baselines" / "train_ppo.py")]
    cmd += ["--setting", PPO_SETTING, "--total-timesteps", "6000", "--n-agents", "40"]
    cmd += ["--max-steps", "20", "--eval-swarms", "1", "--eval-every", "2000"]
    cmd += ["--run-dir", str(tmp_path / "runs"), "--run-name", "r", "--no-progress"]
    cmd += ["--export", str(out), "--hyperparams", str(hp)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((tmp_path / "runs" / "r" / "train_info.json").read_text())
    assert info["residual_of"]["law"] == "advection–diffusion law"
    rows = (tmp_path / "runs" / "r" / "eval.csv").read_text().splitlines()
    assert "time_to_floor" in rows[0]
    final = MLPPolicy.load(tmp_path / "runs" / "r" / "final_policy.npz")
    assert final.residual_of == info["residual_of"]
    pol = MLPPolicy.load(out)
    assert pol.residual_of == info["residual_of"]
    probe = pol.info["probe"]
    np.testing.assert_allclose(
        pol(np.array(probe["obs"])), np.array(probe["actions"]), rtol=1e-4, atol=1e-5
    )


@pytest.mark.skipif(SHIPPED not in available_policies(), reason="not shipped")
def test_shipped_residual_policy_matches_its_training_time_actions():
    pol = load_policy(SHIPPED)
    assert pol.residual_of is not None and pol.controls == LAYOUT["controls"]
    probe = pol.info["probe"]
    obs = np.array(probe["obs"])
    np.testing.assert_allclose(
        pol(obs), np.array(probe["actions"]), rtol=1e-4, atol=1e-5
    )
    # The stored law is the one of the training task's bounds.
    env = CoverageVectorEnv(1, n_agents=4, **LAYOUT)
    law = AdvectionDiffusionLaw.for_env(env).params
    for k, v in pol.residual_of["params"].items():
        assert v == pytest.approx(law[k], rel=1e-9)
    path = Path(__import__("swarm_envs").__file__).parent / "policies" / "weights"
    assert (path / f"{SHIPPED}.npz").stat().st_size < 1_000_000
    # It is not the law: the learned correction changes the actions.
    assert np.abs(pol(obs) - AdvectionDiffusionLaw.for_env(env)(obs)).max() > 1e-3


@pytest.mark.slow
def test_es_training_end_to_end(tmp_path):
    out = tmp_path / "es.npz"
    cmd = [sys.executable, str(ROOT / "baselines" / "train_es.py"), "--out", str(out)]
    cmd += ["--generations", "2", "--pairs", "2", "--n-agents", "50"]
    cmd += ["--swarms", "1", "--max-steps", "30", "--hidden", "4"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    pol = load_policy(out)
    assert pol.residual_of["window"] == 0.2 and pol.info["algorithm"].startswith("Open")
    rows = (tmp_path / "es.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("generation")
    probe = pol.info["probe"]
    obs = np.array(probe["obs"])
    np.testing.assert_allclose(pol(obs), np.array(probe["actions"]), atol=1e-5)
    # After the window the policy is the stored law; before it, not (ES moved it).
    law = residual_law(pol.residual_of, pol.observations, pol.controls, 2)
    late = obs[:, 3] >= 0.2
    np.testing.assert_allclose(pol(obs)[late], law(obs)[late], atol=2e-6)
    assert np.abs(pol(obs)[~late] - law(obs)[~late]).max() > 1e-4


@pytest.mark.slow
def test_es_training_over_random_fields(tmp_path):
    out = tmp_path / "rf.npz"
    cmd = [sys.executable, str(ROOT / "baselines" / "train_es.py"), "--out", str(out)]
    cmd += ["--field", "random", "--law-params", "0,1", "--generations", "2"]
    cmd += ["--pairs", "1", "--n-agents", "40", "--swarms", "1", "--max-steps", "20"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    pol = load_policy(out)
    assert pol.env_kwargs["field"] == "random"
    assert pol.residual_of["params"] == {"c1": 0.0, "c2": 1.0}
    assert pol.config is not None  # a valid config record


def test_for_env_residual_takes_the_law_of_each_field():
    """params 'for_env': no stored constants; the base law is each env's own."""
    pol = _residual_policy("for_env", scale=0.0)
    env, obs = _obs()
    with pytest.raises(ValueError, match="for_env"):
        pol(obs)
    for field in ("case1", "random:5003"):
        env = CoverageVectorEnv(1, n_agents=64, field=field, **LAYOUT)
        obs, _ = env.reset(seed=1)
        law = AdvectionDiffusionLaw.for_env(env)
        got = pol.for_env(env)(obs[0])
        np.testing.assert_allclose(got, law(obs[0]), rtol=0, atol=2e-6)
    # The two fields' laws differ (case 1: c2 = 0.118; the family: c2 = 1), so the
    # policy is not one fixed law.
    a = pol.for_env(CoverageVectorEnv(1, n_agents=4, **LAYOUT))(obs[0])
    assert np.abs(a - got).max() > 0.1
    # An unknown params string is rejected.
    with pytest.raises(ValueError, match="c1"):
        _residual_policy("from_somewhere", scale=0.0)


@pytest.mark.slow
def test_es_training_for_env_log_rel_linear(tmp_path):
    out = tmp_path / "lin.npz"
    cmd = [sys.executable, str(ROOT / "baselines" / "train_es.py"), "--out", str(out)]
    cmd += ["--field", "random", "--law-params", "for_env", "--features", "log_rel"]
    cmd += ["--hidden", "0", "--generations", "2", "--pairs", "2", "--n-agents", "40"]
    cmd += ["--swarms", "1", "--max-steps", "20", "--window", "0.25"]
    cmd += ["--horizon", "0.5", "--objective", "soft-time"]
    cmd += ["--fields-per-generation", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    pol = load_policy(out)
    assert pol.residual_of["params"] == "for_env" and pol.features == "log_rel"
    assert len(pol.weights) == 1  # a linear residual
    probe = pol.info["probe"]
    env = CoverageVectorEnv(1, n_agents=4, field=probe["field"], **LAYOUT)
    obs = np.array(probe["obs"])
    np.testing.assert_allclose(
        pol.for_env(env)(obs), np.array(probe["actions"]), atol=1e-5
    )
    rows = (tmp_path / "lin.csv").read_text().splitlines()
    assert len(rows) == 3


RANDOM_SHIPPED = "all_controls_random_fields"


@pytest.mark.skipif(RANDOM_SHIPPED not in available_policies(), reason="not shipped")
def test_shipped_random_field_residual_matches_its_training_time_actions():
    pol = load_policy(RANDOM_SHIPPED)
    assert pol.residual_of["params"] == "for_env" and pol.features == "log_rel"
    assert pol.controls == LAYOUT["controls"]
    assert pol.observations == LAYOUT["observations"]
    assert pol.env_kwargs["field"] == "random" and pol.config is not None
    probe = pol.info["probe"]
    env = CoverageVectorEnv(1, n_agents=4, field=probe["field"], **LAYOUT)
    obs = np.array(probe["obs"])
    np.testing.assert_allclose(
        pol.for_env(env)(obs), np.array(probe["actions"]), rtol=1e-4, atol=1e-5
    )
    path = Path(__import__("swarm_envs").__file__).parent / "policies" / "weights"
    assert (path / f"{RANDOM_SHIPPED}.npz").stat().st_size < 1_000_000
    # Before its window's end it is not the field's law; after it, it is.
    law = AdvectionDiffusionLaw.for_env(env)
    early = obs[:, 3] < pol.residual_of["window"]
    assert np.abs(pol.for_env(env)(obs)[early] - law(obs)[early]).max() > 1e-3
    np.testing.assert_allclose(
        pol.for_env(env)(obs)[~early], law(obs)[~early], rtol=0, atol=2e-6
    )


@pytest.mark.slow
def test_es_init_drift_gain_starts_from_that_gain(tmp_path):
    """--init-drift-gain g: in the window the drift is g times the law's (lr 0)."""
    out = tmp_path / "g.npz"
    cmd = [sys.executable, str(ROOT / "baselines" / "train_es.py"), "--out", str(out)]
    cmd += ["--field", "random", "--law-params", "for_env", "--features", "log_rel"]
    cmd += ["--hidden", "0", "--init-drift-gain", "2", "--lr", "0"]
    cmd += ["--generations", "1", "--pairs", "1", "--n-agents", "40", "--swarms", "1"]
    cmd += ["--max-steps", "20", "--window", "0.25"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    pol = load_policy(out)
    env = CoverageVectorEnv(1, n_agents=4, field=pol.info["probe"]["field"], **LAYOUT)
    obs = np.array(pol.info["probe"]["obs"])
    act, law = pol.for_env(env)(obs), AdvectionDiffusionLaw.for_env(env)(obs)
    early = obs[:, 3] < 0.25
    np.testing.assert_allclose(act[early, 1:3], 2 * law[early, 1:3], atol=1e-4)
    np.testing.assert_allclose(act[early][:, [0, 3]], law[early][:, [0, 3]], atol=1e-5)
    np.testing.assert_allclose(act[~early], law[~early], atol=2e-6)
