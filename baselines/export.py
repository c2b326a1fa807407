"""Export a trained SB3 PPO policy to a numpy-only ``.npz`` (``swarm_envs.policies.MLPPolicy``).

The exported network reproduces ``model.predict(obs, deterministic=True)`` followed by
AgentVecEnv's affine rescaling of [−1, 1] onto the physical bounds; observation
normalisation from ``VecNormalize`` is folded in. Run on a saved run folder::

    .venv/bin/python baselines/export.py runs/diffusion_field_difference_s0 out.npz
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from swarm_envs.policies.learned import MLPPolicy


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
    low, high = _bounds(swarm_env)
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


def _bounds(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """Physical action bounds in the layout order of ``env.controls``."""
    lo, hi = [], []
    for c in env.controls:
        if c == "diffusion":
            lo.append(0.0)
            hi.append(env.d_max)
        elif c == "drift":
            lo += [-env.v_max] * env.dim
            hi += [env.v_max] * env.dim
        else:
            lo.append(0.0)
            hi.append(env.h_max)
    return np.array(lo), np.array(hi)


def main() -> None:
    """Export a run folder written by train_ppo.py."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("out", type=Path)
    args = ap.parse_args()
    from swarm_envs.wrappers import AgentVecEnv

    info = json.loads((args.run / "train_info.json").read_text())
    hp = dict(info["hyperparams"])
    env_kwargs = dict(hp.get("env", {}))
    venv = AgentVecEnv(1, **env_kwargs)
    vn = None
    model = PPO.load(args.run / "model.zip", device="cpu")
    features = hp.get("features", "raw")
    inner = venv
    if features == "log":
        from train_ppo import LogFeatures

        inner = LogFeatures(venv)
    if (args.run / "vecnormalize.pkl").exists():
        vn = VecNormalize.load(str(args.run / "vecnormalize.pkl"), inner)
    export_policy(
        model, vn, venv, args.out, info["setting"], env_kwargs, info, features
    )
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.1f} kB)")


if __name__ == "__main__":
    main()
