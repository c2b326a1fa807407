"""Random-field family, the multi-field benchmark, training over random fields."""

import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_envs.benchmark import (
    HELD_OUT_FIELD_SEED,
    field_specs,
    reference_law,
    run_field_benchmark,
)
from swarm_envs.core.fields import (
    RANDOM_CONTRAST,
    RANDOM_MODES,
    as_field,
    random_field,
    random_field_params,
)
from swarm_envs.policies import available_policies, load_policy

ROOT = Path(__file__).resolve().parents[1]
PTS = np.random.default_rng(0).uniform(size=(200, 2))


# ------------------------------------------------------------------ the family
def test_random_field_is_deterministic_for_a_seed_and_varies_between_seeds():
    a, b, c = random_field(seed=3), random_field(seed=3), random_field(seed=4)
    np.testing.assert_array_equal(a.value(PTS), b.value(PTS))
    np.testing.assert_array_equal(a.gradient(PTS), b.gradient(PTS))
    assert not np.allclose(a.value(PTS), c.value(PTS))
    assert a.name == "random:3"
    # The name resolves to the same field, and the field pickles by its recipe.
    np.testing.assert_array_equal(as_field("random:3").value(PTS), a.value(PTS))
    back = pickle.loads(pickle.dumps(a))
    np.testing.assert_array_equal(back.value(PTS), a.value(PTS))


def test_random_fields_span_the_documented_contrast_and_modes():
    params = [random_field_params(s) for s in range(40)]
    contrasts = np.array([p[0] for p in params])
    modes = {p[1] for p in params}
    assert (
        contrasts.min() >= RANDOM_CONTRAST[0] and contrasts.max() <= RANDOM_CONTRAST[1]
    )
    assert contrasts.max() / contrasts.min() > 4  # varied, not one contrast
    assert modes == set(range(RANDOM_MODES[0], RANDOM_MODES[1] + 1))
    f = random_field(seed=5)
    assert f.max / f.min == pytest.approx(random_field_params(5)[0], rel=0.05)
    # Centred in log: √(max F · min F) = 1.
    assert np.sqrt(f.max * f.min) == pytest.approx(1.0, rel=0.02)
    # Overrides are honoured.
    assert random_field(seed=5, contrast=3.0).max / random_field(
        seed=5, contrast=3.0
    ).min == pytest.approx(3.0, rel=0.05)


@pytest.mark.parametrize(
    "kw, err, match",
    [
        ({"seed": -1}, ValueError, "seed"),
        ({"seed": 1.5}, TypeError, "seed"),
        ({"seed": 0, "contrast": 1.0}, ValueError, "contrast"),
        ({"seed": 0, "modes": 0}, ValueError, "modes"),
        ({"seed": 0, "modes": 2.0}, TypeError, "modes"),
    ],
)
def test_random_field_rejects_bad_input(kw, err, match):
    with pytest.raises(err, match=match):
        random_field(**kw)


def test_random_spec_parsing():
    with pytest.raises(ValueError, match="random:SEED"):
        as_field("random:x")
    assert field_specs("random:3", 7) == ["random:7", "random:8", "random:9"]
    assert field_specs("random:2")[0] == f"random:{HELD_OUT_FIELD_SEED}"
    assert field_specs("case1, random:4") == ["case1", "random:4"]
    with pytest.raises(ValueError, match="K ≥ 1"):
        field_specs("random:0")
    with pytest.raises(ValueError, match="field_seed"):
        field_specs("random:2", -1)
    with pytest.raises(ValueError, match="unknown field preset"):
        field_specs("nope")


def test_reference_law_follows_the_controls():
    assert reference_law(("diffusion",)) == "diffusion law"
    assert reference_law(("diffusion", "switching")) == "reaction law"
    assert reference_law(("diffusion", "drift", "switching")) == (
        "advection–diffusion law"
    )


# ------------------------------------------------------------- the benchmark
KW = {"n_agents": 200, "max_steps": 60}


