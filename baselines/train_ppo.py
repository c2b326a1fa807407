"""PPO with parameter sharing on the coverage task (one readable script, CleanRL-style).

Every agent of every swarm is one slot of ``swarm_envs.wrappers.AgentVecEnv``; one MLP
policy is shared by all of them and sees only its agent's local observation. The
setting (controls, observations, reward, PPO hyperparameters) comes from
``baselines/hyperparams/ppo.yml``; any argument below overrides it.

Run, e.g.::

    .venv/bin/python baselines/train_ppo.py --setting diffusion_field --seed 0 \
        --export src/swarm_envs/policies/weights/diffusion_field.npz

Logs (CSV, and TensorBoard with ``--tensorboard``) and the SB3 checkpoint go to a
git-ignored ``runs/<run_name>/``. ``progress.csv`` there has SB3's per-rollout
statistics; ``eval.csv`` has the learning curve: the deterministic policy's final
distance to μ_F (and its area under the curve) on fresh swarms at regular intervals,
comparable across reward choices (the rewards themselves are not).

A setting with a ``fields`` entry trains on a stream of seeded random fields
(``swarm_envs.wrappers.sb3.RandomFieldVecEnv``: ``n_fields`` at once, new ones every
episode, seeds in ``train_seeds``) and selects/evaluates on ``validation_seeds``;
the benchmark's held-out fields (``swarm-envs benchmark --fields random:K``, seeds
from 10000) are never seen. For example::

    nice -n 10 .venv/bin/python baselines/train_ppo.py --setting diffusion_random_fields \
        --export src/swarm_envs/policies/weights/diffusion_random_fields.npz
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize

from swarm_envs.benchmark import HELD_OUT_FIELD_SEED, rollout
from swarm_envs.core.fields import random_field
from swarm_envs.envs.coverage import CoverageVectorEnv
from swarm_envs.policies import AdvectionDiffusionLaw
from swarm_envs.policies.learned import field_min_of
from swarm_envs.tasks.config import CoverageConfig
from swarm_envs.wrappers import AgentVecEnv
from swarm_envs.wrappers.sb3 import (
    LogActions,
    LogFeatures,
    RandomFieldVecEnv,
    ResidualActions,
    build_policy,
    export_policy,
)

HERE = Path(__file__).resolve().parent


@dataclass
class Args:
    """Command-line arguments (``--name value``; None means: take it from the YAML)."""

    setting: str = "diffusion_field"
    """key of baselines/hyperparams/ppo.yml"""
    seed: int = 0
    total_timesteps: int | None = None
    """agent-steps of training"""
    n_swarms: int | None = None
    n_agents: int | None = None
    """agents per swarm (coverage default when unset)"""
    reward: str | None = None
    """'difference' or 'distance' (shared team reward), overrides the YAML"""
    max_steps: int | None = None
    """episode length override"""
    run_name: str | None = None
    run_dir: str = "runs"
    export: str | None = None
    """write the numpy-only policy (.npz) of the best evaluated checkpoint here"""
    eval_every: int | None = None
    """agent-steps between deterministic evaluations (default: total / 24)"""
    eval_swarms: int = 4
    tensorboard: bool = False
    progress: bool = True
    hyperparams: str = str(HERE / "hyperparams" / "ppo.yml")
    extra: dict[str, Any] = field(default_factory=dict)


def parse_args(argv: list[str] | None = None) -> Args:
    """Build an argparse parser from the dataclass fields."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        if f.name == "extra":
            continue
        default = f.default
        if f.type in ("bool", bool):
            ap.add_argument(
                f"--{f.name.replace('_', '-')}",
                action=argparse.BooleanOptionalAction,
                default=default,
            )
            continue
        typ = {"int | None": int, "str | None": str, "int": int, "str": str}.get(
            str(f.type), str
        )
        ap.add_argument(f"--{f.name.replace('_', '-')}", type=typ, default=default)
    return Args(**vars(ap.parse_args(argv)))


