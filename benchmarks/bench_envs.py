"""Cost of a step through each coverage face against the core step alone.

Run: ``.venv/bin/python benchmarks/bench_envs.py`` (or ``make bench``); ``--n`` sets
the swarm sizes, ``--swarms`` the number of swarms B of the batched faces.

Setting: 2-D, case-1 field, the defaults of ``swarm_envs/Coverage-v0`` (all three
controls, ``"field"`` observation, TV on 8×8 cells), actions of the diffusion law
computed once (the policy is not timed). For each N, in one process and
interleaved (so drift in machine load hits every row alike), best of 7 rounds:

* ``core``: ``Swarm.step`` on the same (B, N) controls (D, a, H as contiguous
  arrays, validation on): the simulator alone;
* ``core+obs``: ``core`` plus the agents' field lookup in the same 1024² table the
  envs use (what a closed loop on the core alone needs);
* ``VectorEnv``: ``CoverageVectorEnv.step`` (B swarms; validation, clipping, the
  step, the observations, the metric, rewards, infos);
* ``AgentVecEnv``: ``step_async`` + ``step_wait`` (normalised actions, difference
  reward, per-swarm info dicts);
* ``Parallel (dict)``: ``CoverageParallelEnv.step`` (one swarm; packing the action
  dict and unpacking observation, reward, termination and info dicts).

It prints a Markdown table of ms per step, agent-steps/s and the cost relative to
``core``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import coverage_v0
from swarm_envs.core import Swarm
from swarm_envs.policies import DiffusionLaw
from swarm_envs.wrappers import AgentVecEnv


def _time(fn: Callable[[], object], inner: int) -> float:
    t0 = time.perf_counter()
    for _ in range(inner):
        fn()
    return (time.perf_counter() - t0) / inner


def bench(n: int, n_swarms: int, rounds: int = 7) -> dict[str, float]:
    """Seconds per step of each path for B = ``n_swarms`` swarms of N = ``n``."""
    big = 10**9  # no truncation during the benchmark
    vec = gym.make_vec(
        "swarm_envs/Coverage-v0", num_envs=n_swarms, n_agents=n, max_steps=big
    )
    obs, _ = vec.reset(seed=0)
    law = DiffusionLaw.for_env(vec)
    acts = law(obs.reshape(-1, obs.shape[-1])).reshape(n_swarms, n, -1)
    task = vec.unwrapped.task

    swarm = Swarm(task.domain, task.swarm.positions.copy(), dtype=np.float32)
    rng = np.random.default_rng(0)
    d = np.ascontiguousarray(acts[..., 0])
    a = np.ascontiguousarray(acts[..., 1:3])
    h = np.ascontiguousarray(acts[..., 3])
    table = task.table

    def core() -> None:
        swarm.step(rng, task.dt, d, a, h, task.k)

    def core_obs() -> None:
        swarm.step(rng, task.dt, d, a, h, task.k)
        table.value(swarm.positions)

    agent_vec = AgentVecEnv(n_swarms, n_agents=n, max_steps=big)
    agent_vec.seed(0)
    agent_vec.reset()
    norm = agent_vec.normalize_actions(acts.reshape(n_swarms * n, -1))

    def agent_step() -> None:
        agent_vec.step_async(norm)
        agent_vec.step_wait()

    par = coverage_v0.parallel_env(n_agents=n, max_steps=big)
    par_obs, _ = par.reset(seed=0)
    par_acts = law.act(par_obs)

    paths: dict[str, Callable[[], object]] = {
        "core": core,
        "core+obs": core_obs,
        "VectorEnv": lambda: vec.step(acts),
        "AgentVecEnv": agent_step,
        "Parallel (dict)": lambda: par.step(par_acts),
    }
    inner = max(3, 1_000_000 // (n * n_swarms))
    best = dict.fromkeys(paths, np.inf)
    for _ in range(rounds):
        for name, fn in paths.items():
            k = inner if name != "Parallel (dict)" else max(2, inner // 10)
            best[name] = min(best[name], _time(fn, k))
    return best


def main() -> None:
    """Print the benchmark table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="*", default=[3000, 100_000])
    ap.add_argument("--swarms", type=int, default=1, help="B for the batched faces")
    args = ap.parse_args()
    print(
        "2-D, case-1 field, default controls (D, a, H) and observation (F), "
        f"B = {args.swarms} swarm(s) for VectorEnv/AgentVecEnv, 1 for the dict path\n"
    )
    print("| N | path | ms / step | agent-steps / s | × core |")
    print("|---|---|---|---|---|")
    for n in args.n:
        r = bench(n, args.swarms)
        for name, sec in r.items():
            agents = n if name == "Parallel (dict)" else n * args.swarms
            print(
                f"| {n:,} | {name} | {1e3 * sec:.3f} | {agents / sec:.3g} | "
                f"{sec / r['core'] * (args.swarms * n / agents):.2f} |"
            )


if __name__ == "__main__":
    main()
