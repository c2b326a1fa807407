"""Stable-Baselines3's PPO with its defaults on the coverage swarm, one agent a slot.

SB3's own minimal example (its README / "Getting started")::

    model = PPO("MlpPolicy", env)
    model.learn(total_timesteps=...)

with ``env = swarm_envs.wrappers.AgentVecEnv(...)``: every agent of every swarm is one
slot of the VecEnv, so one policy is shared by all agents. Nothing of PPO is changed
(n_steps=2048 per slot, batch 64, 10 epochs, lr 3e-4, γ 0.99, λ 0.95, 64×64 tanh
MLPs); only ``total_timesteps`` and the env's sizes (swarms, agents, steps) are chosen,
and, with ``SWARM_KWARGS``, other ``AgentVecEnv`` keywords. ``FEATURES=log`` wraps the
env in :class:`swarm_envs.wrappers.sb3.LogFeatures` (the network sees log F). After
training, one episode on ``EVAL_SWARMS`` new swarms of ``EVAL_AGENTS`` agents (seed
10000) with the policy's
deterministic and its sampled actions, the diffusion law and uniformly random actions;
the final distance of each (mean over the swarms) and ``halfway`` =
(policy − law) / (random − law). Run::

    python baselines/clients/sb3_ppo.py

Environment variables: N_SWARMS, N_AGENTS, MAX_STEPS, TOTAL_TIMESTEPS, N_STEPS
(PPO's n_steps, only for the suite's tiny run), SWARM_KWARGS (JSON), FEATURES (raw |
log), EVAL_SWARMS, EVAL_AGENTS (default N_AGENTS), SAVE (where to save the model),
RESULT (a JSON file to write). The last line printed,
``SWARM_RESULT {...}``, is the result.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from swarm_envs.policies import DiffusionLaw
from swarm_envs.wrappers import AgentVecEnv
from swarm_envs.wrappers.sb3 import LogFeatures

N_SWARMS = int(os.environ.get("N_SWARMS", 1))
N_AGENTS = int(os.environ.get("N_AGENTS", 100))
MAX_STEPS = int(os.environ.get("MAX_STEPS", 600))
TOTAL_TIMESTEPS = int(os.environ.get("TOTAL_TIMESTEPS", 4 * 2048 * 100))
FEATURES = os.environ.get("FEATURES", "raw")
EVAL_SWARMS = int(os.environ.get("EVAL_SWARMS", 4))
#: Agents of the evaluation swarms (the policy is per agent: it runs at any N).
EVAL_AGENTS = int(os.environ.get("EVAL_AGENTS", N_AGENTS))
SWARM_KWARGS: dict[str, Any] = {"n_agents": N_AGENTS, "max_steps": MAX_STEPS}
SWARM_KWARGS.update(json.loads(os.environ.get("SWARM_KWARGS", "{}")))


def make(n_swarms: int, features: str = FEATURES, n_agents: int = N_AGENTS) -> Any:
    """The env: ``AgentVecEnv`` with ``SWARM_KWARGS``, log features if asked."""
    env: Any = AgentVecEnv(n_swarms, **{**SWARM_KWARGS, "n_agents": n_agents})
    if features == "log":
        env = LogFeatures(env)
    elif features != "raw":
        raise ValueError(f"FEATURES must be 'raw' or 'log', got {features!r}")
    return env


class RolloutReward(BaseCallback):
    """Mean reward per agent-step of every rollout (SB3's callback hook)."""

    def __init__(self) -> None:
        super().__init__()
        self.curve: list[float] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.curve.append(float(np.mean(self.model.rollout_buffer.rewards)))


def final_distance(
    act: Callable[[Any, np.ndarray], np.ndarray], features: str
) -> float:
    """One episode on EVAL_SWARMS swarms of EVAL_AGENTS, seed 10000; mean distance."""
    env = make(EVAL_SWARMS, features, EVAL_AGENTS)
    env.seed(10_000)
    obs = env.reset()
    for _ in range(MAX_STEPS):
        obs, _, dones, infos = env.step(act(env, obs))
    assert dones.all()  # (the episode's last step)
    n = env.num_envs // EVAL_SWARMS
    return float(np.mean([infos[b * n]["distance"] for b in range(EVAL_SWARMS)]))


def main() -> dict[str, Any]:
    """Train, evaluate, print and return the result."""
    env = make(N_SWARMS)
    kw = {"n_steps": int(os.environ["N_STEPS"])} if "N_STEPS" in os.environ else {}
    model = PPO("MlpPolicy", env, seed=0, **kw)
    rewards = RolloutReward()
    t0, c0 = time.time(), time.process_time()
    model.learn(total_timesteps=TOTAL_TIMESTEPS, callback=rewards)
    wall, cpu = time.time() - t0, time.process_time() - c0
    if os.environ.get("SAVE"):
        model.save(os.environ["SAVE"])

    rng = np.random.default_rng(10_000)

    def law(e: Any, obs: np.ndarray) -> np.ndarray:
        return DiffusionLaw.for_env(e)(obs)  # (for_env: in the env's [-1, 1] units)

    def random(e: Any, obs: np.ndarray) -> np.ndarray:
        return rng.uniform(-1, 1, (e.num_envs, e.action_space.shape[0]))

    out: dict[str, Any] = {
        "policy": final_distance(
            lambda e, o: model.predict(o, deterministic=True)[0], FEATURES
        ),
        "policy_sampled": final_distance(
            lambda e, o: model.predict(o, deterministic=False)[0], FEATURES
        ),
        "law": final_distance(law, "raw"),
        "random": final_distance(random, "raw"),
    }
    out["halfway"] = (out["policy"] - out["law"]) / (out["random"] - out["law"])
    out.update(
        eval_agents=EVAL_AGENTS,
        timesteps=int(model.num_timesteps),
        train_wall_s=wall,
        train_cpu_s=cpu,
        curve=rewards.curve,
    )
    if not all(math.isfinite(out[k]) for k in ("policy", "law", "random")):
        raise RuntimeError(f"non-finite evaluation: {out}")
    print("SWARM_RESULT", json.dumps(out))
    if os.environ.get("RESULT"):
        Path(os.environ["RESULT"]).write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
