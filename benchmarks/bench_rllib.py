"""RLlib sampling throughput on the coverage task: agent slots vs multi-agent, 1 vs 2 runners.

Three measurements, all in agent-steps per second of wall time (one agent stepping
once is one agent-step), diffusion control, field observation, N agents per swarm:

1. **Paths** (one process, RLlib's env runners built locally): the agent-slot
   ``SingleAgentEnvRunner`` (vector entry point) against the ``MultiAgentEnvRunner``
   on ``ParallelPettingZooEnv(coverage_v0.parallel_env)``, one swarm each, the same
   default PPO module; plus the bare task step for the env's share of the time.
2. **Env runners** (``--only runners``, about a minute): one PPO algorithm with two
   remote env runners (one CPU and one torch thread each, no GPU); the timed call is
   ``sample()`` on runner 1 alone, then on both runners at once
   (``env_runner_group.foreach_env_runner``, each runner returning only its step
   count, so the driver waits idle and nothing is shipped back), alternated
   ``--repeats`` times after a warm-up sample, best of each. Both counts come from the
   same processes, interleaved, so a change of the machine's load hits both alike.
   Each call samples ``--runner-steps`` steps of every slot (N·B slots per runner),
   seconds of work against milliseconds of Ray overhead. Each runner also reports
   its process's CPU time, so the table says how many cores the runners actually
   got (on a shared machine, less than two) and agent-steps per runner CPU-second
   (the same for 1 and 2 runners if they do not slow each other down).
3. **Training** (``--only training``): agent-steps per second of ``algo.train()``
   (sampling + PPO update in the driver) with K = 1 and 2 env runners.

Run::

    .venv-rllib/bin/python benchmarks/bench_rllib.py                 # all, N = 3000
    .venv-rllib/bin/python benchmarks/bench_rllib.py --only runners  # 1 vs 2 runners

and it writes ``results/bench_rllib.json`` (with the load average before and after).
Timings depend on the machine's load: 2 runners can only beat 1 by 1.5x where two
cores are free.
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
    # version=0: the same settings as the multi-agent path's coverage_v0
    slot_cfg = sr.agent_slot_config(
        PPOConfig(), n_swarms=1, slot_infos=False, version=0, **env_kw
    )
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

    env = AgentSlotVectorEnv(1, slot_infos=False, version=0, **env_kw)  # as coverage_v0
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
        config,
        n_swarms=n_swarms,
        slot_infos=False,
        n_agents=n_agents,
        version=0,  # the settings of the runs in docs/rllib.md
        **ENV,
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


def _one_torch_thread(runner: Any) -> tuple[int, int]:
    """Set one torch thread in an env runner; (threads before, after)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    return before, torch.get_num_threads()


def tree_cpu_s(root: int) -> float | None:
    """CPU seconds (user + system) of ``root`` and all its descendants (Linux /proc).

    With a local Ray instance the GCS, the raylet and the worker processes are
    descendants of the driver. None where /proc cannot be read.
    """
    try:
        stats = {}
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                try:
                    fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
                except OSError:  # the process ended meanwhile
                    continue
                # fields[1] is the ppid, fields[11:13] utime and stime in ticks
                stats[int(d.name)] = (int(fields[1]), int(fields[11]) + int(fields[12]))
    except OSError:
        return None
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in stats.items():
        children.setdefault(ppid, []).append(pid)
    total, todo = 0, [root]
    while todo:
        pid = todo.pop()
        total += stats.get(pid, (0, 0))[1]
        todo.extend(children.get(pid, []))
    return total / os.sysconf("SC_CLK_TCK")


def bench_runners(
    n_agents: int, n_swarms: int, steps: int, repeats: int
) -> dict[str, Any]:
    """Sampling throughput of 1 and 2 remote env runners, interleaved, best of k."""
    algo = build_algo(n_agents, n_swarms, 2, steps)
    group = algo.env_runner_group
    threads = group.foreach_env_runner(_one_torch_thread, local_env_runner=False)
    per_call = steps * n_agents * n_swarms  # agent-steps of one runner's sample()

    def run_sample(runner: Any) -> tuple[int, float]:
        """(agent-steps, CPU seconds of the runner's process) of one sample()."""
        cpu = time.process_time()
        n = sum(len(e) for e in runner.sample(num_timesteps=per_call))
        return n, time.process_time() - cpu

    def sample(ids: list[int]) -> tuple[int, float]:
        out = group.foreach_env_runner(
            run_sample, local_env_runner=False, remote_worker_ids=ids
        )
        return sum(n for n, _ in out), sum(c for _, c in out)

    sample([1, 2])  # warm-up: first reset, first forward passes
    runs: dict[int, list[float]] = {1: [], 2: []}
    cores: dict[int, list[float]] = {1: [], 2: []}  # runners' CPU s per wall s
    per_cpu: dict[int, list[float]] = {1: [], 2: []}  # agent-steps per CPU s
    driver_cpu = timed = runners_cpu = 0.0
    tree0 = tree_cpu_s(os.getpid())
    for _ in range(repeats):
        for k, ids in ((1, [1]), (2, [1, 2])):
            t, c = time.perf_counter(), time.process_time()
            n, cpu = sample(ids)
            wall = time.perf_counter() - t
            driver_cpu += time.process_time() - c
            timed += wall
            runners_cpu += cpu
            runs[k].append(n / wall)
            cores[k].append(cpu / wall)
            per_cpu[k].append(n / cpu)
    tree1 = tree_cpu_s(os.getpid())
    # CPU of everything else this benchmark started (driver, GCS, raylet, idle
    # workers) while the runners sampled, per second of wall time.
    others = None if tree0 is None or tree1 is None else tree1 - tree0 - runners_cpu
    algo.stop()
    one, two = max(runs[1]), max(runs[2])
    return {
        "n_agents": n_agents,
        "n_swarms_per_runner": n_swarms,
        "steps_per_sample": steps,
        "agent_steps_per_sample_call": per_call,
        "torch_threads_per_runner": threads,
        "sample_steps_per_s_1": one,
        "sample_steps_per_s_2": two,
        "sample_runs_1": runs[1],
        "sample_runs_2": runs[2],
        "sample_scaling": two / one,
        "sample_scaling_median": float(np.median(runs[2]) / np.median(runs[1])),
        "runner_cores_used_1": cores[1],
        "runner_cores_used_2": cores[2],
        "steps_per_runner_cpu_s_1": per_cpu[1],
        "steps_per_runner_cpu_s_2": per_cpu[2],
        "driver_cpu_share": driver_cpu / timed,
        "ray_and_driver_cpu_share": None if others is None else others / timed,
    }


