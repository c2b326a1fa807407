"""The kinematic models' targets, measured in one run (ratios, interleaved rounds).

Run: ``.venv/bin/python benchmarks/bench_kinematics.py`` (``--n``, ``--rounds``,
``--steps``, ``--quick``). Prints one JSON object (and writes it to ``--out``):

* ``step_cost``: the engine step of each model at N agents (``engine.step`` with
  fixed random actions, one thread, the lookup included) on the numba and the numpy
  backends, in ms, and its ratio to the diffusive model's on the same backend;
  best of ``--rounds`` interleaved rounds (target: ≤ 1.5);
* ``speed_law``: SpeedLaw on the unicycle with specular walls, N agents, case-1
  field, ``--steps`` steps of ``--dt``: the distance to μ_F over the last fifth in
  floors (target: ≤ 1.5);
* ``slide``: the same law with slide walls: the distance in floors and the wall
  excess (the fraction of agents within one metric cell of a wall against μ_F's);
* ``tumble_law``, ``langevin_law``: the other laws, as ``speed_law``;
* ``learned_slide``: the shipped ``unicycle_slide`` policy on slide walls, as
  ``slide`` (target: ≤ 2);
* ``gaps``: mean-field spectral gaps on case 1 (64² cells for the diffusion laws,
  32² × 16 headings for the kinematic ones) at the default bounds.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401
from swarm_envs.core.domain import CellGrid
from swarm_envs.core.engine import fast_available, use_backend
from swarm_envs.core.fields import case1_field
from swarm_envs.core.kinematic_mean_field import HeadingMeanField
from swarm_envs.core.mean_field import MeanField
from swarm_envs.policies import (
    LangevinLaw,
    SpeedLaw,
    TumbleLaw,
    available_policies,
    load_policy,
)

MODELS = ("diffusive", "unicycle", "run_and_tumble", "second_order")


def step_cost(n: int, rounds: int) -> dict[str, Any]:
    """ms per engine step of each model, and its ratio to the diffusive one's."""
    out: dict[str, Any] = {}
    for backend in ["numba"] * fast_available() + ["numpy"]:
        with use_backend(backend):
            envs = {}
            for m in MODELS:
                env = gym.make(
                    "swarm_envs/Coverage-v2", n_agents=n, dynamics=m, threads=1
                )
                env.reset(seed=0)
                rng = np.random.default_rng(0)
                space = env.action_space
                act = rng.uniform(space.low, space.high).astype(np.float32)
                task = env.unwrapped.task
                task._engine_step(act.reshape(n, -1), False)  # (compiles)
                envs[m] = (task, act.reshape(n, -1))
            best = dict.fromkeys(MODELS, np.inf)
            for _ in range(rounds):
                for m, (task, act) in envs.items():
                    t0 = time.perf_counter()
                    for _ in range(5):
                        task.engine.step(
                            act,
                            task._engine_columns,
                            task._engine_bounds[False],
                            task.dt,
                        )
                    best[m] = min(best[m], (time.perf_counter() - t0) / 5)
        out[backend] = {
            m: {
                "ms": round(best[m] * 1e3, 3),
                "ratio": round(best[m] / best["diffusive"], 3),
            }
            for m in MODELS
        }
    return out


def law_run(law: Any, n: int, steps: int, dt: float, **kw: Any) -> dict[str, float]:
    """Distance in floors over the last fifth of ``steps`` steps, and the wall excess."""
    env = gym.make(
        "swarm_envs/Coverage-v2", n_agents=n, max_steps=steps + 1, dt=dt, **kw
    )
    pol = law.for_env(env)
    obs, _ = env.reset(seed=0)
    late = []
    for t in range(steps):
        obs, _, _, _, info = env.step(pol(obs))
        if t >= steps - steps // 5:
            late.append(info["distance"] / info["floor"])
    task = env.unwrapped.task
    g = task.metric_grid
    x = task.positions[0]
    lo, hi = task.domain.low, task.domain.high
    w = (hi - lo) / np.array(g)
    near = ((x < lo + w) | (x > hi - w)).any(axis=1).mean()
    p = task.target.reshape(g)
    share = 1.0 - p[1:-1, 1:-1].sum()
    return {
        "distance_in_floors": round(float(np.mean(late)), 3),
        "floor": round(float(info["floor"]), 5),
        "wall_fraction": round(float(near), 4),
        "wall_fraction_mu_f": round(float(share), 4),
        "wall_excess": round(float(near / share), 3),
    }


def gaps() -> dict[str, float]:
    """Mean-field spectral gaps on case 1 at the default bounds."""
    f = case1_field()
    c = 30.0 * f.min
    grid = CellGrid(f.domain, (64, 64))
    diff = MeanField.from_controls(
        f, grid, lambda F, g=None: (np.sqrt(f.min) / np.sqrt(F), None, None)
    )
    out = {"diffusion law (d_max 1)": diff.spectral_gap()}
    out["speed law (speed_max 30, D_r 1)"] = HeadingMeanField.for_law(
        f, c, 32, 16, d_rot=1.0
    ).spectral_gap()
    out["tumble law (speed_max 30, tumble_max 100)"] = HeadingMeanField.for_law(
        f, c, 32, 16, tumble_rate=100.0, v_top=30.0
    ).spectral_gap()
    return {k: round(v, 4) for k, v in out.items()}


def main() -> None:
    """Measure and print the targets."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument(
        "--dt",
        type=float,
        default=0.002,
        help="the laws' step (v2's default at N = 3000; its default at N = 1e5, "
        "0.00079, comes from the diffusion law's hold bias)",
    )
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    ap.add_argument("--out", default=None)
    ap.add_argument(
        "--parts",
        default="step_cost,laws,learned,gaps",
        help="comma-separated parts to measure (default: all)",
    )
    args = ap.parse_args()
    n, steps = (5000, 100) if args.quick else (args.n, args.steps)
    res: dict[str, Any] = {"n": n, "steps": steps, "dt": args.dt}
    parts = set(args.parts.split(","))
    if "step_cost" in parts:
        res["step_cost"] = step_cost(n, args.rounds)
    if "learned" in parts and "unicycle_slide" in available_policies():
        pol = load_policy("unicycle_slide")
        res["learned_slide"] = law_run(
            pol,
            n,
            steps,
            args.dt,
            **{
                k: v
                for k, v in pol.env_kwargs.items()
                if k not in ("n_agents", "max_steps")
            },
        )
    if "laws" in parts:
        laws(res, n, steps, args.dt)
    if "gaps" in parts:
        res["gaps"] = gaps()
    text = json.dumps(res, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


def laws(res: dict[str, Any], n: int, steps: int, dt: float) -> None:
    """The laws' runs (see the module docstring)."""
    res["speed_law"] = law_run(SpeedLaw, n, steps, dt, dynamics="unicycle")
    res["slide"] = law_run(SpeedLaw, n, steps, dt, dynamics="unicycle", walls="slide")
    res["tumble_law"] = law_run(TumbleLaw, n, steps, dt, dynamics="run_and_tumble")
    res["langevin_law"] = law_run(
        LangevinLaw,
        n,
        steps,
        dt,
        dynamics="second_order",
        observations=("field", "gradient"),
    )


if __name__ == "__main__":
    main()
