"""RLlib sampling throughput on the coverage task: agent slots vs multi-agent, 1 vs 2 runners.

Three measurements, all in agent-steps per second of wall time (one agent stepping
once is one agent-step), diffusion control, field observation, N agents per swarm:

1. **Paths** (one process, RLlib's env runners built locally): the agent-slot
   ``SingleAgentEnvRunner`` (vector entry point) against the ``MultiAgentEnvRunner``
   on ``ParallelPettingZooEnv(coverage_v0.parallel_env)``, one swarm each, the same
   default PPO module; plus the bare task step for the env's share of the time.
2. **Env runners**: ``K`` remote env runners sampling one PPO iteration's fragments
   in parallel (``env_runner_group.foreach_env_runner(sample)``), K = 1 and 2.
3. **Training**: agent-steps per second of ``algo.train()`` (sampling + PPO update)
   with K = 1 and 2.

Run (a few minutes)::

    .venv-rllib/bin/python benchmarks/bench_rllib.py            # N = 3000
    .venv-rllib/bin/python benchmarks/bench_rllib.py --n-agents 500 --repeats 2

and it writes ``results/bench_rllib.json``. Timings depend on the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

import swarm_envs.rllib as sr
from swarm_envs.wrappers.agent_slot_vector_env import AgentSlotVectorEnv

ENV = dict(controls=["diffusion"], observations=["field"], reward="difference")


def agent_steps(episodes: list[Any]) -> int:
    """Agent-steps in the episodes (chunks) an env runner returned."""
    total = 0
    for e in episodes:
        total += e.agent_steps() if hasattr(e, "agent_steps") else len(e)
    return total


def best_rate(fn, repeats: int) -> tuple[float, list[float]]:
    """Highest agent-steps/s of ``repeats`` calls of ``fn() -> agent_steps``."""
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        n = fn()
        rates.append(n / (time.perf_counter() - t))
    return max(rates), rates


def bench_paths(n_agents: int, steps: int, repeats: int) -> dict[str, Any]:
    """Local env runners: agent slots vs multi-agent, same module, same swarm."""
    env_kw = {**ENV, "n_agents": n_agents}
    slot_cfg = sr.agent_slot_config(PPOConfig(), n_swarms=1, slot_infos=False, **env_kw)
    slot = SingleAgentEnvRunner(config=slot_cfg)
    slot.sample(num_timesteps=n_agents, random_actions=False)  # warm-up
    slot_rate, slot_all = best_rate(
        lambda: agent_steps(slot.sample(num_timesteps=n_agents * steps)), repeats
    )
    slot.stop()

    ma_cfg = sr.multi_agent_config(PPOConfig(), **env_kw)
    ma = MultiAgentEnvRunner(config=ma_cfg)
    ma.sample(num_timesteps=n_agents)
    ma_rate, ma_all = best_rate(
        lambda: agent_steps(ma.sample(num_timesteps=n_agents * steps)), repeats
    )
    ma.stop()

    env = AgentSlotVectorEnv(1, slot_infos=False, **env_kw)
    env.reset(seed=0)
    act = np.zeros((n_agents, 1), np.float32)

    def bare() -> int:
        for _ in range(steps):
            env.step(act)
        return n_agents * steps

    env_rate, _ = best_rate(bare, repeats)
    return {
        "n_agents": n_agents,
        "agent_slot_steps_per_s": slot_rate,
        "multi_agent_steps_per_s": ma_rate,
        "speedup": slot_rate / ma_rate,
        "env_only_steps_per_s": env_rate,
        "env_share_agent_slot": slot_rate / env_rate,
        "env_share_multi_agent": ma_rate / env_rate,
        "runs": {"agent_slot": slot_all, "multi_agent": ma_all},
    }


def build_algo(n_agents: int, n_swarms: int, runners: int, fragment: int) -> Any:
    """PPO on the agent-slot env with ``runners`` remote env runners."""
    config = PPOConfig().framework("torch").debugging(seed=0)
    sr.agent_slot_config(
        config, n_swarms=n_swarms, slot_infos=False, n_agents=n_agents, **ENV
    )
    slots = n_agents * n_swarms
    config.env_runners(
        num_env_runners=runners,
        rollout_fragment_length=fragment,
        num_cpus_per_env_runner=1,
    )
    config.training(
        train_batch_size_per_learner=fragment * slots * runners,
        minibatch_size=min(12000, fragment * slots * runners),
        num_epochs=4,
    )
    config.rl_module(model_config={"fcnet_hiddens": [32, 32], "vf_share_layers": False})
    return config.build_algo()


def bench_runners(
    n_agents: int, n_swarms: int, fragment: int, repeats: int, iters: int
) -> dict[str, Any]:
    """Parallel sampling and training throughput with 1 and 2 env runners."""
    out: dict[str, Any] = {"n_agents": n_agents, "n_swarms_per_runner": n_swarms}
    for k in (1, 2):
        algo = build_algo(n_agents, n_swarms, k, fragment)
        group = algo.env_runner_group

        def sample(group: Any = group) -> int:
            eps = group.foreach_env_runner(
                lambda r: sum(len(e) for e in r.sample()), local_env_runner=False
            )
            return int(sum(eps))

        sample()  # warm-up (first reset)
        rate, runs = best_rate(sample, repeats)
        first = algo.train()  # warm-up iteration
        t = time.perf_counter()
        for _ in range(iters):
            last = algo.train()
        key = "num_env_steps_sampled_lifetime"
        train_rate = (last[key] - first[key]) / (time.perf_counter() - t)
        out[f"sample_steps_per_s_{k}"] = rate
        out[f"sample_runs_{k}"] = runs
        out[f"train_steps_per_s_{k}"] = train_rate
        algo.stop()
    out["sample_scaling"] = out["sample_steps_per_s_2"] / out["sample_steps_per_s_1"]
    out["train_scaling"] = out["train_steps_per_s_2"] / out["train_steps_per_s_1"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-agents", type=int, default=3000)
    ap.add_argument("--n-swarms", type=int, default=1, help="swarms per env runner")
    ap.add_argument("--steps", type=int, default=32, help="steps per sample call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--iters", type=int, default=2, help="timed PPO iterations")
    ap.add_argument("--only", choices=["paths", "runners"], help="one part only")
    ap.add_argument("--out", default="results/bench_rllib.json")
    args = ap.parse_args()
    ray.init(num_cpus=max(2, os.cpu_count() or 1), include_dashboard=False)
    res: dict[str, Any] = {"cpus": os.cpu_count(), "ray": ray.__version__}
    if args.only != "runners":
        res["paths"] = bench_paths(args.n_agents, args.steps, args.repeats)
    if args.only != "paths":
        res["runners"] = bench_runners(
            args.n_agents, args.n_swarms, args.steps, args.repeats, args.iters
        )
    ray.shutdown()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    report(res, args.n_agents, args.repeats)
    print(f"wrote {out}")


def report(res: dict[str, Any], n_agents: int, repeats: int) -> None:
    """Print the figures."""
    print(f"N = {n_agents}, {os.cpu_count()} CPUs, agent-steps/s (best of {repeats})")
    if "paths" in res:
        p = res["paths"]
        print(f"  agent-slot path   {p['agent_slot_steps_per_s']:>10,.0f}")
        print(f"  multi-agent path  {p['multi_agent_steps_per_s']:>10,.0f}")
        print(f"  speed-up          {p['speedup']:>10.2f}x")
        print(f"  bare task step    {p['env_only_steps_per_s']:>10,.0f}")
    if "runners" in res:
        r = res["runners"]
        print(
            f"  sampling, 1 / 2 env runners  {r['sample_steps_per_s_1']:>9,.0f} / "
            f"{r['sample_steps_per_s_2']:,.0f}  ({r['sample_scaling']:.2f}x)"
        )
        print(
            f"  training, 1 / 2 env runners  {r['train_steps_per_s_1']:>9,.0f} / "
            f"{r['train_steps_per_s_2']:,.0f}  ({r['train_scaling']:.2f}x)"
        )


if __name__ == "__main__":
    main()
