"""The learned neighbour policy against the feedback laws and the paper's, on held-out fields.

Run: ``python benchmarks/bench_neighbour_policy.py --fields case1 random:10000
random:10001 --swarms 4 --steps 400`` (the figures of ``docs/sensing.md``, section
"Learned neighbour policy"; the machine is named there).

On each field (none of them a training field of ``baselines/train_deepsets.py``,
which uses ``random:0``–``random:3``), Coverage-v2 with N = ``--n`` agents, its
default bounds (d_max = 1, v_max = 30) and the Gaussian start, ``--swarms`` swarms
(batch seed ``--seed``, the same swarms for every policy): the steps until the mean
TV over the swarms first falls to 1.2× the sampling floor, and the mean TV over the
last ``--tail`` steps in floors, for the paper's diffusion and (corrected) advection
laws, :class:`~swarm_envs.policies.DensityFeedbackLaw`, the learned policy
(``--policy``, a shipped name or an ``.npz``) and uniformly random actions. The
feedback law and the learned policy use the density estimate the policy was trained
with (its ``env_kwargs["sensing_method"]``).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs.policies import (
    AdvectionDiffusionLaw,
    DensityFeedbackLaw,
    DiffusionLaw,
    load_policy,
)
from swarm_envs.tasks.base import task_of

SENSED = ("field", "gradient", "density", "density_gradient")


class RandomActions:
    """Uniform actions in the env's bounds (seeded)."""

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int) -> None:
        self.low, self.high = low, high
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        shape = (*obs.shape[:-1], len(self.low))
        return self.rng.uniform(self.low, self.high, size=shape).astype(np.float32)


def curve(
    make: Any,
    observations: tuple,
    controls: tuple,
    field: str,
    n: int,
    swarms: int,
    steps: int,
    seed: int,
    **kw: Any,
) -> tuple[np.ndarray, float]:
    """Mean TV over the swarms at each step (steps,), and the floor."""
    env = gym.make_vec(
        "swarm_envs/Coverage-v2",
        num_envs=swarms,
        field=field,
        n_agents=n,
        observations=observations,
        controls=controls,
        max_steps=steps + 1,
        **kw,
    )
    policy = make(env)
    o, info = env.reset(seed=seed)
    floor = float(np.mean(info["floor"]))
    dist = []
    for _ in range(steps):
        o, _, _, _, info = env.step(policy(o))
        dist.append(float(np.mean(info["distance"])))
    env.close()
    return np.asarray(dist), floor


def policies(name: str, seed: int) -> dict[str, tuple]:
    """name -> (make(env) -> policy, observations, controls, extra env keywords)."""
    learned = load_policy(name)
    extra = {
        k: v
        for k, v in learned.env_kwargs.items()
        if k in ("k_neighbours", "sensing_radius", "sensing_method")
    }

    def random(env: Any) -> RandomActions:
        task = task_of(env)[0]
        return RandomActions(task.act_low, task.act_high, seed + 7919)

    return {
        "DiffusionLaw (paper)": (DiffusionLaw.for_env, ("field",), ("diffusion",), {}),
        "AdvectionDiffusionLaw (paper, corrected)": (
            AdvectionDiffusionLaw.for_env,
            ("field", "gradient"),
            ("diffusion", "drift"),
            {},
        ),
        "DensityFeedbackLaw": (
            DensityFeedbackLaw.for_env,
            SENSED,
            ("diffusion", "drift"),
            {k: v for k, v in extra.items() if k == "sensing_method"},
        ),
        f"learned: {name}": (
            learned.for_env,
            tuple(learned.observations),
            tuple(learned.controls),
            extra,
        ),
        "random actions": (random, ("field",), ("diffusion", "drift"), {}),
    }


def main(argv: list[str] | None = None) -> None:
    """Print one table per field."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="deepsets_neighbours")
    p.add_argument("--fields", nargs="+", default=["case1", "random:10000"])
    p.add_argument("--n", type=int, default=3000)
    p.add_argument("--swarms", type=int, default=4)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--tail", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", nargs="*", default=None, help="policy names to run")
    a = p.parse_args(argv)
    cases = policies(a.policy, a.seed)
    for field in a.fields:
        rows = []
        for label, (make, obs, ctl, extra) in cases.items():
            if a.only and label not in a.only:
                continue
            t = time.perf_counter()
            d, floor = curve(
                make, obs, ctl, field, a.n, a.swarms, a.steps, a.seed, **extra
            )
            hit = np.flatnonzero(d <= 1.2 * floor)
            rows.append(
                (
                    label,
                    int(hit[0]) + 1 if hit.size else None,
                    d[-a.tail :].mean() / floor,
                )
            )
            print(f"  ({field}, {label}: {time.perf_counter() - t:.0f} s)", flush=True)
        print(
            f"{field}, N = {a.n}, B = {a.swarms}, {a.steps} steps, seed {a.seed}, "
            f"floor {floor:.4f}"
        )
        print(f"| policy | steps to 1.2× floor | TV (last {a.tail}) / floor |")
        print("|---|---|---|")
        for label, s, tail in rows:
            print(f"| {label} | {s if s else 'not reached'} | {tail:.2f} |")
        print(flush=True)


if __name__ == "__main__":
    main()
