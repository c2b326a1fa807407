"""Learning curves from ``runs/*/eval.csv``: distance to μ_F against agent-steps.

Each run's ``eval.csv`` (written by ``train_ppo.py``) holds the deterministic policy's
distance on fresh evaluation swarms at regular intervals, so runs with different
rewards (team vs difference) are comparable on one axis::

    .venv/bin/python baselines/plot_curves.py runs/diffusion_field_difference_s0 \
        runs/diffusion_field_distance_s0 --out docs/figures/learning_curves.png
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from swarm_envs.render.plots import require_matplotlib


def main(argv: list[str] | None = None) -> None:
    """Plot the runs given on the command line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("runs/learning_curves.png"))
    ap.add_argument(
        "--law",
        type=float,
        default=None,
        help="the diffusion law's distance, drawn as a line",
    )
    args = ap.parse_args(argv)
    plt = require_matplotlib()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    floor = None
    for run in args.runs:
        rows = list(csv.DictReader(open(run / "eval.csv")))
        info = json.loads((run / "train_info.json").read_text())
        reward = {"distance": "shared team", "difference": "difference"}.get(
            info["reward"], info["reward"]
        )
        label = f"{info['setting']}, {reward} reward"
        steps = [int(r["agent_steps"]) / 1e6 for r in rows]
        axes[0].plot(
            steps,
            [float(r["late_distance"]) for r in rows],
            marker="o",
            ms=3,
            label=label,
        )
        axes[1].plot(
            steps, [float(r["auc"]) for r in rows], marker="o", ms=3, label=label
        )
        sel = info.get("selected_eval")
        if sel and info.get("reward") == "difference":  # the shipped checkpoint
            axes[0].plot(sel["agent_steps"] / 1e6, sel["late_distance"], "k*", ms=10)
        floor = float(rows[0]["floor"])
    if floor is not None:
        axes[0].axhline(floor, color="k", ls="--", lw=1, label="sampling floor")
        axes[0].plot([], [], "k*", ms=10, label="shipped checkpoint")
    if args.law is not None:
        axes[0].axhline(
            args.law, color="tab:gray", ls=":", lw=1.5, label="diffusion law"
        )
    axes[0].set(
        xlabel="training agent-steps (millions)",
        ylabel="TV to μ_F, last 20 % of episode",
        yscale="log",
        title="accuracy of the deterministic policy",
    )
    axes[1].set(
        xlabel="training agent-steps (millions)",
        ylabel="area under the TV curve",
        title="speed + accuracy",
    )
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
