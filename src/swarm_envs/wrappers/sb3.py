"""Stable-Baselines3 helpers: the log-feature wrapper and SB3 → numpy policy export.

Training-time halves of what the shipped numpy policies do at inference:
:class:`LogFeatures` feeds the network log F and ∇F/F (the transform
:func:`~swarm_envs.policies.learned.log_features` that :class:`MLPPolicy` applies
with ``features="log"``), and :func:`build_policy` / :func:`export_policy` turn a
trained SB3 PPO policy into an :class:`~swarm_envs.policies.MLPPolicy` (``.npz``).
Needs the ``baselines`` extra (stable-baselines3, torch).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize

from swarm_envs.policies.learned import MLPPolicy, log_features, log_features_column
from swarm_envs.tasks.base import task_of

__all__ = ["LogFeatures", "build_policy", "export_policy", "mlp_from_sb3"]


class LogFeatures(VecEnvWrapper):
    """Feed the network log F and ∇F/F instead of F and ∇F (``features: log``).

    The same transform is stored in the exported policy (``MLPPolicy.features``), so
    the shipped numpy policy sees exactly what the trained network saw.
    """

    def __init__(self, venv: Any) -> None:
        lo, hi = (
            venv.observation_space.low.astype(np.float64),
            venv.observation_space.high.astype(np.float64),
        )
        obs_names, dim = venv.observations, venv.dim
        f_col = log_features_column(obs_names, dim)
        new_lo, new_hi = (
            log_features(lo, obs_names, dim),
            log_features(hi, obs_names, dim),
        )
        j = 0
        for name in obs_names:  # |∇F / F| ≤ max|∇F| / min F
            if name == "gradient":
                g = (
                    max(np.abs(lo[j : j + dim]).max(), np.abs(hi[j : j + dim]).max())
                    / lo[f_col]
                )
                new_lo[j : j + dim], new_hi[j : j + dim] = -g, g
            j += dim if name == "gradient" else 1
        space = gym.spaces.Box(
            new_lo.astype(np.float32), new_hi.astype(np.float32), dtype=np.float32
        )
        super().__init__(venv, observation_space=space)

    def _tf(self, obs: np.ndarray) -> np.ndarray:
        return log_features(obs, self.venv.observations, self.venv.dim).astype(
            np.float32
        )

    def reset(self) -> np.ndarray:
        """Reset and transform the observations."""
        return self._tf(self.venv.reset())

    def step_wait(self) -> Any:
        """Step and transform the observations (terminal ones too)."""
        obs, rew, done, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = self._tf(info["terminal_observation"])
        return self._tf(obs), rew, done, infos


def mlp_from_sb3(model: PPO) -> tuple[list[np.ndarray], list[np.ndarray], str]:
    """Weights (in, out), biases and activation of the policy's actor path."""
    pol = model.policy
    if (
        not pol.share_features_extractor and pol.pi_features_extractor is None
    ):  # pragma: no cover
        raise ValueError("unsupported policy layout")
    weights, biases, acts = [], [], set()
    for layer in pol.mlp_extractor.policy_net:
        if isinstance(layer, torch.nn.Linear):
            weights.append(layer.weight.detach().cpu().numpy().T.copy())
            biases.append(layer.bias.detach().cpu().numpy().copy())
        else:
            acts.add(type(layer).__name__.lower())
    head = pol.action_net
    weights.append(head.weight.detach().cpu().numpy().T.copy())
    biases.append(head.bias.detach().cpu().numpy().copy())
    if len(acts) > 1:
        raise ValueError(f"mixed activations {acts} are not supported")
    act = acts.pop() if acts else "identity"
    return weights, biases, {"tanh": "tanh", "relu": "relu"}.get(act, act)


def build_policy(
    model: PPO,
    vecnormalize: VecNormalize | None,
    swarm_env: Any,
    name: str,
    env_kwargs: dict[str, Any],
    info: dict[str, Any],
    features: str = "raw",
) -> MLPPolicy:
    """The numpy policy equivalent to ``model`` (with ``vecnormalize``'s obs stats)."""
    weights, biases, act = mlp_from_sb3(model)
    mean = std = None
    clip = 10.0
    if vecnormalize is not None:
        mean = vecnormalize.obs_rms.mean.astype(np.float64)
        std = np.sqrt(vecnormalize.obs_rms.var + vecnormalize.epsilon)
        clip = float(vecnormalize.clip_obs)
    task, _ = task_of(swarm_env)
    low = task.act_layout.low.astype(np.float64)
    high = task.act_layout.high.astype(np.float64)
    return MLPPolicy(
        weights,
        biases,
        act,
        low,
        high,
        mean,
        std,
        clip,
        observations=swarm_env.observations,
        controls=swarm_env.controls,
        dim=swarm_env.dim,
        env_kwargs=env_kwargs,
        info=info,
        name=name,
        features=features,
    )


def export_policy(
    model: PPO,
    vecnormalize: VecNormalize | None,
    swarm_env: Any,
    path: str | Path,
    name: str,
    env_kwargs: dict[str, Any],
    info: dict[str, Any],
    features: str = "raw",
) -> MLPPolicy:
    """Build the numpy policy, save it to ``path`` and return it."""
    pol = build_policy(model, vecnormalize, swarm_env, name, env_kwargs, info, features)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pol.save(path)
    return pol
