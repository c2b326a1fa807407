"""Evolution strategies for a diffusion-only power law over random fields (one script).

The policy is the numpy :class:`~swarm_envs.policies.MLPPolicy` without hidden layer,
``features="log_rel"`` and ``output="log"`` (k = ``--output-scale``): with
u = log(F / f_min) and τ = t/T (the "time" observation, with ``--time``)

    D / d_max = min(1, exp(ℓ + γ·τ) · (F / f_min)^s)        (γ = 0 without --time)

three numbers θ = (s, ℓ, γ): the exponent, the log gain at the start and its slope in
time. The diffusion law is the member s = −½, ℓ = 0, γ = 0 (its stationary density is
μ_F); any s ≠ −½ biases the end state (density ∝ F^(−2s)), a gain above d_max at low
F flattens the density there, and a gain that falls in time can be fast early and
exact late. The search starts from a constant D (s = 0, ℓ = ``--init-log-gain``),
not from the law.

Why ES and not PPO: the per-agent difference reward PPO needs rewards relieving the
crowding of the transient, and every PPO power law came out steeper than −½
(docs/learning.md). Here the fitness is the team's: over ``--fields`` new training
fields per generation (seeds 0–4999, a seeded draw), the swarm's distance to μ_F over
the last ``--late`` fraction of the episode, in floors, plus ``--area-weight`` times
the mean distance over the whole episode in floors (its area under the curve); with
``--relative`` both as ratios to the diffusion law's on the same field and swarms
(every field then counts alike, as in the benchmark's ratios); on the
benchmark's task (3000 agents, 600 steps, the Gaussian start) by default. OpenAI-ES
as in ``baselines/train_es.py`` (antithetic pairs, centred ranks, Adam), whose
distance-curve rollout it imports; common random numbers within a generation (the
same fields and swarms for the whole population).

Every ``--eval-every`` generations the centre is evaluated on the validation fields
random:5000 and random:5001 (the late term: in floors, or the ratio to the law's with
``--relative``; ``--eval-swarms`` swarms, batch seed 10000 + seed); the export is the validation-best centre. The benchmark's
held-out fields (seeds ≥ 10000) are never seen.

Run, e.g.::

    nice -n 19 .venv/bin/python baselines/train_es_fields.py --time --out runs/esf.npz

Every generation's fitness and every validation go to ``<out>.csv``.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from train_es import TRAIN_SEED, es_step, window_curve

from swarm_envs.benchmark import HELD_OUT_FIELD_SEED
from swarm_envs.core.fields import random_field
from swarm_envs.envs.coverage import CoverageVectorEnv
from swarm_envs.policies import DiffusionLaw, MLPPolicy

#: Training field seeds [lo, hi) and the validation fields (apart from both).
TRAIN_FIELDS = (0, 5000)
VALIDATION_FIELDS = (5000, 5001)  # the seeds themselves
#: Names of θ's entries.
PARAMS = ("exponent", "log_gain", "log_gain_slope")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line arguments."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="the exported policy (.npz)")
    ap.add_argument(
        "--time", action="store_true", help="observe t/T: the gain may vary in time"
    )
    ap.add_argument("--generations", type=int, default=40)
    ap.add_argument("--pairs", type=int, default=6, help="antithetic pairs")
    ap.add_argument("--sigma", type=float, default=0.05, help="noise std on θ")
    ap.add_argument("--lr", type=float, default=0.05, help="Adam step size")
    ap.add_argument("--fields", type=int, default=4, help="training fields per gen")
    ap.add_argument("--swarms", type=int, default=1, help="swarms per field")
    ap.add_argument("--n-agents", type=int, default=3000)
    ap.add_argument("--max-steps", type=int, default=600)
    ap.add_argument(
        "--init",
        default="gaussian",
        choices=("gaussian", "uniform"),
        help="the training swarms' start",
    )
    ap.add_argument(
        "--late", type=float, default=0.1, help="late part of the episode (fraction)"
    )
    ap.add_argument(
        "--area-weight",
        type=float,
        default=0.1,
        help="weight of the mean distance over the episode (in floors)",
    )
    ap.add_argument(
        "--relative",
        action="store_true",
        help="score each field's late distance and area as ratios to the diffusion "
        "law's on the same field and swarms (every field counts alike)",
    )
    ap.add_argument("--output-scale", type=float, default=2.0, help="k of the output")
    ap.add_argument("--init-log-gain", type=float, default=-1.0)
    ap.add_argument("--eval-every", type=int, default=5)
    ap.add_argument("--eval-swarms", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    return ap.parse_args(argv)


def power_law_policy(
    theta: np.ndarray,
    observations: tuple[str, ...],
    low: np.ndarray,
    high: np.ndarray,
    k: float,
    **meta: Any,
) -> MLPPolicy:
    """The numpy policy of θ = (s, ℓ[, γ]): one affine layer, log_rel in, log out.

    log(D / d_max) = k(u_net − 1) with u_net = (s·u + γ·τ)/k + ℓ/k + 1, clipped to
    [−1, 1] by the policy (so D ≤ d_max).
    """
    s, ell = float(theta[0]), float(theta[1])
    w = [[s / k]]
    if "time" in observations:
        w.append([float(theta[2]) / k])
    return MLPPolicy(
        [np.array(w)],
        [np.array([ell / k + 1.0])],
        "identity",
        low,
        high,
        observations=observations,
        controls=("diffusion",),
        features="log_rel",
        output="log",
        output_scale=k,
        **meta,
    )


def late_and_mean(curve: np.ndarray, floor: float, late: float) -> tuple[float, float]:
    """Mean distance over the last ``late`` fraction of steps, and over all, in floors."""
    n = max(1, round(late * (len(curve) - 1)))
    return float(curve[-n:].mean()) / floor, float(curve.mean()) / floor


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run ES; export the validation-best centre as a numpy policy."""
    args = parse_args(argv)
    if TRAIN_FIELDS[1] > HELD_OUT_FIELD_SEED:
        raise SystemExit(f"field seeds ≥ {HELD_OUT_FIELD_SEED} are held out")
    rng = np.random.default_rng(args.seed)
    observations = ("field", "time") if args.time else ("field",)
    kw: dict[str, Any] = dict(
        n_agents=args.n_agents,
        max_steps=args.max_steps,
        controls=("diffusion",),
        observations=observations,
        init=args.init,
    )
    probe_env = CoverageVectorEnv(1, **{**kw, "field": random_field(seed=0)})
    low, high = probe_env.task.act_layout.low, probe_env.task.act_layout.high
    k = args.output_scale

    @functools.lru_cache(maxsize=64)
    def field_of(seed: int) -> Any:
        return random_field(seed=seed)

    def policy(theta: np.ndarray, **meta: Any) -> MLPPolicy:
        return power_law_policy(theta, observations, low, high, k, **meta)

    @functools.lru_cache(maxsize=64)
    def law_scale(seed: int, swarm_seed: int, swarms: int) -> tuple[float, float]:
        """The diffusion law's late and mean distance (floors) on these swarms."""
        law_kw = {**kw, "field": field_of(seed), "observations": ("field",)}
        law = DiffusionLaw.for_env(CoverageVectorEnv(1, **law_kw))
        curve, floor = window_curve(law, law_kw, swarms, swarm_seed, args.max_steps)
        return late_and_mean(curve, floor, args.late)

    def score(theta: np.ndarray, seeds: list[int], swarm_seed: int, swarms: int):
        """(fitness to maximise, mean late term) over the fields.

        The late term is the late distance in floors, or with ``--relative`` its
        ratio to the law's; the validation selects on it.
        """
        lates, terms = [], []
        pol = policy(theta)
        for fs in seeds:
            f = field_of(fs)
            acting = pol.with_f_min(float(f.min))
            curve, floor = window_curve(
                acting, {**kw, "field": f}, swarms, swarm_seed, args.max_steps
            )
            lt, mn = late_and_mean(curve, floor, args.late)
            ref = law_scale(fs, swarm_seed, swarms) if args.relative else (1.0, 1.0)
            lates.append(lt / ref[0])
            terms.append(lt / ref[0] + args.area_weight * mn / ref[1])
        return -float(np.mean(terms)), float(np.mean(lates))

    n = 3 if args.time else 2
    theta = np.zeros(n)
    theta[1] = args.init_log_gain
    m_adam, v_adam = np.zeros(n), np.zeros(n)
    val_seeds = list(VALIDATION_FIELDS)
    best: tuple[float, np.ndarray, int] | None = None
    rows: list[dict[str, Any]] = []
    seen: list[int] = []
    log_path = Path(args.out).with_suffix(".csv")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for gen in range(args.generations + 1):
        row: dict[str, Any] = {"generation": gen}
        row.update({p: float(v) for p, v in zip(PARAMS, theta)})
        if gen % args.eval_every == 0 or gen == args.generations:
            _, val = score(theta, val_seeds, 10_000 + args.seed, args.eval_swarms)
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
        seen += seeds
        swarm_seed = TRAIN_SEED + gen
        eps = rng.normal(size=(args.pairs, n))
        f_pos = np.array(
            [
                score(theta + args.sigma * e, seeds, swarm_seed, args.swarms)[0]
                for e in eps
            ]
        )
        f_neg = np.array(
            [
                score(theta - args.sigma * e, seeds, swarm_seed, args.swarms)[0]
                for e in eps
            ]
        )
        theta, (m_adam, v_adam) = es_step(
            theta, eps, f_pos, f_neg, (m_adam, v_adam), gen, args.sigma, args.lr
        )
        row["population_mean"] = float(np.mean(np.r_[f_pos, f_neg]))
        row["population_best"] = float(np.max(np.r_[f_pos, f_neg]))
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
        names = list(dict.fromkeys(key for r in rows for key in r))
        with open(log_path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=names)
            w.writeheader()
            w.writerows(rows)
    assert best is not None
    wall = time.perf_counter() - t0
    names = list(dict.fromkeys(key for r in rows for key in r))
    with open(log_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=names)
        w.writeheader()
        w.writerows(rows)
    val_best, theta_best, gen_best = best
    # The training-time actions on fixed probe observations, for the load test.
    probe_obs, _ = CoverageVectorEnv(
        1, **{**kw, "n_agents": 64, "field": random_field(seed=0)}
    ).reset(seed=12_345)
    probe_obs = probe_obs[0]
    if args.time:
        probe_obs[:, 1] = np.linspace(0.0, 1.0, len(probe_obs))
    probe_f_min = float(random_field(seed=0).min)
    steps_per_gen = (2 * args.pairs) * args.fields * args.swarms
    info = {
        "script": "baselines/train_es_fields.py",
        "command": "baselines/train_es_fields.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "args": vars(args),
        "algorithm": "OpenAI-ES (antithetic, centred ranks, Adam), team fitness",
        "fitness": f"minus (mean distance over the last {args.late} of the episode "
        f"+ {args.area_weight} x mean distance over the episode), "
        + ("each as a ratio to the diffusion law's" if args.relative else "in floors")
        + f", mean over {args.fields} training fields per generation",
        "law": {p: float(v) for p, v in zip(PARAMS, theta_best)},
        "agent_steps": int(
            args.generations * steps_per_gen * args.n_agents * args.max_steps
        ),
        "wall_s": round(wall, 1),
        "selection": "validation-best centre: mean distance over the last "
        f"{args.late} of the episode "
        + ("over the law's" if args.relative else "in floors")
        + f" on random:{val_seeds[0]}-"
        f"{val_seeds[-1]}, {args.eval_swarms} swarms (batch seed "
        f"{10_000 + args.seed}), every {args.eval_every} generations",
        "selected_generation": gen_best,
        "selected_validation_late": val_best,
        "fields": {
            "family": "random:SEED (swarm_envs.core.fields.random_field)",
            "n_fields": args.fields,
            "train_seeds": list(TRAIN_FIELDS),
            "validation_seeds": val_seeds,
            "held_out_from": HELD_OUT_FIELD_SEED,
            "fields_seen": len(seen),
            "distinct_fields_seen": len(set(seen)),
        },
    }
    env_kwargs = probe_env.task.config.to_dict()
    env_kwargs["field"] = "random"  # the family's preset name (as train_ppo.py does)
    pol = policy(theta_best, env_kwargs=env_kwargs, info=info)
    pol.name = Path(args.out).stem
    pol.info["probe"] = {
        "obs": probe_obs.tolist(),
        "actions": pol.with_f_min(probe_f_min)(probe_obs).tolist(),
        "f_min": probe_f_min,
    }
    pol.save(args.out)
    print(
        f"ES: {args.generations} generations in {wall:.0f} s, selected generation "
        f"{gen_best} (validation late term {val_best:.3f}) -> {args.out}"
    )
    return {"out": args.out, "wall_s": wall, "theta": theta_best.tolist()}


if __name__ == "__main__":
    main()
