"""An upper bound on the two-thread speed-up, from one-thread CPU times per chunk.

Run: ``.venv/bin/python benchmarks/bench_threads.py`` (``--n``, ``--swarms``).

On a machine whose cores are busy with other jobs, the wall time of a two-thread
step says little about idle cores. This script instead times, on one thread and in
process CPU time, each chunk job of the step (the chunked core's move and the
coverage task's action clip, both run by ``swarm_envs.core.parallel.run_chunks``)
and the rest of the step (serial: seeding, validation, the lookup, the metric,
Python). It then
schedules the measured jobs in order onto T workers (as the pool takes them) and
prints the projected speed-up serial + Σ jobs over serial + makespan. It is an upper
bound: it ignores the GIL held by each job's Python lines and the memory bandwidth
the workers share.
"""

from __future__ import annotations

import argparse
import heapq
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs.core import swarm as swarm_module
from swarm_envs.policies import DiffusionLaw
from swarm_envs.tasks import coverage as coverage_module

#: CPU seconds of each chunk job, one list per ``run_chunks`` call (a batch).
_BATCHES: list[list[float]] = []


def _timed_run_chunks(
    job: Callable[[int], Any], n_chunks: int, threads: int, min_chunks: int = 1
) -> list:
    """``run_chunks`` on the calling thread, each job's thread CPU time recorded."""
    out, times = [], []
    for j in range(n_chunks):
        c0 = time.thread_time()
        out.append(job(j))
        times.append(time.thread_time() - c0)
    _BATCHES.append(times)
    return out


def _makespan(jobs: list[float], workers: int) -> float:
    """In-order list scheduling: each job to the worker that frees up first."""
    free = [0.0] * workers
    for t in jobs:
        heapq.heappush(free, heapq.heappop(free) + t)
    return max(free)


def bench(
    n: int, b: int, steps: int, rounds: int, core: bool = False
) -> tuple[float, float, float]:
    """(CPU s per step, chunk-job share, projected two-thread speed-up)."""
    vec = gym.make_vec(
        "swarm_envs/Coverage-v1", num_envs=b, n_agents=n, max_steps=10**9, threads=1
    )
    obs, _ = vec.reset(seed=0)
    law = DiffusionLaw.for_env(vec)
    acts = law(obs.reshape(-1, obs.shape[-1])).reshape(b, n, -1)
    task = vec.unwrapped.task
    phys = task.check_actions(acts)
    d, a, h = phys[0], phys[1:3].transpose(1, 2, 0), phys[3]
    rng = np.random.default_rng(0)

    def step() -> None:
        if core:  # the core step alone, as bench_core.py times it
            task.swarm.step(rng, task.dt, d, a, h, task.k, check=False)
        else:
            vec.step(acts)

    best = (np.inf, 0.0, 0.0)
    for _ in range(rounds):
        _BATCHES.clear()
        c0 = time.process_time()
        for _ in range(steps):
            step()
        total = (time.process_time() - c0) / steps
        jobs = sum(sum(batch) for batch in _BATCHES) / steps
        # A batch's jobs go to the workers in order; batches follow one another.
        span = sum(_makespan(batch, 2) for batch in _BATCHES) / steps
        serial = max(0.0, total - jobs)
        if total < best[0]:
            best = (total, jobs / total, total / (serial + span))
    return best


def main() -> None:
    """Print the projected speed-ups."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="*", default=[100_000, 1_000_000])
    ap.add_argument("--swarms", type=int, default=1)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--core", action="store_true", help="the core step alone")
    args = ap.parse_args()
    swarm_module.run_chunks = _timed_run_chunks  # type: ignore[assignment]
    coverage_module.run_chunks = _timed_run_chunks  # type: ignore[assignment]
    what = "core step (Swarm.step)" if args.core else "VectorEnv step"
    print(f"Coverage-v1 {what}, diffusion-law actions, one thread, CPU time\n")
    print("| B × N | CPU ms / step | share in chunk jobs | projected T=2 speed-up |")
    print("|---|---|---|---|")
    for n in args.n:
        total, share, speed = bench(n, args.swarms, args.steps, args.rounds, args.core)
        print(
            f"| {args.swarms} × {n:,} | {1e3 * total:.3f} | {share:.2f} | "
            f"≤ {speed:.2f}× |",
            flush=True,
        )


if __name__ == "__main__":
    main()
