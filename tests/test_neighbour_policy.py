"""The learned DeepSets neighbour policy: export, faces, invariance, and that it helps."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs
from swarm_envs import CoverageConfig, coverage_v2
from swarm_envs.policies import (
    DeepSetsPolicy,
    PolicyFileError,
    available_policies,
    load_policy,
)
from swarm_envs.wrappers import AgentVecEnv

ROOT = Path(__file__).resolve().parents[1]
NAME = "deepsets_neighbours"


def _kw(pol, n=300, **extra):
    kw = {k: v for k, v in pol.env_kwargs.items() if k not in ("dt", "max_steps")}
    return {**kw, "n_agents": n, "max_steps": 6, **extra}


@pytest.fixture(scope="module")
def pol():
    assert NAME in available_policies()
    p = load_policy(NAME)
    assert isinstance(p, DeepSetsPolicy)
    return p


def test_numpy_export_equals_the_torch_forward_pass(tmp_path):
    torch = pytest.importorskip("torch")
    sys.path.insert(0, str(ROOT / "baselines"))
    import train_deepsets as td

    args = td.parse_args(["--out", str(tmp_path / "p.npz"), "--k-neighbours", "5"])
    args.n_agents = 100
    torch.manual_seed(3)
    net = td.DeepSets(2, 7, 3, 16, 24)
    env = gym.make_vec(
        "swarm_envs/Coverage-v2",
        num_envs=1,
        sensing_radius=0.08,
        **td.env_kwargs(args),
    )
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=7), rng.uniform(0.5, 2, size=7)
    policy = td.to_numpy(net, mean, std, env, args, {}).for_env(env)
    obs, _ = env.reset(seed=1)
    flat = obs[0].astype(np.float64)
    policy.save(tmp_path / "p.npz")
    loaded = load_policy(tmp_path / "p.npz").for_env(env)
    from swarm_envs.core.sensing import neighbour_blocks
    from swarm_envs.policies.deepsets import own_features
    from swarm_envs.tasks.base import task_of

    task = task_of(env)[0]
    own = own_features(task.obs_layout.split(flat), policy.f_min, policy.q_floor)
    off, mask = neighbour_blocks(flat, task.obs_layout, 2)
    blocks = np.concatenate([off / task.sensing_radius, mask[..., None]], 2)
    with torch.no_grad():
        want = net(
            torch.as_tensor((own - mean) / std, dtype=torch.float32),
            torch.as_tensor(blocks, dtype=torch.float32),
        ).numpy()
    assert mask.all(1).any() and not mask.all(1).all()  # some sets are padded
    for p in (policy, loaded):
        np.testing.assert_allclose(p.network_output(flat), want, atol=2e-5)
    # The action map: clip(y, −1, 1) affinely onto D ∈ [0, d_max], a ∈ [−v_max, v_max].
    act = policy(flat)
    u = np.clip(want, -1, 1)
    np.testing.assert_allclose(act[:, 0], 0.5 * (u[:, 0] + 1), atol=1e-5)
    np.testing.assert_allclose(act[:, 1:], 30 * u[:, 1:], atol=1e-3)
    env.close()


def test_shipped_policy_is_small_and_records_its_training(pol):
    f = Path(swarm_envs.__file__).parent / "policies" / "weights" / f"{NAME}.npz"
    assert f.stat().st_size < 200_000
    assert pol.info["script"] == "baselines/train_deepsets.py"
    assert pol.env_kwargs["streams"] == "engine" and pol.k_neighbours == 8
    # The training fields are not the benchmark's held-out ones.
    assert all(not f.startswith("random:1000") for f in pol.info["fields"])
    assert "case1" not in pol.info["fields"]


@pytest.mark.parametrize("face", ["gym", "vector", "parallel", "agentvec"])
def test_shipped_policy_acts_on_every_face(pol, face):
    kw = _kw(pol)
    if face == "gym":
        env = gym.make("swarm_envs/Coverage-v2", **kw)
        obs, _ = env.reset(seed=0)
        act = pol.for_env(env)(obs)
        assert act.shape == env.action_space.shape and env.action_space.contains(act)
        env.step(act)
    elif face == "vector":
        env = gym.make_vec("swarm_envs/Coverage-v2", num_envs=2, **kw)
        obs, _ = env.reset(seed=0)
        act = pol.for_env(env)(obs)
        assert act.shape == (2, 300, 3)
        assert env.single_action_space.contains(act[1])
        env.step(act)
    elif face == "parallel":
        env = coverage_v2.parallel_env(**kw)
        obs, _ = env.reset(seed=0)
        acts = pol.for_env(env).act(obs)
        assert set(acts) == set(env.agents)
        a0 = env.agents[0]
        assert env.action_space(a0).contains(acts[a0])
        env.step(acts)
    else:
        env = AgentVecEnv(1, config=CoverageConfig.defaults(2).replace(**kw))
        obs = env.reset()
        act = pol.for_env(env)(obs)
        assert np.all(np.abs(act) <= 1) and act.shape == (300, 3)
        env.step(act)
    env.close()


def test_policy_is_permutation_invariant_over_neighbour_blocks(pol):
    env = gym.make("swarm_envs/Coverage-v2", **_kw(pol))
    obs, _ = env.reset(seed=2)
    acting = pol.for_env(env)
    sl = env.unwrapped.task.obs_layout.columns["neighbours"]
    k, d = pol.k_neighbours, pol.dim
    rng = np.random.default_rng(0)
    shuffled = obs.copy()
    blocks = shuffled[:, sl].reshape(-1, k, d + 1)
    for i in range(len(blocks)):  # (test only: a different order per agent)
        blocks[i] = blocks[i][rng.permutation(k)]
    shuffled[:, sl] = blocks.reshape(len(blocks), -1)
    assert not np.array_equal(shuffled, obs)
    np.testing.assert_allclose(acting(shuffled), acting(obs), atol=1e-5)
    # ... but it does read the neighbours: moving them changes the action.
    moved = obs.copy()
    moved[:, sl] = (blocks * np.r_[np.full(d, 0.5), 1.0]).reshape(len(blocks), -1)
    assert np.abs(acting(moved) - acting(obs)).max() > 1e-3
    env.close()


def test_bad_input_raises(pol, tmp_path):
    env = gym.make("swarm_envs/Coverage-v2", **_kw(pol, k_neighbours=4))
    with pytest.raises(ValueError, match="k_neighbours"):
        pol.for_env(env)
    with pytest.raises(ValueError, match="f_min"):
        pol(np.ones((3, pol.obs_size)))
    with pytest.raises(ValueError, match="shape"):
        pol.with_f_min(0.1)(np.ones((3, pol.obs_size + 1)))
    bad = tmp_path / "bad.npz"
    z = dict(
        np.load(Path(swarm_envs.__file__).parent / "policies/weights" / f"{NAME}.npz")
    )
    del z["rho_w0"]
    np.savez(bad, **z)
    with pytest.raises(PolicyFileError, match="rho_w0"):
        load_policy(bad)
    env.close()


def _final_tv(policy_for, pol, field, steps=60):
    env = gym.make_vec(
        "swarm_envs/Coverage-v2",
        num_envs=1,
        **_kw(pol, n=1500, field=field, max_steps=steps + 1),
    )
    policy = policy_for(env)
    obs, _ = env.reset(seed=5)
    for _ in range(steps):
        obs, _, _, _, info = env.step(policy(obs))
    env.close()
    return float(info["distance"][0] / info["floor"][0])


def test_beats_random_actions_on_a_held_out_field(pol):
    rng = np.random.default_rng(0)

    def random_for(env):
        from swarm_envs.tasks.base import task_of

        t = task_of(env)[0]
        return lambda o: rng.uniform(
            t.act_low, t.act_high, size=(*o.shape[:-1], 3)
        ).astype(np.float32)

    learned = _final_tv(pol.for_env, pol, "random:10000")
    rand = _final_tv(random_for, pol, "random:10000")
    assert learned < 0.6 * rand, (learned, rand)
    assert learned < 2.0  # within 2 floors after 60 steps


@pytest.mark.slow
def test_training_script_tiny_run(tmp_path):
    out = tmp_path / "p.npz"
    cmd = [
        sys.executable, str(ROOT / "baselines" / "train_deepsets.py"),
        "--out", str(out), "--rounds", "2", "--steps", "4", "--swarms", "1",
        "--n-agents", "200", "--k-neighbours", "4", "--keep", "16", "--epochs", "1",
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    p = load_policy(out)
    assert isinstance(p, DeepSetsPolicy) and p.k_neighbours == 4
    assert p.info["fields"] == ["random:0", "random:1"]
    assert out.with_suffix(".csv").read_text().count("\n") == 3  # header + 2 epochs
