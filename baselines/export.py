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

from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from swarm_envs.wrappers.sb3 import LogActions, LogFeatures, export_policy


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
    venv = AgentVecEnv(1, version=0, **env_kwargs)  # train_ppo.py's (v0) settings
    vn = None
    model = PPO.load(args.run / "model.zip", device="cpu")
    features = hp.get("features", "raw")
    output = hp.get("output", "linear")
    output_scale = float(hp.get("output_scale", 1.0))
    inner: Any = venv
    if features in ("log", "log_rel"):
        inner = LogFeatures(venv, relative=features == "log_rel")
    if output == "log":
        inner = LogActions(inner, output_scale)
    if (args.run / "vecnormalize.pkl").exists():
        vn = VecNormalize.load(str(args.run / "vecnormalize.pkl"), inner)
    export_policy(
        model,
        vn,
        venv,
        args.out,
        info["setting"],
        env_kwargs,
        info,
        features,
        output,
        output_scale,
    )
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.1f} kB)")


if __name__ == "__main__":
    main()
