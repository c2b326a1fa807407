"""Cost of a step through each coverage face against the core step alone.

Run: ``.venv/bin/python benchmarks/bench_envs.py`` (or ``make bench``); ``--n`` sets
the swarm sizes, ``--swarms`` the number of swarms B of the batched faces.

Setting: 2-D, case-1 field, the defaults of ``swarm_envs/Coverage-v2`` (``--version
0`` or ``1``: the older ids on numpy's generators; all three controls, ``"field"``
observation, TV on 8×8 cells), the step on
``--threads`` worker threads (default 1), actions of the diffusion law computed
once (the policy is not timed). For each N, in one process and interleaved (so
drift in machine load hits every row alike), best of ``--rounds`` rounds:

* ``normals``: drawing the (B, N, 2) float32 normal numbers of one step alone from
  the env's generator (PCG64) with numpy, the reference of the ``× normals``
  column; ``normals (SFC64)``: the same from an SFC64 generator, what the chunks
  of v1 draw when B·N > 16 384 agents (one chunk draws from the env's
  generator); ``normals (B = 1)``: ``normals`` / B, the reference of the single-swarm faces;
* ``core``: the simulator alone: v2's ``Engine.step`` on the same action rows (its
  clip, step and cell lookup), or v0/v1's ``Swarm.step`` on the same (B, N)
  controls (D, a, H as contiguous arrays, validation on);
* ``core+obs``: ``core`` plus the agents' field lookup in the same 1024² table the
  envs use (what a closed loop on the core alone needs; v2's ``core`` has it);
* ``Env (gym.make)``: the single-swarm Gymnasium face (B = 1) through
  ``gymnasium.make``'s wrappers;
* ``VectorEnv``: ``CoverageVectorEnv.step`` (B swarms; validation, clipping, the
  step, the observations, the metric, rewards, infos); with ``--threads 1 2`` also
  ``VectorEnv T=2`` and its wall speed-up over the first thread count;
* ``AgentVecEnv``: ``step_async`` + ``step_wait`` (normalised actions, difference
  reward, per-swarm info dicts);
* ``Parallel (dict)``: ``CoverageParallelEnv.step`` (one swarm; packing the action
  dict and unpacking observation, reward, termination and info dicts);
* ``VectorEnv (numpy backend)``: v2's VectorEnv on the engine's reference backend
  (what it costs without numba: the same trajectory).

It prints a Markdown table of ms per step, agent-steps/s and the cost relative to
``core`` and to the normals. ``--cpu`` times process CPU time instead of wall
time (the robust figure on a shared machine for one thread; never for threads).

``--defaults`` instead measures what the env defaults were chosen from: the
mean-field spectral gaps, the sampling floors, and particle runs of the diffusion
law (16 swarms × 3000 agents, 2000 steps) at three step sizes: steps to reach 1.2×
the floor, the distance at the default ``max_steps`` and the stationary level (mean
over steps 1000–2000), whose excess over the floor is the Euler–Maruyama bias.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import coverage_v0, coverage_v1, coverage_v2
from swarm_envs.core import Swarm
from swarm_envs.core.engine import ActionBounds, fast_enabled, use_backend
from swarm_envs.policies import DiffusionLaw
from swarm_envs.wrappers import AgentVecEnv


def _time(fn: Callable[[], object], inner: int) -> float:
    """Seconds per call: wall time, or process CPU time when ``_CLOCK`` says so.

    Untimed calls first, half as many as the timed ones (at least one): the rows
    are interleaved, and on a VM the first two-thread steps after another row's
    one-thread steps pay for waking the idle second core and settle over about
    five steps (2.05, 1.45, 1.30, 1.23, 1.14, then 1.06–1.13 ms at B·N = 96 000,
    ``docs/speed.md``), a cost of the interleaving, not of a stepping loop.
    """
    for _ in range(max(1, inner // 2)):
        fn()
    t0 = _CLOCK()
    for _ in range(inner):
        fn()
    return (_CLOCK() - t0) / inner


#: Clock of the benchmark (``--cpu`` switches to process CPU time).
_CLOCK: Callable[[], float] = time.perf_counter


def bench(
    n: int,
    n_swarms: int,
    rounds: int = 7,
    version: int = 1,
    threads: int | None = 1,
    more_threads: tuple[int, ...] = (),
) -> dict[str, float]:
    """Seconds per step of each path for B = ``n_swarms`` swarms of N = ``n``."""
    big = 10**9  # no truncation during the benchmark
    kw = {"n_agents": n, "max_steps": big, "threads": threads}
    env_id = f"swarm_envs/Coverage-v{version}"
    vec = gym.make_vec(env_id, num_envs=n_swarms, **kw)
    obs, _ = vec.reset(seed=0)
    law = DiffusionLaw.for_env(vec)
    acts = law(obs.reshape(-1, obs.shape[-1])).reshape(n_swarms, n, -1)
    task = vec.unwrapped.task

    one = gym.make(env_id, **kw)
    one_obs, _ = one.reset(seed=0)
    one_acts = law(one_obs)

    rng = np.random.default_rng(0)
    table = task.table
    if task.engine is not None:  # (v2: the engine's step, its lookup included)
        engine = task.engine
        rows = np.ascontiguousarray(acts, dtype=np.float32).reshape(n_swarms * n, -1)
        cols = {name: int(sl.start) for name, sl in task.act_layout.columns.items()}
        bounds = ActionBounds.from_limits(task.act_low, task.act_high)

        def core() -> None:
            engine.step(rows, cols, bounds, task.dt)

        core_obs = core
    else:
        swarm = Swarm(
            task.domain,
            task.swarm.positions.copy(),
            dtype=np.float32,
            streams=task.swarm.streams,
            threads=task.swarm.threads,
        )
        d = np.ascontiguousarray(acts[..., 0])
        a = np.ascontiguousarray(acts[..., 1:3])
        h = np.ascontiguousarray(acts[..., 3])

        def core() -> None:
            swarm.step(rng, task.dt, d, a, h, task.k)

        def core_obs() -> None:
            swarm.step(rng, task.dt, d, a, h, task.k)
            table.value(swarm.positions)

    agent_vec = AgentVecEnv(n_swarms, version=version, **kw)
    agent_vec.seed(0)
    agent_vec.reset()
    norm = agent_vec.normalize_actions(acts.reshape(n_swarms * n, -1))

    def agent_step() -> None:
        agent_vec.step_async(norm)
        agent_vec.step_wait()

    module = {0: coverage_v0, 1: coverage_v1, 2: coverage_v2}[version]
    par = module.parallel_env(**kw)
    par_obs, _ = par.reset(seed=0)
    par_acts = law.act(par_obs)

    noise = np.empty((2, n_swarms, n), np.float32)
    sfc = np.random.Generator(np.random.SFC64(0))
    paths: dict[str, Callable[[], object]] = {
        "normals": lambda: rng.standard_normal(dtype=np.float32, out=noise),
        "normals (SFC64)": lambda: sfc.standard_normal(dtype=np.float32, out=noise),
        "core": core,
        "core+obs": core_obs,
        "Env (gym.make)": lambda: one.step(one_acts),
        "VectorEnv": lambda: vec.step(acts),
        "AgentVecEnv": agent_step,
        "Parallel (dict)": lambda: par.step(par_acts),
    }
    if version == 2 and fast_enabled():  # (the reference backend: the same bits)

        def vec_numpy() -> None:
            with use_backend("numpy"):
                vec.step(acts)

        paths["VectorEnv (numpy backend)"] = vec_numpy
    for t in more_threads:  # the VectorEnv on other thread counts, same actions
        other = gym.make_vec(env_id, num_envs=n_swarms, **{**kw, "threads": t})
        other.reset(seed=0)
        paths[f"VectorEnv T={t}"] = lambda other=other: other.step(acts)
    single = ("Env (gym.make)", "Parallel (dict)")
    inner = max(3, 1_000_000 // (n * n_swarms))
    best = dict.fromkeys(paths, np.inf)
    for _ in range(rounds):
        for name, fn in paths.items():
            if name in single:
                k = max(2, inner // (10 * n_swarms)) if n > 20_000 else inner
            else:
                k = inner
            best[name] = min(best[name], _time(fn, k))
    # One swarm on the single-swarm faces: their normals are B times fewer.
    best["normals (B = 1)"] = best["normals"] / n_swarms
    return best


def _law_curve(law_cls: type, kw: dict, swarms: int, steps: int, seed: int) -> tuple:
    """Mean distance per step of an analytic law on a batch of swarms, and the floor."""
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=swarms, max_steps=steps, **kw)
    law = law_cls.for_env(vec)
    obs, info = vec.reset(seed=seed)
    curve = [info["distance"].mean()]
    for _ in range(steps):
        act = law(obs.reshape(-1, obs.shape[-1])).reshape(*obs.shape[:2], -1)
        obs, _, _, _, info = vec.step(act)
        curve.append(info["distance"].mean())
    return np.array(curve), float(info["floor"][0])


def defaults(swarms: int = 16, steps: int = 2000, seed: int = 1) -> None:
    """Print the measurements behind the default dt, d_max, max_steps and metric."""
    from swarm_envs.core import CoverageMetric, as_field
    from swarm_envs.envs.coverage import CoverageTask
    from swarm_envs.policies import AdvectionDiffusionLaw

    task = CoverageTask()
    field = as_field("case1")
    gap_d = DiffusionLaw.from_bounds(field, d_max=task.d_max).mean_field(field, 64)
    gap_a = AdvectionDiffusionLaw.from_bounds(field, d_max=task.d_max, v_max=task.v_max)
    print(
        f"defaults: d_max={task.d_max}, v_max={task.v_max}, dt={task.dt}, "
        f"max_steps={task.max_steps}, N={task.n_agents}, metric={task.metric} on "
        f"{task.metric_grid}\n"
    )
    print(
        f"spectral gap (64² cells): diffusion law {gap_d.spectral_gap():.4f}, "
        f"advection–diffusion law at v_max {gap_a.mean_field(field, 64).spectral_gap():.4f}"
    )
    for cells in (8, 16):
        m = CoverageMetric(field, cells, "tv")
        print(
            f"TV floor at N={task.n_agents} on {cells}² cells: {m.floor(task.n_agents):.4f}"
        )
    print(f"\ndiffusion law, {swarms} swarms × {task.n_agents} agents, seed {seed}:\n")
    print(
        "| dt | √(2dt)·d_max | start | steps to 1.2× floor | at max_steps / floor |"
        " stationary / floor | EM bias |"
    )
    print("|---|---|---|---|---|---|---|")
    for dt in (0.00125, task.dt, 0.00245):
        c, fl = _law_curve(DiffusionLaw, {"dt": dt}, swarms, steps, seed)
        hit = np.flatnonzero(c < 1.2 * fl)
        late = c[steps // 2 :].mean()
        print(
            f"| {dt} | {np.sqrt(2 * dt) * task.d_max:.3f} | {c[0]:.3f} | "
            f"{hit[0] if hit.size else '—'} | {c[task.max_steps] / fl:.3f} | "
            f"{late / fl:.3f} | {late - fl:+.4f} |"
        )
    c, fl = _law_curve(
        AdvectionDiffusionLaw,
        {"observations": ("field", "gradient")},
        swarms,
        task.max_steps,
        seed,
    )
    hit = np.flatnonzero(c < 1.2 * fl)
    print(
        f"\nadvection–diffusion law (v_max={task.v_max}): 1.2× floor after "
        f"{hit[0] if hit.size else '—'} steps, {c[-1] / fl:.3f}× floor at max_steps"
    )


def main() -> None:
    """Print the benchmark table (or, with ``--defaults``, the defaults study)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="*", default=[3000, 100_000])
    ap.add_argument("--swarms", type=int, default=1, help="B for the batched faces")
    ap.add_argument("--defaults", action="store_true", help="the defaults study")
    ap.add_argument("--version", type=int, default=2, choices=[0, 1, 2])
    ap.add_argument(
        "--threads",
        type=int,
        nargs="+",
        default=[1],
        help="the step's threads; more values add VectorEnv rows on those counts",
    )
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument(
        "--cpu", action="store_true", help="process CPU time (shared machines)"
    )
    args = ap.parse_args()
    if args.cpu:
        global _CLOCK
        _CLOCK = time.process_time
    if args.defaults:
        defaults()
        return
    print(
        f"Coverage-v{args.version}: 2-D, case-1 field, default controls (D, a, H) and "
        f"observation (F), B = {args.swarms} swarm(s) for VectorEnv/AgentVecEnv, 1 for "
        f"Env and the dict path, threads={args.threads}, "
        f"{'process CPU' if args.cpu else 'wall'} time\n"
    )
    print("| N | path | ms / step | agent-steps / s | × core | × normals |")
    print("|---|---|---|---|---|---|")
    single = ("Env (gym.make)", "Parallel (dict)", "normals (B = 1)")
    for n in args.n:
        r = bench(
            n,
            args.swarms,
            args.rounds,
            args.version,
            args.threads[0],
            tuple(args.threads[1:]),
        )
        b = args.swarms
        for name, sec in r.items():
            agents = n if name in single else n * b
            norm = r["normals (B = 1)"] if name in single else r["normals"]
            print(
                f"| {n:,} | {name} | {1e3 * sec:.3f} | {agents / sec:.3g} | "
                f"{sec / r['core'] * (b * n / agents):.2f} | {sec / norm:.2f} |",
                flush=True,
            )
        for t in args.threads[1:]:
            name = f"VectorEnv T={t}"
            print(
                f"| {n:,} | speed-up {name} / T={args.threads[0]} | | "
                f"{r['VectorEnv'] / r[name]:.2f}× | | |",
                flush=True,
            )


if __name__ == "__main__":
    main()