class ProgressCallback(BaseCallback):
    """Drives a tqdm bar and evaluates the deterministic policy now and then.

    Each evaluation exports the current network to numpy and runs it for one full
    episode on ``eval_swarms`` fresh swarms (fixed seed) of the coverage VectorEnv;
    the final distance to μ_F and the area under the distance curve go to
    ``eval.csv``: the learning curve, comparable across reward choices.
    """

    def __init__(
        self,
        total: int,
        show: bool,
        every: int,
        evaluate,
        log_std_schedule=None,
        select: str = "late",
    ) -> None:
        super().__init__()
        self.select = select
        self.log_std_schedule = log_std_schedule
        self.total = total
        self.show = show
        self.every = every
        self.evaluate = evaluate
        self.next_eval = 0
        self.bar = None
        self.t0 = time.perf_counter()
        self.rows: list[dict[str, float]] = []
        self.best: tuple[float, Any, dict[str, float]] | None = None

    def _on_training_start(self) -> None:
        if self.show:
            from tqdm import tqdm

            self.bar = tqdm(
                total=self.total, unit="agent-step", unit_scale=True, smoothing=0.1
            )

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        return True

    def _on_rollout_start(self) -> None:
        # Exploration noise annealed from start to end (log std, normalised actions):
        # the deterministic (mean) action is what gets shipped, and with a large
        # final noise the mean learns to compensate for it (E[D²] = mean² + σ²).
        if self.log_std_schedule is not None:
            start, end = self.log_std_schedule
            frac = min(self.num_timesteps / self.total, 1.0)
            with torch.no_grad():
                self.model.policy.log_std.fill_(start + (end - start) * frac)

    def _on_rollout_end(self) -> None:
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.every
            self._eval()

    def _eval(self) -> None:
        t = time.perf_counter()
        final, auc, floor, late, policy, *extra = self.evaluate(self.model)
        row = {
            "agent_steps": self.num_timesteps,
            "wall_s": t - self.t0,
            "final_distance": final,
            "late_distance": late,
            "auc": auc,
            "floor": floor,
        }
        if extra:
            row["time_to_floor"] = extra[0]
        self.rows.append(row)
        # Keep the best checkpoint (SB3's EvalCallback habit). The selection swarms
        # are seeded apart from the benchmark's, so this is not tuning on the test.
        # select "speed": the soonest to 1.2× the floor (mean time, every swarm) of
        # the checkpoints whose late distance is within 1.1× the floor, then the
        # smallest area under the curve; else the lowest late distance.
        key: Any = late
        if self.select == "speed":
            ttf, far = extra[0], extra[1] > 1.1  # late distance in floors
            key = (far, extra[1] if far else ttf, auc)
        if self.best is None or key < self.best[0]:
            self.best = (key, policy, dict(row))
        self.logger.record("eval/final_distance", final)
        self.logger.record("eval/auc", auc)
        if extra:
            self.logger.record("eval/time_to_floor", extra[0])
        if self.bar is not None:
            self.bar.set_postfix(final=f"{final:.4f}", floor=f"{floor:.4f}")

    def _on_training_end(self) -> None:
        self._eval()
        if self.bar is not None:
            self.bar.close()