def bench_training(
    n_agents: int, n_swarms: int, fragment: int, iters: int
) -> dict[str, Any]:
    """Training throughput (``algo.train()``) with 1 and 2 env runners."""
    out: dict[str, Any] = {"n_agents": n_agents, "n_swarms_per_runner": n_swarms}
    for k in (1, 2):
        algo = build_algo(n_agents, n_swarms, k, fragment)
        algo.env_runner_group.foreach_env_runner(
            _one_torch_thread, local_env_runner=False
        )
        first = algo.train()  # warm-up iteration
        t = time.perf_counter()
        for _ in range(iters):
            last = algo.train()
        key = "num_env_steps_sampled_lifetime"
        train_rate = (last[key] - first[key]) / (time.perf_counter() - t)
        out[f"train_steps_per_s_{k}"] = train_rate
        algo.stop()
    out["train_scaling"] = out["train_steps_per_s_2"] / out["train_steps_per_s_1"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-agents", type=int, default=3000)
    ap.add_argument("--n-swarms", type=int, default=1, help="swarms per env runner")
    ap.add_argument("--steps", type=int, default=32, help="steps per sample call")
    ap.add_argument(
        "--runner-steps", type=int, default=64, help="steps per runner sample call"
    )
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--iters", type=int, default=2, help="timed PPO iterations")
    ap.add_argument(
        "--only", choices=["paths", "runners", "training"], help="one part only"
    )
    ap.add_argument("--out", default="results/bench_rllib.json")
    args = ap.parse_args()
    # One thread per process for torch / BLAS in the env runners (Ray's workers
    # inherit these); the runners also call torch.set_num_threads(1).
    threads = {k: "1" for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    ray.init(
        num_cpus=max(2, os.cpu_count() or 1),
        num_gpus=0,
        include_dashboard=False,
        runtime_env={"env_vars": threads},
    )
    res: dict[str, Any] = {
        "cpus": os.cpu_count(),
        "ray": ray.__version__,
        "load_average_before": os.getloadavg(),
    }
    parts = [args.only] if args.only else ["paths", "runners", "training"]
    if "paths" in parts:
        res["paths"] = bench_paths(args.n_agents, args.steps, args.repeats)
    if "runners" in parts:
        res["runners"] = bench_runners(
            args.n_agents, args.n_swarms, args.runner_steps, args.repeats
        )
    if "training" in parts:
        res["training"] = bench_training(
            args.n_agents, args.n_swarms, args.steps, args.iters
        )
    res["load_average_after"] = os.getloadavg()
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
            f"  env runners sampling in parallel ({r['agent_steps_per_sample_call']:,}"
            f" agent-steps per runner and call; torch threads per runner, before and "
            "after set_num_threads(1): "
            f"{r['torch_threads_per_runner']})"
        )
        print("  | env runners | agent-steps/s, best | median |")
        print("  |---|---|---|")
        for k in (1, 2):
            runs = r[f"sample_runs_{k}"]
            print(
                f"  | {k} | {r[f'sample_steps_per_s_{k}']:,.0f} | "
                f"{np.median(runs):,.0f} |"
            )
        print(
            f"  | ratio 2 / 1 | {r['sample_scaling']:.2f}x | "
            f"{r['sample_scaling_median']:.2f}x |"
        )
        for k in (1, 2):
            print(
                f"  {k} runner(s): CPU cores busy in the runners (median) "
                f"{np.median(r[f'runner_cores_used_{k}']):.2f}, agent-steps per "
                f"runner CPU-second {np.median(r[f'steps_per_runner_cpu_s_{k}']):,.0f}"
            )
        print(f"  driver CPU while runners sample: {r['driver_cpu_share']:.1%} of wall")
        if r["ray_and_driver_cpu_share"] is not None:
            print(
                "  driver + Ray's daemons CPU while runners sample: "
                f"{r['ray_and_driver_cpu_share']:.1%} of wall"
            )
    if "training" in res:
        t = res["training"]
        print(
            f"  training, 1 / 2 env runners  {t['train_steps_per_s_1']:>9,.0f} / "
            f"{t['train_steps_per_s_2']:,.0f}  ({t['train_scaling']:.2f}x)"
        )
    before = ", ".join(f"{x:.2f}" for x in res["load_average_before"])
    after = ", ".join(f"{x:.2f}" for x in res["load_average_after"])
    print(f"  load average (1, 5, 15 min): before {before}; after {after}")


if __name__ == "__main__":
    main()
