"""Evaluate any policy on any coverage settings over many seeds; metrics over time.

A policy is an analytic law (``"diffusion law"``, ``"advection–diffusion law"``,
``"reaction law"``), a shipped learned policy (``learned:<name>``), an exported ``.npz``,
``"constant diffusion"`` or ``"random actions"``. Each runs on ``--seeds`` swarms of
the coverage VectorEnv; the script prints final distance, time to 1.2× floor and AUC per
policy, and writes the distance curves (every step, mean and sd over swarms) to CSV::

    .venv/bin/python baselines/evaluate.py --policies "diffusion law" learned:diffusion_field \
        --seeds 16 --n-agents 3000 --out runs/eval
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from swarm_envs.benchmark import default_policies, run_benchmark
from swarm_envs.cli import add_env_options, env_kwargs_from_args


def main(argv: list[str] | None = None) -> None:
    """Parse arguments, run, write ``<out>/curves_sd.csv`` and the benchmark files."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--policies", nargs="+", default=None, help=f"default: {default_policies()}"
    )
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/eval")
    add_env_options(ap)
    args = ap.parse_args(argv)
    kw = env_kwargs_from_args(args)
    results = run_benchmark(
        args.policies, seeds=args.seeds, seed=args.seed, env_kwargs=kw, out=args.out
    )
    out = Path(args.out)
    steps = len(results[0].curve)
    with open(out / "curves_sd.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["step", *(f"{r.policy} {s}" for r in results for s in ("mean", "sd"))]
        )
        for i in range(steps):
            w.writerow(
                [i, *(f"{v:.6g}" for r in results for v in (r.curve[i], r.curve_sd[i]))]
            )
    print(
        f"\nwrote {out}/benchmark.csv, curves.csv, curves_sd.csv ({steps} steps, {args.seeds} swarms)"
    )
    best = min(results, key=lambda r: r.final_mean)
    print(
        f"lowest final distance: {best.policy} ({best.final_mean:.4f}, {best.final_mean / best.floor:.2f}× floor)"
    )


if __name__ == "__main__":
    main()