def test_field_benchmark_is_deterministic_for_a_seed(tmp_path):
    pols = ["constant diffusion", "random actions"]
    a = run_field_benchmark(
        pols,
        "random:2",
        10,
        seeds=2,
        seed=3,
        env_kwargs=KW,
        out=tmp_path,
        verbose=False,
    )
    b = run_field_benchmark(
        pols, "random:2", 10, seeds=2, seed=3, env_kwargs=KW, out=None, verbose=False
    )
    assert a.fields == ["random:10", "random:11"]
    # The reference laws were added; every (field, policy) cell reproduces.
    assert set(a.results["random:10"]) == {
        *pols,
        "diffusion law",
        "advection–diffusion law",
    }
    assert a.references == {
        "constant diffusion": "diffusion law",
        "random actions": "advection–diffusion law",
    }
    for f in a.fields:
        for p in a.results[f]:
            np.testing.assert_array_equal(a.results[f][p].curve, b.results[f][p].curve)
    assert str(a.aggregate()) == str(b.aggregate())  # nan-safe comparison
    # Different fields give different tables; another batch seed other swarms.
    r = a.results
    assert (
        r["random:10"]["diffusion law"].final_mean
        != r["random:11"]["diffusion law"].final_mean
    )
    c = run_field_benchmark(
        pols, "random:1", 10, seeds=2, seed=4, env_kwargs=KW, out=None, verbose=False
    )
    assert (
        c.results["random:10"]["diffusion law"].final_mean
        != r["random:10"]["diffusion law"].final_mean
    )
    ratios = a.ratios("constant diffusion")["final"]
    assert ratios.shape == (2,) and np.all(ratios > 0)
    rows = (tmp_path / "fields.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 2 * 4
    assert "constant diffusion" in (tmp_path / "aggregate.csv").read_text()
    text = a.format()
    assert "### field random:11" in text and "### aggregate over 2 fields" in text
    with pytest.raises(ValueError, match="'field'"):
        run_field_benchmark(pols, "random:1", env_kwargs={"field": "case1"}, out=None)


def test_cli_benchmark_over_random_fields(tmp_path, capsys):
    from swarm_envs.cli import main

    args = ["benchmark", "--policies", "constant diffusion", "--n-agents", "100"]
    args += ["--max-steps", "20", "--seeds", "1", "--out", str(tmp_path)]
    assert main([*args, "--fields", "random:1", "--field-seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "### field random:3" in out and "aggregate over 1 fields" in out
    assert (tmp_path / "fields.csv").exists()
    with pytest.raises(SystemExit):
        main([*args, "--field-seed", "3"])  # --field-seed needs --fields


# ------------------------------------------------------- training over fields
def test_random_field_vec_env_rotates_fields_between_episodes():
    pytest.importorskip("stable_baselines3")
    from swarm_envs.tasks.base import task_of
    from swarm_envs.wrappers.sb3 import RandomFieldVecEnv

    env = RandomFieldVecEnv(
        2,
        1,
        field_seeds=range(0, 50),
        seed=1,
        n_agents=30,
        max_steps=3,
        controls=("diffusion",),
        observations=("field",),
    )
    assert env.num_envs == 60 and env.controls == ("diffusion",)
    assert task_of(env)[0] is env.task
    first = list(env.field_seeds_now)
    obs = env.reset()
    assert obs.shape == (60, 1)
    for _ in range(3):
        env.step_async(np.zeros((60, 1), np.float32))
        obs, _, done, infos = env.step_wait()
    assert done.all() and len(infos) == 60 and "terminal_observation" in infos[0]
    assert env.field_seeds_now != first and len(env.fields_seen) == 4
    assert all(0 <= s < 50 for s in env.fields_seen)
    # The same seed draws the same fields.
    again = RandomFieldVecEnv(2, 1, field_seeds=range(0, 50), seed=1, n_agents=30)
    assert again.field_seeds_now == first
    with pytest.raises(ValueError, match="n_fields"):
        RandomFieldVecEnv(0)
    with pytest.raises(ValueError, match="field"):
        RandomFieldVecEnv(1, field="case1")
    with pytest.raises(ValueError, match="field_seeds"):
        RandomFieldVecEnv(1, field_seeds=[])


# ------------------------------------------------- log(F / f_min) features
def _law_as_power_law(d_max: float = 1.0, k: float = 2.0):
    """A no-hidden-layer log_rel/log-output MLP that is the diffusion law exactly."""
    from swarm_envs.policies import MLPPolicy

    # Network output 1 − u/(2k) with u = log(F / f_min): D = d_max·exp(−u/2).
    return MLPPolicy(
        [np.array([[-1.0 / (2 * k)]])],
        [np.array([1.0])],
        "identity",
        np.array([0.0]),
        np.array([d_max]),
        features="log_rel",
        output="log",
        output_scale=k,
        name="law_as_mlp",
    )


@pytest.mark.parametrize("field", ["random:3", "random:7", "case1"])
def test_log_rel_policy_takes_f_min_where_the_law_does(field):
    from swarm_envs.envs.coverage import CoverageVectorEnv
    from swarm_envs.policies import DiffusionLaw
    from swarm_envs.wrappers import AgentVecEnv

    kw = {"field": field, "n_agents": 40, "controls": ("diffusion",)}
    kw["observations"] = ("field",)
    pol = _law_as_power_law(d_max=0.8)
    for env in (CoverageVectorEnv(2, d_max=0.8, **kw), AgentVecEnv(2, d_max=0.8, **kw)):
        law, acting = DiffusionLaw.for_env(env), pol.for_env(env)
        assert acting.f_min == pytest.approx(law.c**2 / 0.8**2, rel=1e-12)
        obs = np.linspace(acting.f_min, 3.0 * acting.f_min + 1.0, 50)[:, None]
        # One function of F / f_min is the law on every field (and on both faces:
        # physical actions, and AgentVecEnv's normalised ones).
        np.testing.assert_allclose(acting(obs), law(obs), rtol=1e-5, atol=1e-6)
    assert pol.f_min is None  # for_env returned a copy


def test_log_rel_policy_without_f_min_is_a_clear_error(tmp_path):
    pol = _law_as_power_law()
    with pytest.raises(ValueError, match="f_min"):
        pol(np.array([[0.5]]))
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="f_min"):
            pol.with_f_min(bad)
    with pytest.raises(ValueError, match="output"):
        type(pol)(pol.weights, pol.biases, "identity", [0.0], [1.0], output="exp")
    with pytest.raises(ValueError, match="output_scale"):
        type(pol)(pol.weights, pol.biases, "identity", [0.0], [1.0], output_scale=0)
    # The record keeps the transform and the output map, not a field's minimum.
    pol.save(tmp_path / "p.npz")
    back = load_policy(tmp_path / "p.npz")
    assert (back.features, back.output, back.output_scale) == ("log_rel", "log", 2.0)
    assert back.f_min is None
    obs = np.array([[0.3], [1.0], [4.0]])
    np.testing.assert_allclose(
        back.with_f_min(0.3)(obs), pol.with_f_min(0.3)(obs), rtol=1e-6
    )
    # D = d_max·√(f_min / F): 1, √0.3, √0.075.
    np.testing.assert_allclose(
        pol.with_f_min(0.3)(obs)[:, 0], np.sqrt(0.3 / obs[:, 0]), rtol=1e-5
    )


def test_field_benchmark_gives_a_log_rel_policy_each_fields_minimum(tmp_path):
    # The law written as a log_rel power law acts like the law on every field (its
    # f_min comes from each benchmark env), so its rows match the law's.
    path = tmp_path / "law_as_mlp.npz"
    _law_as_power_law().save(path)
    fb = run_field_benchmark(
        [str(path)],
        "random:2",
        20,
        seeds=1,
        seed=5,
        env_kwargs=KW,
        out=None,
        verbose=False,
    )
    for f in fb.fields:
        mine, law = fb.results[f][str(path)], fb.results[f]["diffusion law"]
        np.testing.assert_allclose(mine.curve, law.curve, rtol=2e-3, atol=1e-4)
    np.testing.assert_allclose(fb.ratios(str(path))["final"], 1.0, rtol=2e-3)


def test_log_rel_training_features_use_each_slots_own_field():
    pytest.importorskip("stable_baselines3")
    from swarm_envs.wrappers.sb3 import LogActions, LogFeatures, RandomFieldVecEnv

    base = RandomFieldVecEnv(
        2,
        1,
        field_seeds=range(0, 50),
        seed=2,
        n_agents=20,
        max_steps=2,
        controls=("diffusion",),
        observations=("field",),
    )
    env = LogFeatures(base, relative=True)
    fmins = [random_field(seed=s).min for s in base.field_seeds_now]
    np.testing.assert_allclose(env.slot_f_min(), np.repeat(fmins, 20))
    raw = base.reset()
    obs = env._tf(raw)
    np.testing.assert_allclose(
        obs[:, 0], np.log(raw[:, 0] / np.repeat(fmins, 20)), rtol=1e-5, atol=1e-6
    )
    assert obs.min() >= -1e-6  # F ≥ f_min on its own field
    acts = LogActions(env, 2.0)
    np.testing.assert_allclose(
        acts.to_env(np.array([[1.0], [0.0], [-1.0], [3.0]]))[:, 0],
        2 * np.exp(2.0 * np.array([0.0, -1.0, -2.0, 0.0])) - 1,
        rtol=1e-6,
    )
    with pytest.raises(ValueError, match="scale"):
        LogActions(env, 0.0)
    # At the episode end the fields change; terminal observations keep the old f_min.
    raw_terminal = []
    step_wait = base.step_wait

    def recording_step_wait():
        out = step_wait()
        if "terminal_observation" in out[3][0]:
            raw_terminal[:] = [np.array(i["terminal_observation"]) for i in out[3]]
        return out

    base.step_wait = recording_step_wait
    acts.reset()
    for _ in range(2):
        acts.step_async(np.zeros((40, 1), np.float32))
        obs, _, done, infos = acts.step_wait()
    assert done.all()
    new = [random_field(seed=s).min for s in base.field_seeds_now]
    assert not np.allclose(new, fmins)
    np.testing.assert_allclose(env.slot_f_min(), np.repeat(new, 20))
    term = np.array([i["terminal_observation"] for i in infos])[:, 0]
    f_term = np.array(raw_terminal)[:, 0]
    np.testing.assert_allclose(
        term, np.log(f_term / np.repeat(fmins, 20)), rtol=1e-5, atol=1e-5
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    "setting",
    [
        "diffusion_random_fields",
        "diffusion_random_fields_rel",
        "diffusion_random_fields_powerlaw",
    ],
)
def test_training_over_random_fields_end_to_end(tmp_path, setting):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "p.npz"
    cmd = [sys.executable, str(ROOT / "baselines" / "train_ppo.py")]
    cmd += ["--setting", setting, "--total-timesteps", "4000"]
    cmd += ["--n-agents", "50", "--max-steps", "20", "--eval-swarms", "1"]
    cmd += ["--eval-every", "2000", "--run-dir", str(tmp_path / "runs")]
    cmd += ["--run-name", "rf", "--export", str(out), "--no-progress"]
    # Tiny evaluations too: the setting's eval_env asks for the full benchmark task.
    hp = tmp_path / "hp.yml"
    import yaml

    table = yaml.safe_load((ROOT / "baselines" / "hyperparams" / "ppo.yml").read_text())
    table[setting]["eval_env"] = {"n_agents": 50, "max_steps": 20}
    table[setting]["fields"]["n_fields"] = 2
    hp.write_text(yaml.safe_dump(table))
    proc = subprocess.run(
        [*cmd, "--hyperparams", str(hp)], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((tmp_path / "runs" / "rf" / "train_info.json").read_text())
    assert info["fields"]["fields_seen"] >= 2
    assert info["fields"]["train_seeds"][1] <= HELD_OUT_FIELD_SEED
    pol = __import__("swarm_envs").policies.MLPPolicy.load(out)
    assert pol.env_kwargs["field"] == "random" and pol.controls == ("diffusion",)
    assert pol.features == table[setting]["features"]
    assert pol.output == table[setting].get("output", "linear")
    probe = pol.info["probe"]
    acting = pol.with_f_min(probe["f_min"]) if pol.features == "log_rel" else pol
    np.testing.assert_allclose(
        acting(np.array(probe["obs"])),
        np.array(probe["actions"]),
        rtol=1e-4,
        atol=1e-5,
    )


# -------------------------------------------------------------- shipped policy
@pytest.mark.skipif(
    "diffusion_random_fields" not in available_policies(),
    reason="generalising policy not shipped",
)
def test_shipped_random_field_policy_matches_its_training_time_actions():
    pol = load_policy("diffusion_random_fields")
    probe = pol.info["probe"]
    obs = np.array(probe["obs"])
    acting = pol.with_f_min(probe["f_min"]) if pol.features == "log_rel" else pol
    np.testing.assert_allclose(
        acting(obs), np.array(probe["actions"]), rtol=1e-4, atol=1e-5
    )
    f = pol.info["fields"]
    assert f["train_seeds"][1] <= f["held_out_from"] == HELD_OUT_FIELD_SEED
    assert all(v < HELD_OUT_FIELD_SEED for v in f["validation_seeds"])
    from swarm_envs.tasks.config import CoverageConfig

    CoverageConfig.from_dict(pol.env_kwargs)  # a complete, valid config record
    path = Path(__import__("swarm_envs").__file__).parent / "policies" / "weights"
    assert (path / "diffusion_random_fields.npz").stat().st_size < 1_000_000

    def obs_of(f, t=0.5):
        """Observations of the policy's layout at field values f (and t/T = t)."""
        cols = {"field": np.asarray(f, dtype=np.float64), "time": np.full(len(f), t)}
        return np.stack([cols[o] for o in pol.observations], axis=1)

    # It acts as a decreasing function of F (the law's shape), on any field, at
    # any time of the episode.
    for t in (0.0, 0.5, 1.0):
        d = acting(obs_of([0.2, 0.5, 1.0, 2.0, 5.0], t))[:, 0]
        assert np.all(np.diff(d) <= 1e-6) and d[0] > d[-1]
    if pol.features == "log_rel":
        # Told the field's minimum, it is a function of F / f_min alone.
        f = np.array([1.0, 2.0, 4.0])
        np.testing.assert_allclose(
            pol.with_f_min(0.1)(obs_of(0.1 * f)),
            pol.with_f_min(0.3)(obs_of(0.3 * f)),
            rtol=1e-5,
        )


@pytest.mark.slow
@pytest.mark.parametrize("time_input", [False, True])
def test_es_over_random_fields_end_to_end(tmp_path, time_input):
    out = tmp_path / "esf.npz"
    cmd = [sys.executable, str(ROOT / "baselines" / "train_es_fields.py")]
    cmd += ["--out", str(out), "--generations", "2", "--pairs", "1", "--fields", "2"]
    cmd += ["--n-agents", "40", "--max-steps", "20", "--eval-every", "1"]
    cmd += ["--eval-swarms", "1"] + (["--time"] if time_input else [])
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    pol = load_policy(out)
    want = ("field", "time") if time_input else ("field",)
    assert pol.observations == want and pol.controls == ("diffusion",)
    assert pol.env_kwargs["field"] == "random" and pol.config is not None
    f = pol.info["fields"]
    assert f["fields_seen"] == 4 and f["train_seeds"][1] <= HELD_OUT_FIELD_SEED
    assert all(v < HELD_OUT_FIELD_SEED for v in f["validation_seeds"])
    import csv

    with open(tmp_path / "esf.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["generation"]) for r in rows] == [0, 1, 2]
    assert float(rows[-1]["exponent"]) != 0.0  # ES moved θ from the constant start
    chosen = rows[pol.info["selected_generation"]]
    assert float(chosen["validation_late"]) == pol.info["selected_validation_late"]
    probe = pol.info["probe"]
    acting = pol.with_f_min(probe["f_min"])
    np.testing.assert_allclose(
        acting(np.array(probe["obs"])), np.array(probe["actions"]), atol=1e-6
    )
    # The numpy policy is the recorded power law, capped at d_max.
    law = pol.info["law"]
    assert law["exponent"] == pytest.approx(float(chosen["exponent"]))
    u = np.array([1.0, 2.0, 5.0, 30.0])
    tau = np.array([0.0, 0.3, 0.7, 1.0])
    obs = np.c_[0.2 * u, tau] if time_input else (0.2 * u)[:, None]
    gamma = law.get("log_gain_slope", 0.0) if time_input else 0.0
    d = np.minimum(1.0, np.exp(law["log_gain"] + gamma * tau) * u ** law["exponent"])
    np.testing.assert_allclose(pol.with_f_min(0.2)(obs)[:, 0], d, rtol=1e-5)
