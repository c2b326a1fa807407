"""Evolution strategies for a unicycle policy on slide walls, over random fields.

The policy is the numpy :class:`~swarm_envs.policies.MLPPolicy` without hidden
layer, ``features="log_rel"`` and ``output="log"`` (k = ``--output-scale``), on the
observations (field, heading, wall_contact) and the controls (speed, turn): ten
numbers. With u = log(F / f_min) and c the wall contact flag,

    speed / speed_max = exp(k (a_s·u + h_s·heading + w_s·c + b_s − 1))
    turn = −turn_max + 2 turn_max · exp(k (a_t·u + h_t·heading + w_t·c + b_t − 1))

(each network output clipped to [−1, 1]). ``--search`` picks what is searched:
``contact`` (the default) the wall-contact weight w_t alone, ``turn`` the turn's
five numbers, ``all`` ten; the rest stays SpeedLaw's. (Measured: with the turn's
bias searched, a perturbation of 0.05 already spins every robot at ~300 rad/s,
which destroys the persistent motion the law relies on, and the search drifts
away from the law: docs/kinematics.md.) The search starts at SpeedLaw
(a_s = −1/k, b_s = 1: v = speed_max · f_min / F; b_t = 1 − ln 2 / k: no turn), the
law that slide walls bias (the robots pile up at the walls), plus a small turn on
contact (``--init-contact-turn``: at w_t = 0 the fitness is even in w_t, a left
and a right turn alike, so antithetic ES would see no gradient there); a policy may
learn to turn back when it touches a wall (w_t > 0).

OpenAI-ES as in ``baselines/train_es.py`` (antithetic pairs, centred ranks, Adam,
whose ``es_step`` and ``window_curve`` it imports): the fitness is the team's,
minus the mean distance to μ_F in floors over the last ``--late`` fraction of the
episode, over ``--fields`` new training fields per generation (random:SEED, seeds
0–4999), common random numbers within a generation. The centre is validated on
random:5000 and random:5001 every ``--eval-every`` generations; the export is the
validation-best centre; the benchmark's held-out fields (seeds ≥ 10000) are never
seen.

Run, e.g.::

    nice -n 19 .venv/bin/python baselines/train_es_kinematic.py \\
        --out src/swarm_envs/policies/weights/unicycle_slide.npz
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from train_es import TRAIN_SEED, es_step, window_curve

from swarm_envs.core.fields import random_field
from swarm_envs.envs.coverage import CoverageVectorEnv
from swarm_envs.policies import MLPPolicy

OBSERVATIONS = ("field", "heading", "wall_contact")
CONTROLS = ("speed", "turn")
TRAIN_FIELDS = (0, 5000)
VALIDATION_FIELDS = (5000, 5001)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line arguments."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="the exported policy (.npz)")
    ap.add_argument("--generations", type=int, default=20)
    ap.add_argument("--pairs", type=int, default=6, help="antithetic pairs")
    ap.add_argument("--sigma", type=float, default=0.05, help="weight noise std")
    ap.add_argument("--lr", type=float, default=0.03, help="Adam step size")
    ap.add_argument("--fields", type=int, default=2, help="training fields per gen")
    ap.add_argument("--swarms", type=int, default=1, help="swarms per field")
    ap.add_argument("--n-agents", type=int, default=1000)
    ap.add_argument("--max-steps", type=int, default=600)
    ap.add_argument("--late", type=float, default=0.3)
    ap.add_argument("--walls", default="slide")
    ap.add_argument("--output-scale", type=float, default=4.0, help="k of the output")
    ap.add_argument("--eval-every", type=int, default=5)
    ap.add_argument("--eval-swarms", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--init-contact-turn",
        type=float,
        default=0.05,
        help="w_t at the start: a small turn on wall contact (at exactly 0 the "
        "fitness is even in w_t, left and right turns alike, and antithetic ES "
        "sees no gradient)",
    )
    ap.add_argument(
        "--search",
        choices=("contact", "turn", "all"),
        default="contact",
        help="the parameters searched: the turn's wall-contact weight w_t alone, "
        "the turn output's five (the speed stays SpeedLaw's) or all ten",
    )
    return ap.parse_args(argv)


def linear_policy(theta: np.ndarray, low, high, k: float, **meta: Any) -> MLPPolicy:
    """The policy of θ: one affine layer (4 inputs × 2 outputs, then 2 biases)."""
    w = np.asarray(theta[:8], dtype=np.float64).reshape(4, 2)
    b = np.asarray(theta[8:], dtype=np.float64)
    return MLPPolicy(
        [w],
        [b],
        "identity",
        low,
        high,
        observations=OBSERVATIONS,
        controls=CONTROLS,
        features="log_rel",
        output="log",
        output_scale=k,
        **meta,
    )


def speed_law_theta(k: float) -> np.ndarray:
    """θ of SpeedLaw: v = speed_max · f_min / F, no turn."""
    theta = np.zeros(10)
    theta[0] = -1.0 / k  # u → speed
    theta[8] = 1.0
    theta[9] = 1.0 - math.log(2.0) / k
    return theta


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run ES; export the validation-best centre as a numpy policy."""
    args = parse_args(argv)
    rng = np.random.default_rng(args.seed)
    kw: dict[str, Any] = dict(
        n_agents=args.n_agents,
        max_steps=args.max_steps,
        controls=CONTROLS,
        observations=OBSERVATIONS,
        streams="engine",
        reward="difference",
        dynamics="unicycle",
        walls=args.walls,
    )
    probe = CoverageVectorEnv(1, **{**kw, "field": random_field(seed=0)})
    low, high = probe.task.act_layout.low, probe.task.act_layout.high
    k = args.output_scale

    @functools.lru_cache(maxsize=64)
    def field_of(seed: int) -> Any:
        return random_field(seed=seed)

    def score(
        theta: np.ndarray, seeds: list[int], swarm_seed: int, swarms: int
    ) -> float:
        """Mean late distance in floors over the fields (lower is better)."""
        pol = linear_policy(theta, low, high, k)
        late = []
        for fs in seeds:
            curve, floor = window_curve(
                pol, {**kw, "field": field_of(fs)}, swarms, swarm_seed, args.max_steps
            )
            n = max(1, round(args.late * (len(curve) - 1)))
            late.append(float(curve[-n:].mean()) / floor)
        return float(np.mean(late))

    theta = speed_law_theta(k)
    theta[7] = args.init_contact_turn
    # (the searched entries of θ: the turn column of W and its bias, or all)
    free = {
        "contact": np.array([7]),
        "turn": np.array([1, 3, 5, 7, 9]),
        "all": np.arange(10),
    }[args.search]
    law_val, start_val = (
        score(t, list(VALIDATION_FIELDS), 10_000 + args.seed, args.eval_swarms)
        for t in (speed_law_theta(k), theta)
    )
    adam = (np.zeros(10), np.zeros(10))
    best: tuple[float, np.ndarray, int] | None = None
    rows: list[dict[str, Any]] = []
    log_path = Path(args.out).with_suffix(".csv")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for gen in range(args.generations + 1):
        row: dict[str, Any] = {"generation": gen}
        if gen % args.eval_every == 0 or gen == args.generations:
            val = score(
                theta, list(VALIDATION_FIELDS), 10_000 + args.seed, args.eval_swarms
            )
            row["validation_late"] = val
            if best is None or val < best[0]:
                best = (val, theta.copy(), gen)
        if gen == args.generations:
            row["wall_s"] = round(time.perf_counter() - t0, 1)
            rows.append(row)
            break
        seeds = [
            int(v) for v in rng.choice(np.arange(*TRAIN_FIELDS), args.fields, False)
        ]
        swarm_seed = TRAIN_SEED + gen
        eps = np.zeros((args.pairs, 10))
        eps[:, free] = rng.normal(size=(args.pairs, free.size))
        f_pos = np.array(
            [
                -score(theta + args.sigma * e, seeds, swarm_seed, args.swarms)
                for e in eps
            ]
        )
        f_neg = np.array(
            [
                -score(theta - args.sigma * e, seeds, swarm_seed, args.swarms)
                for e in eps
            ]
        )
        theta, adam = es_step(theta, eps, f_pos, f_neg, adam, gen, args.sigma, args.lr)
        row["population_mean"] = float(np.mean(np.r_[f_pos, f_neg]))
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
    assert best is not None
    wall = time.perf_counter() - t0
    names = list(dict.fromkeys(key for r in rows for key in r))
    with open(log_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=names)
        w.writeheader()
        w.writerows(rows)
    val_best, theta_best, gen_best = best
    env_kwargs = {k_: v for k_, v in kw.items() if k_ not in ("field",)}
    env_kwargs["controls"] = list(CONTROLS)
    env_kwargs["observations"] = list(OBSERVATIONS)
    info = {
        "script": "baselines/train_es_kinematic.py",
        "command": "baselines/train_es_kinematic.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "args": vars(args),
        "algorithm": "OpenAI-ES (antithetic, centred ranks, Adam), team fitness",
        "fitness": f"minus the mean distance over the last {args.late} of the episode "
        f"in floors, mean over {args.fields} training fields per generation",
        "agent_steps": int(
            args.generations
            * 2
            * args.pairs
            * args.fields
            * args.swarms
            * args.n_agents
            * args.max_steps
        ),
        "wall_s": round(wall, 1),
        "selected_generation": gen_best,
        "selected_validation_late": val_best,
        "speed_law_validation_late": law_val,
        "start_validation_late": start_val,
        "fields": {
            "train_seeds": list(TRAIN_FIELDS),
            "validation_seeds": list(VALIDATION_FIELDS),
        },
    }
    pol = linear_policy(
        theta_best,
        low,
        high,
        k,
        env_kwargs=env_kwargs,
        info=info,
        name=Path(args.out).stem,
    )
    pol.save(args.out)
    summary = {
        "out": args.out,
        "validation_late": val_best,
        "speed_law": law_val,
        "start": start_val,
        "generation": gen_best,
        "wall_s": round(wall, 1),
    }
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