def _action_columns(controls: tuple[str, ...], dim: int) -> dict[str, slice]:
    cols, j = {}, 0
    for c in controls:
        w = dim if c == "drift" else 1
        cols[c] = slice(j, j + w)
        j += w
    return cols


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Train, save the checkpoint, optionally export; return a summary."""
    args = parse_args(argv)
    with open(args.hyperparams) as fh:
        table = yaml.safe_load(fh)
    if args.setting not in table:
        raise SystemExit(f"unknown setting {args.setting!r}; known: {sorted(table)}")
    hp = dict(table[args.setting])
    env_kwargs: dict[str, Any] = dict(hp.pop("env", {}))
    # The YAML's env section is a CoverageConfig: a misspelt key fails here, by name.
    CoverageConfig.from_dict(env_kwargs)
    n_swarms = args.n_swarms or hp.pop("n_swarms", 1)
    hp.pop("n_swarms", None)
    total = args.total_timesteps or int(hp.pop("total_timesteps"))
    hp.pop("total_timesteps", None)
    normalize_obs = bool(hp.pop("normalize_obs", False))
    log_std_schedule = hp.pop("log_std_schedule", None)
    features = hp.pop("features", "raw")
    # "log": the network's output is a log-fraction of the bounds (LogActions).
    output = hp.pop("output", "linear")
    output_scale = float(hp.pop("output_scale", 1.0))
    action_bias_init = hp.pop("action_bias_init", None)
    residual = hp.pop("residual", None)
    select = hp.pop("select", "late")
    if hp.pop("lr_schedule", "constant") == "linear":  # SB3 passes progress 1 -> 0
        lr0 = float(hp.get("learning_rate", 3e-4))
        hp["learning_rate"] = lambda progress: lr0 * progress
    if args.reward:
        env_kwargs["reward"] = args.reward
    if args.n_agents:
        env_kwargs["n_agents"] = args.n_agents
    if args.max_steps:
        env_kwargs["max_steps"] = args.max_steps
    run_name = (
        args.run_name
        or f"{args.setting}_{env_kwargs.get('reward', 'difference')}_s{args.seed}"
    )
    run = Path(args.run_dir) / run_name
    run.mkdir(parents=True, exist_ok=True)

    # --- the env: B swarms × N agents as B·N SB3 slots, normalised actions ---
    fields = hp.pop("fields", None)
    # Evaluation settings that differ from training's (e.g. full-length episodes).
    eval_env: dict[str, Any] = dict(hp.pop("eval_env", {}))
    eval_fields: list[Any] = [env_kwargs.get("field", "case1")]
    if fields:
        lo, hi = fields["train_seeds"]
        val = [int(v) for v in fields["validation_seeds"]]
        if hi > HELD_OUT_FIELD_SEED or any(v >= HELD_OUT_FIELD_SEED for v in val):
            raise SystemExit(f"field seeds ≥ {HELD_OUT_FIELD_SEED} are held out")
        if any(lo <= v < hi for v in val):
            raise SystemExit("validation_seeds overlap train_seeds")
        venv: Any = RandomFieldVecEnv(
            int(fields["n_fields"]),
            n_swarms,
            field_seeds=range(int(lo), int(hi)),
            seed=args.seed,
            version=0,  # as below
            **env_kwargs,
        )
        eval_fields = [random_field(seed=v) for v in val]
    else:
        # version=0: the published settings (Coverage-v0's, as the evaluation's
        # CoverageVectorEnv); AgentVecEnv defaults to Coverage-v2's since v2.
        venv = AgentVecEnv(n_swarms, version=0, **env_kwargs)
    venv.seed(args.seed)
    # Residual policy learning: the network corrects an analytic law (its params
    # from the training field's bounds unless the setting gives them).
    residual_of: dict[str, Any] | None = None
    base: Any = venv
    if residual:
        if output != "linear":
            raise ValueError("a residual setting needs the linear output map")
        params = residual.get("params") or AdvectionDiffusionLaw.for_env(venv).params
        residual_of = {
            "law": residual["law"],
            "params": {k: float(v) for k, v in params.items()},
            "bound": float(residual["bound"]),
        }
        if residual.get("window") is not None:
            residual_of["window"] = float(residual["window"])
        base = ResidualActions(venv, residual_of)
    inner: Any = (
        LogFeatures(base, relative=features == "log_rel")
        if features in ("log", "log_rel")
        else base
    )
    if output == "log":
        inner = LogActions(inner, output_scale)
    feats: Any = inner.venv if output == "log" else inner
    env = (
        VecNormalize(
            inner, norm_obs=True, norm_reward=False, gamma=hp.get("gamma", 0.99)
        )
        if normalize_obs
        else inner
    )

    # --- PPO, parameter-shared MLP ---
    hp["batch_size"] = min(
        int(hp.get("batch_size", 64)), hp.get("n_steps", 2048) * env.num_envs
    )
    model = PPO("MlpPolicy", env, seed=args.seed, device="cpu", verbose=0, **hp)
    if action_bias_init:
        # Start chosen controls at a given normalised value (e.g. switching at -1,
        # i.e. H = 0: agents start active instead of half of them parked).
        cols = _action_columns(venv.controls, venv.dim)
        with torch.no_grad():
            for name, value in action_bias_init.items():
                model.policy.action_net.bias[cols[name]] = float(value)
    if residual_of is not None:  # start exactly at the law: zero residual
        with torch.no_grad():
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.zero_()
    formats = ["csv"] + (["tensorboard"] if args.tensorboard else [])
    model.set_logger(configure(str(run), formats))
    t0 = time.perf_counter()
    # Evaluate on the benchmark task: training-only choices (reward, start) dropped.
    eval_kwargs = {
        k: v
        for k, v in env_kwargs.items()
        if k not in ("reward", "init", "init_std", "metric_grid")
    }
    eval_kwargs.update(eval_env)

    # Probe observations (a fresh swarm on the first evaluation field): the SB3
    # model's deterministic actions on them are stored with each exported policy,
    # so a test can check the numpy policy reproduces its training-time actions.
    probe_env = CoverageVectorEnv(
        1, **{**eval_kwargs, "field": eval_fields[0], "n_agents": 64}
    )
    probe_obs, _ = probe_env.reset(seed=12_345)
    probe_obs = probe_obs[0]
    # Field minima of the probe and evaluation fields (for log_rel features): what
    # the laws' for_env reads, from each field's task.
    probe_f_min = field_min_of(probe_env.task)
    eval_f_mins = [
        field_min_of(CoverageVectorEnv(1, **{**eval_kwargs, "field": f}).task)
        for f in eval_fields
    ]

    def sb3_actions(m: PPO, obs: np.ndarray) -> np.ndarray:
        if features == "log_rel":
            o = feats._tf(obs, np.full(len(obs), probe_f_min))
        elif features == "log":
            o = feats._tf(obs)
        else:
            o = obs.astype(np.float32)
        if normalize_obs:
            o = env.normalize_obs(o)
        u, _ = m.predict(o, deterministic=True)
        if isinstance(base, ResidualActions):
            return venv.physical_actions(base.compose(obs, u))
        u = np.clip(u, -1.0, 1.0)
        if output == "log":
            u = inner.to_env(u)
        return venv.physical_actions(u)

    def evaluate(m: PPO) -> tuple[float, float, float, float, Any, float, float]:
        pol = build_policy(
            m,
            env if normalize_obs else None,
            venv,
            args.setting,
            {},
            {},
            features,
            output=output,
            output_scale=output_scale,
            residual_of=residual_of,
        )
        pol.info = {
            "probe": {
                "obs": probe_obs.tolist(),
                "actions": sb3_actions(m, probe_obs).tolist(),
            }
        }
        if features == "log_rel":
            pol.info["probe"]["f_min"] = probe_f_min
        finals, aucs, floors, lates, ttfs, late_floors = [], [], [], [], [], []
        for f, f_min in zip(eval_fields, eval_f_mins):  # one or the validation fields
            acting = pol.with_f_min(f_min) if features == "log_rel" else pol
            curve, ev = rollout(
                acting,
                {**eval_kwargs, "field": f},
                args.eval_swarms,
                10_000 + args.seed,
            )
            aucs.append(float((0.5 * (curve[1:] + curve[:-1]) * ev.dt).sum(0).mean()))
            # Late distance: the last 20 % of steps, in floors when over many fields.
            scale = float(ev.floor) if len(eval_fields) > 1 else 1.0
            lates.append(float(curve[-max(1, len(curve) // 5) :].mean()) / scale)
            late_floors.append(
                float(curve[-max(1, len(curve) // 5) :].mean()) / ev.floor
            )
            finals.append(float(curve[-1].mean()))
            floors.append(float(ev.floor))
            # Time to first reach 1.2× the floor, mean over swarms (inf: one never).
            hit = curve <= 1.2 * ev.floor
            first = np.where(hit.any(0), hit.argmax(0) * ev.dt, np.inf)
            ttfs.append(float(first.mean()))
        return (
            float(np.mean(finals)),
            float(np.mean(aucs)),
            float(np.mean(floors)),
            float(np.mean(lates)),
            pol,
            float(np.mean(ttfs)),
            float(np.mean(late_floors)),
        )

    every = args.eval_every or max(total // 24, 1)
    callback = ProgressCallback(
        total, args.progress, every, evaluate, log_std_schedule, select
    )
    model.learn(total_timesteps=total, callback=callback)
    wall = time.perf_counter() - t0
    model.save(run / "model.zip")
    if normalize_obs:
        env.save(str(run / "vecnormalize.pkl"))

    # The training env's settings (CoverageConfig.to_dict()); over random fields the
    # field is recorded as the family's preset name and the seeds in info["fields"].
    full_kwargs = venv.task.config.to_dict()
    if fields:
        full_kwargs["field"] = "random"
    info = {
        "script": "baselines/train_ppo.py",
        "command": "baselines/train_ppo.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "setting": args.setting,
        "seed": args.seed,
        "agent_steps": int(model.num_timesteps),
        "n_swarms": n_swarms,
        "reward": env_kwargs.get("reward", "difference"),
        "wall_s": round(wall, 1),
        "hyperparams": table[args.setting],
    }
    if residual_of is not None:
        info["residual_of"] = residual_of
    if fields:
        info["fields"] = {
            "family": "random:SEED (swarm_envs.core.fields.random_field)",
            "n_fields": int(fields["n_fields"]),
            "train_seeds": [int(lo), int(hi)],
            "validation_seeds": val,
            "held_out_from": HELD_OUT_FIELD_SEED,
            "fields_seen": len(venv.fields_seen),
            "distinct_fields_seen": len(set(venv.fields_seen)),
        }
    with open(run / "eval.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(callback.rows[0]))
        w.writeheader()
        w.writerows(callback.rows)
    info["final_eval"] = callback.rows[-1]
    assert callback.best is not None
    info["selected_eval"] = callback.best[2]
    info["selection"] = (
        "checkpoint with the lowest mean distance over the last 20 % of an episode "
        f"on {args.eval_swarms} evaluation swarms (batch seed {10_000 + args.seed})"
    )
    (run / "train_info.json").write_text(json.dumps(info, indent=2, default=str))
    # The final network too (the SB3 checkpoint model.zip's exact numpy twin).
    export_policy(
        model,
        env if normalize_obs else None,
        venv,
        run / "final_policy.npz",
        name=args.setting,
        env_kwargs=full_kwargs,
        info=info,
        features=features,
        output=output,
        output_scale=output_scale,
        residual_of=residual_of,
    )
    if args.export:
        best = callback.best[1]
        best.env_kwargs, best.name = full_kwargs, args.setting
        best.info = {**info, "probe": best.info["probe"]}
        Path(args.export).parent.mkdir(parents=True, exist_ok=True)
        best.save(args.export)
    env.close()
    print(f"trained {model.num_timesteps:,} agent-steps in {wall:.0f} s -> {run}")
    return {"run": str(run), "wall_s": wall, "agent_steps": int(model.num_timesteps)}


if __name__ == "__main__":
    main()
