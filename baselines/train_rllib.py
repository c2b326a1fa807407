"""PPO through RLlib on the coverage task: one shared policy, one machine or a cluster.

Every agent of every swarm is one slot of ``swarm_envs.rllib.AgentSlotVectorEnv``,
stepped by RLlib's ``SingleAgentEnvRunner`` through the vector entry point; one MLP
policy is shared by all agents and sees only its agent's local observation. The
setting (env keywords, PPO hyperparameters) comes from ``baselines/hyperparams/ppo.yml``
(the SB3 baseline's table; its keys are mapped onto RLlib's names below).

One machine (a local Ray instance is started)::

    .venv-rllib/bin/python baselines/train_rllib.py --setting diffusion_field \
        --num-env-runners 2 --agent-steps 12000000 --out runs/rllib

A cluster: ``ray start --head`` on the head node (``ray start --address HEAD:6379`` on
the others), then the same command with ``--address HEAD:6379`` (or ``auto`` on a
node of the cluster).

Every ``--eval-every`` agent steps (and after the last iteration) the deterministic
policy runs one episode on ``--eval-swarms`` evaluation swarms (batch seed
``10000 + seed``, apart from the benchmark's batch seed 0); the checkpoint with the
lowest late distance (mean over the episode's last 20 % of steps, less noisy than the
last step alone) is kept and exported, as the SB3 baseline does: with the learning
rate decaying to 0 the policy can pass the law's distance and drift away again.

Writes ``OUT/<run>/``: ``curve.csv`` (the learning curve: per iteration the agent
steps, wall time, sampling throughput and, at each evaluation, the final and late
distance to μ_F), ``result.json`` (``agent_steps_per_s``, ``wall_time_s``,
``final_distance`` of the exported (best) policy, ``best_at_agent_steps``,
``last_distance`` of the policy after the last iteration, ``law_distance`` — the
diffusion law on the same swarms and seeds — and ``floor``) and ``policy.npz``, the
best checkpoint as a numpy policy (``MLPPolicy.load``; ``swarm-envs benchmark
--policies OUT/<run>/policy.npz``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import ray
import torch
import yaml
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core import DEFAULT_MODULE_ID as MODULE_ID

import swarm_envs.rllib as sr
from swarm_envs.benchmark import rollout
from swarm_envs.envs.coverage import CoverageVectorEnv
from swarm_envs.policies import DiffusionLaw

HERE = Path(__file__).resolve().parent


@dataclass
class Args:
    """Command-line arguments (``--name value``; None means: take it from the YAML)."""

    setting: str = "diffusion_field"
    """key of baselines/hyperparams/ppo.yml"""
    num_env_runners: int = 1
    """remote env runners sampling in parallel (0: sample in the driver)"""
    agent_steps: int | None = None
    """training budget in agent-steps (default: the setting's total_timesteps)"""
    out: str = "runs/rllib"
    """parent folder of the run folder"""
    address: str | None = None
    """Ray cluster to join (e.g. HEAD:6379 or auto); default: start a local one"""
    seed: int = 0
    n_swarms: int | None = None
    """swarms per env runner (default: the setting's n_swarms)"""
    n_agents: int | None = None
    """agents per swarm (default: the coverage default, 3000)"""
    max_steps: int | None = None
    """episode length override"""
    eval_swarms: int = 4
    """evaluation swarms (one batch, fixed seed) for final_distance and law_distance"""
    eval_every: int | None = None
    """agent-steps between evaluations / checkpoint choices (default: budget / 24)"""
    run_name: str | None = None
    hyperparams: str = str(HERE / "hyperparams" / "ppo.yml")


def parse_args(argv: list[str] | None = None) -> Args:
    """Build an argparse parser from the dataclass fields."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    types = {"int": int, "int | None": int, "str": str, "str | None": str}
    for f in dataclasses.fields(Args):
        ap.add_argument(
            f"--{f.name.replace('_', '-')}", type=types[str(f.type)], default=f.default
        )
    return Args(**vars(ap.parse_args(argv)))


def ppo_config(
    hp: dict[str, Any], env_kwargs: dict[str, Any], args: Args, n_swarms: int
) -> PPOConfig:
    """The RLlib PPO config of a ppo.yml setting (SB3 names -> RLlib names)."""
    config = PPOConfig().framework("torch").debugging(seed=args.seed)
    sr.agent_slot_config(
        config,
        n_swarms=n_swarms,
        features=hp.get("features", "raw"),
        normalize_obs=bool(hp.get("normalize_obs", False)),
        slot_infos=False,  # RLlib would turn per-slot infos into B·N dicts per step
        # The published settings (Coverage-v0's, as the evaluation's VectorEnv);
        # the agent-slot env defaults to Coverage-v2's since v2.
        version=0,
        **env_kwargs,
    )
    slots = config.num_envs_per_env_runner
    runners = max(args.num_env_runners, 1)
    n_steps = int(hp.get("n_steps", 32))
    # One iteration = n_steps steps of every slot of every env runner (SB3's rollout).
    batch = n_steps * slots * runners
    lr = float(hp.get("learning_rate", 3e-4))
    if hp.get("lr_schedule", "constant") == "linear":
        lr = [[0, lr], [int(args.agent_steps or hp["total_timesteps"]), 0.0]]
    net = hp.get("policy_kwargs", {}).get("net_arch", [64, 64])
    config.env_runners(
        num_env_runners=args.num_env_runners,
        rollout_fragment_length=n_steps,
        num_cpus_per_env_runner=1,
    )
    config.training(
        train_batch_size_per_learner=batch,
        minibatch_size=min(int(hp.get("batch_size", 4000)), batch),
        num_epochs=int(hp.get("n_epochs", 4)),
        lr=lr,
        gamma=float(hp.get("gamma", 0.99)),
        lambda_=float(hp.get("gae_lambda", 0.95)),
        clip_param=float(hp.get("clip_range", 0.2)),
        entropy_coeff=float(hp.get("ent_coef", 0.0)),
        # SB3's PPO loss: no KL penalty, unclipped value loss, its default
        # coefficients (RLlib's defaults differ: KL term on, vf_loss_coeff 1).
        use_kl_loss=False,
        vf_clip_param=float("inf"),
        vf_loss_coeff=float(hp.get("vf_coef", 0.5)),
        grad_clip=float(hp.get("max_grad_norm", 0.5)),
    )
    config.rl_module(
        model_config={
            "fcnet_hiddens": list(net),
            "fcnet_activation": "tanh",
            "vf_share_layers": False,  # separate actor and critic, as SB3's MlpPolicy
            "free_log_std": True,  # one log std per control, annealed below
        }
    )
    return config


def apply_to_modules(algo: Any, fn: Any) -> None:
    """Run ``fn(module)`` on the learner's module and every env runner's copy."""
    algo.learner_group.foreach_learner(lambda learner: fn(learner.module[MODULE_ID]))
    algo.env_runner_group.foreach_env_runner(
        lambda runner: None if runner.module is None else fn(runner.module),
        local_env_runner=True,
    )


def sb3_init(module: Any) -> None:
    """SB3's initialisation: orthogonal weights (gain √2 hidden, 0.01 policy head,
    1 value head), zero biases (RLlib's catalog does not expose the heads' init)."""
    parts = [(module.encoder, np.sqrt(2)), (module.pi, 0.01), (module.vf, 1.0)]
    for part, gain in parts:
        linears = [m for m in part.modules() if isinstance(m, torch.nn.Linear)]
        for i, layer in enumerate(linears):
            head = part is not module.encoder and i == len(linears) - 1
            with torch.no_grad():
                torch.nn.init.orthogonal_(
                    layer.weight, gain=gain if head else np.sqrt(2)
                )
                layer.bias.zero_()


def set_log_std(value: float):
    """Exploration noise set by the schedule only: frozen, the same on every copy."""

    def fn(module: Any) -> None:
        module.pi.log_std.requires_grad_(False)
        with torch.no_grad():
            module.pi.log_std.fill_(value)

    return fn


def set_action_bias(columns: dict[int, float]):
    def fn(module: Any) -> None:
        head = [m for m in module.pi.net.mlp if isinstance(m, torch.nn.Linear)][-1]
        with torch.no_grad():
            for j, value in columns.items():
                head.bias[j] = value

    return fn


def action_columns(controls: list[str], dim: int) -> dict[str, int]:
    """First action column of each control."""
    cols, j = {}, 0
    for c in controls:
        cols[c] = j
        j += dim if c == "drift" else 1
    return cols


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Train, evaluate, export; return result.json's content."""
    args = parse_args(argv)
    table = yaml.safe_load(Path(args.hyperparams).read_text())
    if args.setting not in table:
        raise SystemExit(f"unknown setting {args.setting!r}; known: {sorted(table)}")
    if args.num_env_runners < 0:
        raise SystemExit(f"--num-env-runners must be ≥ 0, got {args.num_env_runners}")
    hp = dict(table[args.setting])
    env_kwargs: dict[str, Any] = dict(hp.get("env", {}))
    for key in ("n_agents", "max_steps"):
        if getattr(args, key):
            env_kwargs[key] = getattr(args, key)
    n_swarms = int(args.n_swarms or hp.get("n_swarms", 1))
    budget = int(args.agent_steps or hp["total_timesteps"])
    run_name = args.run_name or f"{args.setting}_r{args.num_env_runners}_s{args.seed}"
    run = Path(args.out) / run_name
    run.mkdir(parents=True, exist_ok=True)

    # --- Ray: join a cluster, or start a local instance with a CPU per env runner ---
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(
            num_cpus=max(args.num_env_runners, os.cpu_count() or 1),
            include_dashboard=False,
        )
    t_start = time.perf_counter()
    config = ppo_config(hp, env_kwargs, args, n_swarms)
    algo = config.build_algo()
    probe = sr.AgentSlotVectorEnv(n_swarms, version=0, **env_kwargs)  # layout, bounds
    algo.learner_group.foreach_learner(
        lambda learner: sb3_init(learner.module[MODULE_ID])
    )
    algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group)
    if hp.get("action_bias_init"):
        cols = action_columns(list(probe.controls), probe.dim)
        bias = {cols[k]: float(v) for k, v in hp["action_bias_init"].items()}
        apply_to_modules(algo, set_action_bias(bias))
    log_std0, log_std1 = hp.get(
        "log_std_schedule", [hp.get("policy_kwargs", {}).get("log_std_init", 0.0)] * 2
    )

    # --- evaluation: the deterministic policy and the law on the same swarms ---
    eval_kwargs = {
        k: v
        for k, v in env_kwargs.items()
        if k not in ("reward", "init", "init_std", "metric_grid")
    }
    eval_seed = 10_000 + args.seed
    features = hp.get("features", "raw")
    normalize = bool(hp.get("normalize_obs", False))

    def export(info: dict[str, Any] | None = None) -> Any:
        module = algo.get_module()
        return sr.policy_from_module(
            module,
            probe,
            name=f"rllib_{args.setting}",
            features=features,
            normalize_obs=normalize,
            env_kwargs={**eval_kwargs, "n_agents": probe.n_agents},
            info=info,
        )

    def evaluate() -> tuple[float, float, Any]:
        """(final distance, late distance, exported policy) on the eval swarms."""
        policy = export()
        curve, _ = rollout(policy, eval_kwargs, args.eval_swarms, eval_seed)
        late = float(curve[-max(1, len(curve) // 5) :].mean())
        return float(curve[-1].mean()), late, policy

    # --- training loop: one algo.train() is one PPO iteration ---
    every = args.eval_every or max(budget // 24, 1)
    next_eval, steps, train_s = every, 0, 0.0
    rows: list[dict[str, Any]] = []
    # Best checkpoint so far (by late distance): (late, policy, its curve row).
    best: tuple[float, Any, dict[str, Any]] | None = None
    while steps < budget:
        apply_to_modules(
            algo, set_log_std(log_std0 + (log_std1 - log_std0) * steps / budget)
        )
        t = time.perf_counter()
        result = algo.train()
        train_s += time.perf_counter() - t
        steps = int(result["num_env_steps_sampled_lifetime"])
        row: dict[str, Any] = {
            "agent_steps": steps,
            "wall_s": round(time.perf_counter() - t_start, 2),
            "agent_steps_per_s": round(steps / train_s, 1),
            "mean_slot_reward": float(
                result["env_runners"].get("episode_return_mean", np.nan)
            ),
            "final_distance": np.nan,
            "late_distance": np.nan,
        }
        learner = result.get("learners", {}).get(MODULE_ID, {})
        lrs = [v for k, v in learner.items() if "learning_rate" in k]
        row["learning_rate"] = float(lrs[0]) if lrs else np.nan
        for key in ("policy_loss", "vf_explained_var", "entropy"):
            row[key] = float(learner.get(key, np.nan))
        if steps >= next_eval or steps >= budget:
            while next_eval <= steps:
                next_eval += every
            row["final_distance"], row["late_distance"], policy = evaluate()
            if best is None or row["late_distance"] < best[0]:
                best = (row["late_distance"], policy, row)
        rows.append(row)
        print(
            f"{steps:>11,} agent-steps  {row['agent_steps_per_s']:>9,.0f}/s  "
            f"final distance {row['final_distance']:.4f}",
            flush=True,
        )
    wall = time.perf_counter() - t_start

    # --- results, learning curve, exported policy ---
    probe_env = CoverageVectorEnv(1, **eval_kwargs)
    law_curve, ev = rollout(
        DiffusionLaw.for_env(probe_env), eval_kwargs, args.eval_swarms, eval_seed
    )
    assert best is not None  # the last iteration is always evaluated
    _, best_policy, best_row = best
    final = float(best_row["final_distance"])
    last = float(rows[-1]["final_distance"])
    law = float(law_curve[-1].mean())
    floor = float(ev.floor)
    result_json = {
        "agent_steps_per_s": steps / train_s,
        "wall_time_s": wall,
        "final_distance": final,
        "law_distance": law,
        "floor": floor,
        "excess_ratio": (final - floor) / (law - floor),
        "best_at_agent_steps": int(best_row["agent_steps"]),
        "best_late_distance": float(best_row["late_distance"]),
        "last_distance": last,
        "last_excess_ratio": (last - floor) / (law - floor),
        "selection": "lowest late distance (last 20 % of the episode) of the "
        f"deterministic policy on {args.eval_swarms} evaluation swarms (batch seed "
        f"{eval_seed}), evaluated every {every} agent-steps and at the end",
        "agent_steps": steps,
        "train_time_s": train_s,
        "setting": args.setting,
        "num_env_runners": args.num_env_runners,
        "n_swarms_per_runner": n_swarms,
        "n_agents": probe.n_agents,
        "eval_swarms": args.eval_swarms,
        "eval_seed": eval_seed,
        "seed": args.seed,
        "address": args.address,
        "ray": ray.__version__,
        "command": "baselines/train_rllib.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    with open(run / "curve.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (run / "result.json").write_text(json.dumps(result_json, indent=2))
    best_policy.info = {"script": "baselines/train_rllib.py", **result_json}
    best_policy.save(run / "policy.npz")
    algo.stop()
    ray.shutdown()
    print(
        f"trained {steps:,} agent-steps in {wall:.0f} s: best checkpoint (at "
        f"{best_row['agent_steps']:,}) final distance {final:.4f}, last {last:.4f}, "
        f"law {law:.4f}, floor {floor:.4f} -> {run}"
    )
    return result_json


if __name__ == "__main__":
    main()
