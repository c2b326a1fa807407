"""Fast (spectral) vs paper-faithful (adjoint) field estimation on the fine 1-D case.

The paper's setting: F = c(sin πx + 0.01) on (0, 1), O = (0.7, 1) in cells of 1/100,
N = 10⁴ agents (``--n``), phase 1 from the paper's Gaussian under D = 1/sqrt(F) for T1 = 0.5
(Euler–Maruyama, dt = 1e-4), then d = 0.1 for one time unit, 101 snapshots, a
50-cell reconstruction grid. For each seed both estimators get the same counts.

Rows: the fast estimator's default (H² prior, λ by the evidence with the agents'
count noise, u ≥ 0 and ∫u = 1, with per-cell error bars), the same without N (white
-noise evidence, no count-noise error bars), the old default (L² prior, L-curve) and
the adjoint solver on that problem (equal error); the fast solver on the paper's
problem (λ = 0.1, u ≥ 0 only) and the paper's method itself (adjoint, projected
gradient onto u ≥ 0, λ = 0.1), both in the adjoint's default reading ("sum") of the
paper's objective.

Times are per estimate (the setup — heat matrices, QR/SVD for the fast one; the
implicit-Euler matrices and the power iteration for the adjoint — is reported apart;
it is paid once per setting). BLAS runs single-threaded for stable timings.

Then the λ rules of the fast estimator (GCV, discrepancy, L-curve, the paper's 0.1
and the per-trial best λ on a grid, an oracle) on the same data for N = 100 … 10⁴.

    .venv/bin/python benchmarks/bench_estimation.py [--seeds 5] [--n 10000] [--skip-rules]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from swarm_envs.core import CellGrid, as_field  # noqa: E402
from swarm_envs.estimation import (  # noqa: E402
    AdjointEstimator,
    SpectralEstimator,
    estimation_error,
    simulate_counts,
)


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def speed(seeds: int, n: int = 10000) -> None:
    f = as_field("sin", dim=1)
    grid = CellGrid(f.domain, 50)
    rec, sim_s = timed(simulate_counts, f, n, cell_width=0.01, n_trials=seeds, rng=2016)
    print(f"simulated {seeds} trials of N = {n} in {sim_s:.1f} s\n")
    best, fast_setup = timed(SpectralEstimator, grid, rec.cells, rec.taus, 0.1)
    fast = SpectralEstimator(grid, rec.cells, rec.taus, 0.1, prior="l2", lam="lcurve")
    free = SpectralEstimator(
        grid,
        rec.cells,
        rec.taus,
        0.1,
        constraint="nonnegative",
        prior="l2",
        scaling="sum",
    )
    paper, paper_setup = timed(
        AdjointEstimator, grid, rec.cells, rec.taus, 0.1, lam=0.1
    )
    names = (
        "fast: old default (L² prior, L-curve λ, u ≥ 0, ∫u = 1)",
        "adjoint (FISTA): the same problem (same λ, simplex projection)",
        "fast: the paper's problem (λ = 0.1, 'sum' reading, u ≥ 0)",
        "adjoint: the paper's method (λ = 0.1, 'sum' reading, u ≥ 0)",
        "fast: default (H² prior, evidence λ with N, error bars)",
        "fast: default without N (white-noise evidence and error bars)",
    )
    rows: dict[str, list[tuple[float, float, int]]] = {k: [] for k in names}
    lams = []

    def add(name: str, res, seconds: float) -> None:
        its = res.info.get("iterations", 1)
        rows[name].append(
            (estimation_error(res.probabilities, f, grid, True), seconds, its)
        )

    for i in range(seeds):
        y = rec.trial(i).fractions
        r, s = timed(fast.fit, y, n)
        add(names[0], r, s)
        lams.append(r.lam)
        same = AdjointEstimator(
            grid,
            rec.cells,
            rec.taus,
            0.1,
            lam=r.lam,
            projection="simplex",
            scaling="integral",
            solver="fista",
            max_iter=20000,
        )
        add(names[1], *timed(same.fit, y))
        add(names[2], *timed(free.fit, y, n, lam=0.1))
        add(names[3], *timed(paper.fit, y))
        add(names[4], *timed(best.fit, y, n))
        add(names[5], *timed(best.fit, y))
    t_of = {k: np.mean([v[1] for v in vals]) for k, vals in rows.items()}
    print(
        f"Fine 1-D case (sin, N = {n}, cells 1/100, {seeds} seeds). Setup once per "
        f"setting: fast {1e3 * fast_setup:.0f} ms, adjoint {1e3 * paper_setup:.0f} ms."
    )
    print(f"L-curve λ per seed: {', '.join(f'{v:.1e}' for v in lams)}\n")
    print("| estimator | relative L² error | time per estimate | iterations |")
    print("|---|---|---|---|")
    for name, vals in rows.items():
        e = np.array([v[0] for v in vals])
        it = np.array([v[2] for v in vals])
        print(
            f"| {name} | {e.mean():.3f} ± {e.std(ddof=1):.3f} | "
            f"{1e3 * t_of[name]:.1f} ms | {it.mean():.0f} |"
        )
    print(
        f"\nSpeed-ups per estimate: same problem {t_of[names[1]] / t_of[names[0]]:.0f}×, "
        f"the paper's problem {t_of[names[3]] / t_of[names[2]]:.0f}×, the paper's method "
        f"against the fast default {t_of[names[3]] / t_of[names[4]]:.0f}× (with N and "
        f"error bars) and {t_of[names[3]] / t_of[names[5]]:.0f}× (without)."
    )
    total_fast = fast_setup + t_of[names[4]]
    total_paper = paper_setup + t_of[names[3]]
    print(
        f"One estimate including the one-off setup: fast {1e3 * total_fast:.0f} ms, "
        f"the paper's method {1e3 * total_paper:.0f} ms ({total_paper / total_fast:.0f}×)."
    )


def rules(seeds: int) -> None:
    f = as_field("sin", dim=1)
    grid = CellGrid(f.domain, 50)
    lam_grid = np.logspace(-7, 0, 29)
    print(
        "\nλ rules of the fast estimator (sin, cells 1/100; relative L² error, mean ± sd)"
    )
    print(
        "\n| N | GCV | discrepancy | L-curve (default) | λ = 0.1 | best λ per trial (oracle) |"
    )
    print("|---|---|---|---|---|---|")
    for n in (100, 1000, 10000):
        rec = simulate_counts(f, n, cell_width=0.01, n_trials=seeds, rng=7)
        est = SpectralEstimator(grid, rec.cells, rec.taus, 0.1)
        cols: dict[str, list[float]] = {
            k: [] for k in ("gcv", "discrepancy", "lcurve", 0.1)
        }
        best = []
        for i in range(seeds):
            y = rec.trial(i).fractions
            for rule in cols:
                p = est.fit(y, n, lam=rule).probabilities
                cols[rule].append(estimation_error(p, f, grid, True))
            best.append(
                min(
                    estimation_error(est.fit(y, n, lam=v).probabilities, f, grid, True)
                    for v in lam_grid
                )
            )
        cells = [
            f"{np.mean(v):.3f} ± {np.std(v, ddof=1):.3f}"
            for v in (*cols.values(), best)
        ]
        print(f"| {n} | " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--n", type=int, default=10000, help="N of the speed table")
    parser.add_argument("--skip-rules", action="store_true")
    args = parser.parse_args()
    speed(args.seeds, args.n)
    if args.skip_rules:
        return
    rules(args.seeds)


if __name__ == "__main__":
    main()
