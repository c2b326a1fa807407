"""Sensing: what the density and neighbour observations cost, and what they buy.

Run: ``python benchmarks/bench_sensing.py`` (all parts) or one of ``--cost``,
``--search``, ``--laws``, ``--collisions``. The machine these figures come from is
named in ``docs/sensing.md`` with the figures.

* ``--cost``: ``swarm_envs/Coverage-v2``'s VectorEnv step (2-D, case-1 field, all
  three controls, constant actions) at N = ``--n`` (default 10⁵) agents and B = 1
  with observations ``("field",)`` (the plain step), ``("field", "density")``
  (with and without ``"density_gradient"``; the default binned estimate and
  ``sensing_method="exact"``) and ``("field", "neighbours")`` (k = 8), on
  ``--threads`` threads, at
  ``--neighbours`` expected agents per sensing disk (the radius follows), from a
  uniform start (``init="uniform"``: the density sensing sees at the target). Rounds
  are interleaved and the ratios are of the medians of one run.
* ``--search``: the neighbour search alone, numba cell lists against the reference
  (``scipy.spatial.cKDTree.query_pairs`` and the numpy sums).
* ``--laws``: convergence on case 1, N = 3000, 2-D, equal bounds (the defaults of
  Coverage-v2: d_max = 1, v_max = 30), B = ``--swarms`` swarms from the Gaussian
  start: the steps until the mean TV over the swarms first falls to 1.2× the
  sampling floor, and the mean TV over the last 200 steps, for the paper's
  diffusion and advection laws and the feedback laws (``--method`` the density
  estimate: ``binned``, the default, or ``exact``).
* ``--collisions``: hard-core agents of radius a under the diffusion law: the
  stationary TV (steps 800–1200) against the floor, and the smallest distance
  between two agents of a swarm over the run.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs.core.engine import neighbours as nb
from swarm_envs.policies import (
    AdvectionDiffusionLaw,
    DensityDiffusionLaw,
    DensityDriftLaw,
    DiffusionLaw,
)


def radius_for(neighbours: float, n: int) -> float:
    """The radius whose disk holds ``neighbours`` agents of a uniform swarm (unit square)."""
    return float(np.sqrt(neighbours / (np.pi * n)))


def bench_cost(n: int, neighbours: float, threads: int, rounds: int) -> None:
    r = radius_for(neighbours, n)
    rows = {
        "plain (field)": (("field",), "binned"),
        "density": (("field", "density"), "binned"),
        "density + gradient": (("field", "density", "density_gradient"), "binned"),
        "density, exact": (("field", "density"), "exact"),
        "density + gradient, exact": (
            ("field", "density", "density_gradient"),
            "exact",
        ),
        "neighbours (k = 8)": (("field", "neighbours"), "binned"),
    }
    envs = {}
    for name, (obs, method) in rows.items():
        env = gym.make_vec(
            "swarm_envs/Coverage-v2",
            num_envs=1,
            n_agents=n,
            observations=obs,
            sensing_radius=r,
            sensing_method=method,
            k_neighbours=8,
            threads=threads,
            max_steps=10**6,
            init="uniform",
        )
        env.reset(seed=0)
        envs[name] = env
    act = np.zeros((1, n, 4), dtype=np.float32)
    act[..., 0] = 0.5
    times: dict[str, list[float]] = {k: [] for k in rows}
    for _ in range(rounds):
        for name, env in envs.items():
            t = time.perf_counter()
            env.step(act)
            times[name].append(time.perf_counter() - t)
    base = float(np.median(times["plain (field)"]))
    print(f"N = {n}, r = {r:.4g} ({neighbours:g} agents per disk), threads = {threads}")
    print("| observations | ms per step | × plain |\n|---|---|---|")
    for name, ts in times.items():
        med = float(np.median(ts))
        print(f"| {name} | {1e3 * med:.2f} | {med / base:.2f} |")


def bench_search(n: int, neighbours: float, threads: int, rounds: int) -> None:
    r = radius_for(neighbours, n)
    rng = np.random.default_rng(0)
    x = rng.random((1, n, 2)).astype(np.float32)
    lo, hi = np.zeros(2), np.ones(2)
    nb.search(x, lo, hi, r, 8, True, threads)  # (compile)
    ts: dict[str, list[float]] = {
        "cells sums": [],
        "cells k=8": [],
        "cKDTree sums+k=8": [],
    }
    for i in range(rounds):
        t = time.perf_counter()
        nb.search(x, lo, hi, r, 0, True, threads)
        ts["cells sums"].append(time.perf_counter() - t)
        t = time.perf_counter()
        nb.search(x, lo, hi, r, 8, False, threads)
        ts["cells k=8"].append(time.perf_counter() - t)
        if i < 2:
            t = time.perf_counter()
            nb.search_reference(x, r, 8, True)
            ts["cKDTree sums+k=8"].append(time.perf_counter() - t)
    print(
        f"search, N = {n}, r = {r:.4g} ({neighbours:g} per disk), threads = {threads}"
    )
    print("| search | ms |\n|---|---|")
    for name, v in ts.items():
        print(f"| {name} | {1e3 * float(np.median(v)):.1f} |")


def run_law(
    law_cls: Any,
    obs: tuple,
    controls: tuple,
    swarms: int,
    steps: int,
    seed: int,
    params: dict,
    **kw: Any,
) -> tuple[np.ndarray, float]:
    sensed = {"density", "density_gradient", "neighbours"} & set(obs)
    if not sensed:
        kw.pop("sensing_method", None)
    env = gym.make_vec(
        "swarm_envs/Coverage-v2",
        num_envs=swarms,
        observations=obs,
        controls=controls,
        max_steps=steps + 1,
        **kw,
    )
    law = law_cls.for_env(env, **params)
    o, info = env.reset(seed=seed)
    floor = float(info["floor"][0])
    dist = []
    for _ in range(steps):
        o, _, _, _, info = env.step(law(o))
        dist.append(float(np.mean(info["distance"])))
    env.close()
    return np.asarray(dist), floor


def bench_laws(swarms: int, steps: int, seed: int, method: str = "binned") -> None:
    cases = {
        "DiffusionLaw (paper)": (DiffusionLaw, ("field",), ("diffusion",)),
        "AdvectionDiffusionLaw (paper, corrected)": (
            AdvectionDiffusionLaw,
            ("field", "gradient"),
            ("diffusion", "drift"),
        ),
        "DensityDiffusionLaw (α = 1)": (
            DensityDiffusionLaw,
            ("field", "density"),
            ("diffusion",),
        ),
        "DensityDiffusionLaw (α = 2)": (
            DensityDiffusionLaw,
            ("field", "density"),
            ("diffusion",),
            {"alpha": 2.0},
        ),
        "DensityDriftLaw (κ = 0.5) = DensityFeedbackLaw": (
            DensityDriftLaw,
            ("field", "gradient", "density", "density_gradient"),
            ("diffusion", "drift"),
        ),
        "DensityDriftLaw (κ = 2)": (
            DensityDriftLaw,
            ("field", "gradient", "density", "density_gradient"),
            ("diffusion", "drift"),
            {"kappa": 2.0},
        ),
    }
    results = {}
    for name, (cls, obs, ctl, *params) in cases.items():
        t = time.perf_counter()
        d, floor = run_law(
            cls,
            obs,
            ctl,
            swarms,
            steps,
            seed,
            params[0] if params else {},
            sensing_method=method,
        )
        hit = np.flatnonzero(d <= 1.2 * floor)
        results[name] = (int(hit[0]) + 1 if hit.size else None, d[-200:].mean(), floor)
        print(f"  ({name}: {time.perf_counter() - t:.0f} s)", flush=True)
    base = results["DiffusionLaw (paper)"][0]
    print(
        f"case 1, N = 3000, 2-D, B = {swarms}, {steps} steps, seed {seed}, "
        f"sensing_method={method}"
    )
    print("| law | steps to 1.2× floor | × diffusion law | TV (last 200) / floor |")
    print("|---|---|---|---|")
    for name, (s, tail, floor) in results.items():
        ratio = f"{s / base:.2f}" if s and base else "—"
        print(
            f"| {name} | {s if s else 'not reached'} | {ratio} | {tail / floor:.2f} |"
        )


def bench_collisions(swarms: int, radii: list[float], seed: int) -> None:
    print(
        "| agent_radius | packing fraction | TV (800–1200) / floor | min distance / 2a |"
    )
    print("|---|---|---|---|")
    for a in radii:
        kw = {} if a == 0 else {"agent_radius": a, "collisions": "hard"}
        env = gym.make_vec(
            "swarm_envs/Coverage-v2",
            num_envs=swarms,
            observations=("field",),
            controls=("diffusion",),
            max_steps=1300,
            **kw,
        )
        law = DiffusionLaw.for_env(env)
        o, info = env.reset(seed=seed)
        floor = float(info["floor"][0])
        tail, dmin = [], np.inf
        for t in range(1200):
            o, _, _, _, info = env.step(law(o))
            if t >= 800:
                tail.append(float(np.mean(info["distance"])))
            if a > 0 and t % 100 == 99:
                x = env.unwrapped.positions if hasattr(env, "unwrapped") else None
                x = np.asarray(env.get_wrapper_attr("positions")) if x is None else x
                dmin = min(dmin, _min_distance(x))
        n = 3000
        phi = n * np.pi * a * a
        md = f"{dmin / (2 * a):.3f}" if a > 0 else "—"
        print(f"| {a:g} | {phi:.3f} | {np.mean(tail) / floor:.3f} | {md} |")
        env.close()


def _min_distance(x: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    out = np.inf
    for xb in x:
        d, _ = cKDTree(xb.astype(np.float64)).query(xb.astype(np.float64), k=2)
        out = min(out, float(d[:, 1].min()))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cost", action="store_true")
    p.add_argument("--search", action="store_true")
    p.add_argument("--laws", action="store_true")
    p.add_argument("--collisions", action="store_true")
    p.add_argument("--n", type=int, default=100_000)
    p.add_argument("--neighbours", type=float, default=32.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rounds", type=int, default=20)
    p.add_argument("--swarms", type=int, default=8)
    p.add_argument("--steps", type=int, default=1200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", choices=("binned", "exact"), default="binned")
    p.add_argument("--radii", type=float, nargs="+", default=[0.0, 0.002, 0.004])
    a = p.parse_args()
    every = not (a.cost or a.search or a.laws or a.collisions)
    if a.cost or every:
        bench_cost(a.n, a.neighbours, a.threads, a.rounds)
    if a.search or every:
        bench_search(a.n, a.neighbours, a.threads, a.rounds)
    if a.laws or every:
        bench_laws(a.swarms, a.steps, a.seed, a.method)
    if a.collisions or every:
        bench_collisions(a.swarms, a.radii, a.seed)


if __name__ == "__main__":
    main()
