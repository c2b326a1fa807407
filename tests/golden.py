"""Seeded golden trajectories of every face and task (recorded before refactors).

``python tests/golden.py`` records ``tests/data/golden.npz`` from the current code;
``tests/test_golden.py`` asserts that the same seeds and actions still give identical
positions, observations, rewards and infos. Record anew only when a change of what
an env computes also bumps its id's version.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import coverage_v0, graph_coverage_v0

PATH = Path(__file__).parent / "data" / "golden.npz"
STEPS = 6


def _actions(space: Any, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    low, high = space.low, space.high
    return [rng.uniform(low, high).astype(np.float32) for _ in range(n)]


def _info_vals(info: dict[str, Any], keys: tuple[str, ...]) -> list[float]:
    return [float(np.asarray(info[k]).ravel()[0]) for k in keys]


def coverage_gym(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    env = gym.make("swarm_envs/Coverage-v0", **kw).unwrapped
    obs, info = env.reset(seed=3)
    acts = _actions(env.action_space, np.random.default_rng(7), STEPS)
    pos, rew, dist, obss = [env.positions], [], [info["distance"]], [obs]
    for a in acts:
        obs, r, _, _, info = env.step(a)
        pos.append(env.positions)
        rew.append(r)
        dist.append(info["distance"])
        obss.append(obs)
    return {
        "positions": np.stack(pos),
        "active": env.active,
        "obs": np.stack(obss),
        "rewards": np.asarray(rew),
        "distance": np.asarray(dist),
    }


def coverage_vector(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    env = gym.make_vec("swarm_envs/Coverage-v0", num_envs=3, max_steps=3, **kw)
    obs, info = env.reset(seed=5)
    acts = _actions(env.action_space, np.random.default_rng(8), STEPS)
    pos, rew, dist, obss, trunc = [env.positions], [], [info["distance"]], [obs], []
    for a in acts:
        obs, r, _, tr, info = env.step(a)
        pos.append(env.positions)
        rew.append(r)
        trunc.append(tr)
        dist.append(info["distance"])
        obss.append(obs)
    return {
        "positions": np.stack(pos),
        "obs": np.stack(obss),
        "rewards": np.stack(rew),
        "truncated": np.stack(trunc),
        "distance": np.stack(dist),
    }


def coverage_parallel(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    env = coverage_v0.parallel_env(**kw)
    obs, _ = env.reset(seed=11)
    agents = list(env.possible_agents)
    space = env.action_space(agents[0])
    rng = np.random.default_rng(9)
    pos, rew, obss = [env.positions], [], [np.stack([obs[a] for a in agents])]
    for _ in range(STEPS):
        acts = {
            a: rng.uniform(space.low, space.high).astype(np.float32) for a in agents
        }
        obs, r, _, _, _infos = env.step(acts)
        pos.append(env.positions)
        rew.append([r[a] for a in agents])
        obss.append(np.stack([obs[a] for a in agents]))
    return {
        "positions": np.stack(pos),
        "obs": np.stack(obss),
        "rewards": np.asarray(rew),
        "state": env.state(),
    }


def coverage_aec(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    env = coverage_v0.env(**kw)
    env.reset(seed=13)
    rng = np.random.default_rng(10)
    rews = []
    for agent in env.agent_iter(STEPS * len(env.possible_agents)):
        _obs, r, term, trunc, _ = env.last()
        rews.append(r)
        space = env.action_space(agent)
        env.step(None if term or trunc else rng.uniform(space.low, space.high))
    return {"positions": env.unwrapped.positions, "rewards": np.asarray(rews)}


def agent_vec(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    from swarm_envs.wrappers import AgentVecEnv

    # version=0: the recorded trajectory is Coverage-v0's (AgentVecEnv defaults to
    # Coverage-v2's since v2; a "version" in kw overrides this)
    env = AgentVecEnv(2, **{"version": 0, "max_steps": 3, **kw})
    env.seed(17)
    obs = env.reset()
    rng = np.random.default_rng(12)
    pos, rew, obss, dones = [env.positions], [], [obs], []
    for _ in range(STEPS):
        a = rng.uniform(-1, 1, (env.num_envs, *env.action_space.shape)).astype(
            np.float32
        )
        obs, r, d, _ = env.step(a)
        pos.append(env.positions)
        rew.append(r)
        obss.append(obs)
        dones.append(d)
    return {
        "positions": np.stack(pos),
        "obs": np.stack(obss),
        "rewards": np.stack(rew),
        "dones": np.stack(dones),
    }


def graph_gym(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    env = gym.make("swarm_envs/GraphCoverage-v0", **kw).unwrapped
    obs, info = env.reset(seed=19)
    acts = _actions(env.action_space, np.random.default_rng(14), STEPS)
    pos, rew, obss, dist = [env.positions.copy()], [], [obs], [info["distance"]]
    for a in acts:
        obs, r, _, _, info = env.step(a)
        pos.append(env.positions.copy())
        rew.append(r)
        obss.append(obs)
        dist.append(info["distance"])
    out = {
        "positions": np.stack(pos),
        "obs": np.stack(obss),
        "rewards": np.asarray(rew),
        "distance": np.asarray(dist),
    }
    if "agent_rewards" in info:
        out["agent_rewards"] = np.asarray(info["agent_rewards"])
    return out


def graph_parallel(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    env = graph_coverage_v0.parallel_env(**kw)
    env.reset(seed=23)
    agents = list(env.possible_agents)
    rng = np.random.default_rng(15)
    pos, rew = [env.positions.copy()], []
    for _ in range(STEPS):
        acts = {a: rng.uniform(0, 1, (1,)).astype(np.float32) for a in agents}
        _obs, r, _, _, _ = env.step(acts)
        pos.append(env.positions.copy())
        rew.append([r[a] for a in agents])
    return {
        "positions": np.stack(pos),
        "rewards": np.asarray(rew),
        "state": env.state(),
    }


def field_estimation(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    env = gym.make("swarm_envs/FieldEstimation-v0", **kw).unwrapped
    obs, _ = env.reset(seed=29)
    rng = np.random.default_rng(16)
    obss, rew = [obs], []
    done = False
    while not done:
        a = rng.uniform(0, 1, env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, _info = env.step(a)
        obss.append(obs)
        rew.append(r)
        done = term or trunc
    return {
        "obs": np.stack(obss),
        "rewards": np.asarray(rew),
        "positions": env.positions,
    }


SMALL = {"n_agents": 40}
CASES: dict[str, tuple[Callable[[dict[str, Any]], dict[str, np.ndarray]], dict]] = {
    "cov2d": (coverage_gym, {**SMALL}),
    "cov2d_rich": (
        coverage_gym,
        {
            **SMALL,
            "observations": ("field", "gradient", "state", "time"),
            "reward": "improvement",
            "init": "uniform",
        },
    ),
    "cov1d": (
        coverage_gym,
        {**SMALL, "dim": 1, "field": "sin", "reward": "difference"},
    ),
    "cov3d": (
        coverage_gym,
        {
            **SMALL,
            "dim": 3,
            "field": "gaussian_mixture",
            "controls": ("drift", "diffusion"),
        },
    ),
    "cov_metric": (coverage_gym, {**SMALL, "metric": "l2", "metric_grid": 4}),
    "vec2d": (vector := coverage_vector, {**SMALL}),
    "vec_diff": (vector, {**SMALL, "reward": "difference", "controls": ("diffusion",)}),
    "pz": (coverage_parallel, {"n_agents": 12, "max_steps": 8, "reward": "difference"}),
    "pz_team": (coverage_parallel, {"n_agents": 12}),
    "aec": (coverage_aec, {"n_agents": 5, "max_steps": 3}),
    "agentvec": (agent_vec, {"n_agents": 10, "controls": ("diffusion", "switching")}),
    "graph": (graph_gym, {"n_agents": 50}),
    "graph_node": (
        graph_gym,
        {
            "n_agents": 50,
            "action_mode": "node",
            "init": "uniform",
            "observations": ("field", "degree", "time"),
        },
    ),
    "graph_diff": (
        graph_gym,
        {
            "n_agents": 50,
            "reward": "difference",
            "init": "target",
            "graph": "geometric",
        },
    ),
    "graph_pz": (
        graph_parallel,
        {"n_agents": 8, "max_steps": 8, "reward": "difference"},
    ),
    "estimation": (
        field_estimation,
        {"n_agents": 200, "t1": 0.05, "t2": 0.1, "dt": 1e-3, "n_snapshots": 5},
    ),
}


def record_all() -> dict[str, np.ndarray]:
    """Every case's arrays, flattened to ``"case/key"`` names."""
    out: dict[str, np.ndarray] = {}
    for name, (fn, kw) in CASES.items():
        for key, val in fn(dict(kw)).items():
            out[f"{name}/{key}"] = np.asarray(val)
    return out


if __name__ == "__main__":
    data = record_all()
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(PATH, **data)
    print(f"wrote {PATH} ({PATH.stat().st_size / 1024:.0f} KiB, {len(data)} arrays)")
