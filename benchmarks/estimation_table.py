"""Reproduce the paper's field-estimation experiment (Section V, Figs. 3 and 4).

F = c(sin πx + 0.01) and F = c(x² + 0.01) on Ω = (0, 1), observed on O = (0.7, 1)
in coarse (1/10) and fine (1/100) cells, N ∈ {100, 1000, 10 000} agents, several
seeds. Settings (the FieldEstimation env's defaults):

* phase 1: D = c/sqrt(F), c = 1 (= sqrt(mean F)), from the paper's Gaussian at the
  centre (std 0.1), Euler–Maruyama with dt = 1e-4 up to T1 = 0.5;
* phase 2: constant diffusivity d = 0.1 up to T2 = 1.5, 101 snapshots (every 0.01);
* reconstruction on 50 cells; error = relative L² distance of the estimated density
  to μ_F (both piecewise constant on the 50 cells).

For each N and seed one swarm is simulated and observed in fine cells; the coarse
observer sees the same agents (counts summed over ten fine cells), so coarse and
fine are compared on identical experiments.

Estimators: the fast one (spectral, H² prior, λ by the evidence with the agents'
count noise, u ≥ 0 and ∫u = 1), the paper-faithful one (adjoint + projected gradient
onto u ≥ 0, λ = 0.1) in the integral reading of the paper's objective (its "sum"
reading, the adjoint's default, takes ~20 s per fine-cell fit), and the exact
minimiser of the paper's problem in the "sum" reading (λ = 0.1, u ≥ 0 only: what
``AdjointEstimator()`` converges to, see docs/estimation.md). "all-Ω
histogram" is what an observer of the whole domain would get at T1 (the swarm's
histogram on the 50 cells); "uniform" is the flat guess.

Then the T1 study (the paper's remark that too small T1 spoils the estimate): N =
10 000, fine cells, T1 from 0.005 to 0.5, and T1 → ∞ (i.i.d. samples of μ_F).

Writes the tables to stdout and docs/estimation_table.md, and the figures
docs/figures/estimation_sin.png, estimation_quadratic.png, estimation_t1.png.

    .venv/bin/python benchmarks/estimation_table.py [--seeds 10] [--quick]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from swarm_envs.core import CellGrid, as_field  # noqa: E402
from swarm_envs.estimation import (  # noqa: E402
    AdjointEstimator,
    SpectralEstimator,
    estimation_error,
    simulate_counts,
)

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = dict(t1=0.5, t2=1.5, diffusivity=0.1, dt=1e-4, n_snapshots=100)
FIELDS = ("sin", "quadratic")
WIDTHS = (0.1, 0.01)


def ms(values) -> str:
    v = np.asarray(values, dtype=float)
    sd = v.std(ddof=1) if v.size > 1 else 0.0
    return f"{v.mean():.3f} ± {sd:.3f}"


def reproduce(seeds: int, ns: tuple[int, ...]) -> tuple[list[str], dict]:
    lines = [
        "| F | cells | N | fast (H² prior, evidence λ) | time | adjoint, λ = 0.1, "
        "integral reading | time | iterations | λ = 0.1, 'sum' reading (exact "
        "minimiser) | time | all-Ω histogram at T1 | uniform |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    curves: dict = {}
    for name in FIELDS:
        f = as_field(name, dim=1)
        grid = CellGrid(f.domain, 50)
        uniform = estimation_error(np.full(50, 0.02), f, grid, True)
        for n in ns:
            t0 = time.perf_counter()
            fine, x1 = simulate_counts(
                f,
                n,
                cell_width=0.01,
                n_trials=seeds,
                rng=1000 + n,
                return_swarm=True,
                **SETTINGS,
            )
            sim = time.perf_counter() - t0
            hist = [
                estimation_error(grid.fractions(x1[i][None])[0], f, grid, True)
                for i in range(seeds)
            ]
            for width in WIDTHS:
                rec = fine if width == 0.01 else fine.coarsen(width)
                fast = SpectralEstimator(grid, rec.cells, rec.taus, rec.diffusivity)
                free = SpectralEstimator(
                    grid,
                    rec.cells,
                    rec.taus,
                    rec.diffusivity,
                    lam=0.1,
                    constraint="nonnegative",
                    prior="l2",
                    scaling="sum",
                )
                paper = AdjointEstimator(
                    grid,
                    rec.cells,
                    rec.taus,
                    rec.diffusivity,
                    lam=0.1,
                    scaling="integral",
                )
                e_fast, t_fast, e_free, t_free, e_adj, t_adj, it_adj = (
                    [] for _ in range(7)
                )
                for i in range(seeds):
                    y = rec.trial(i).fractions
                    t0 = time.perf_counter()
                    r = fast.fit(y, n)
                    t_fast.append(time.perf_counter() - t0)
                    e_fast.append(estimation_error(r.probabilities, f, grid, True))
                    t0 = time.perf_counter()
                    rf = free.fit(y, n)
                    t_free.append(time.perf_counter() - t0)
                    e_free.append(estimation_error(rf.probabilities, f, grid, True))
                    t0 = time.perf_counter()
                    ra = paper.fit(y)
                    t_adj.append(time.perf_counter() - t0)
                    e_adj.append(estimation_error(ra.probabilities, f, grid, True))
                    it_adj.append(ra.info["iterations"])
                    if i == 0:
                        curves[name, width, n] = (r.density, ra.density)
                lines.append(
                    f"| {name} | 1/{round(1 / width)} | {n} | {ms(e_fast)} | "
                    f"{1e3 * np.mean(t_fast):.1f} ms | {ms(e_adj)} | "
                    f"{1e3 * np.mean(t_adj):.0f} ms | {np.mean(it_adj):.0f} | {ms(e_free)} | "
                    f"{1e3 * np.mean(t_free):.1f} ms | {ms(hist)} | {uniform:.3f} |"
                )
                print(lines[-1], flush=True)
            print(
                f"  (simulated {seeds} × N = {n} for {name} in {sim:.1f} s)", flush=True
            )
    return lines, curves


def t1_study(seeds: int, n: int) -> tuple[list[str], dict]:
    t1s = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)
    lines = [
        "| F | T1 | fast (H² prior, evidence λ) | histogram of the swarm at T1 |",
        "|---|---|---|---|",
    ]
    out: dict = {}
    for name in FIELDS:
        f = as_field(name, dim=1)
        grid = CellGrid(f.domain, 50)
        for t1 in (*t1s, np.inf):
            kw = dict(
                SETTINGS,
                t1=t1 if np.isfinite(t1) else 0.5,
                t2=(t1 if np.isfinite(t1) else 0.5) + 1.0,
            )
            init = "gaussian" if np.isfinite(t1) else "stationary"
            rec, x1 = simulate_counts(
                f,
                n,
                cell_width=0.01,
                n_trials=seeds,
                rng=77,
                init=init,
                return_swarm=True,
                **kw,
            )
            est = SpectralEstimator(grid, rec.cells, rec.taus, rec.diffusivity)
            errs = [
                estimation_error(
                    est.fit(rec.trial(i).fractions, n).probabilities, f, grid, True
                )
                for i in range(seeds)
            ]
            hist = [
                estimation_error(grid.fractions(x1[i][None])[0], f, grid, True)
                for i in range(seeds)
            ]
            out[name, t1] = (np.mean(errs), np.std(errs, ddof=1), np.mean(hist))
            label = f"{t1:g}" if np.isfinite(t1) else "∞ (i.i.d. μ_F)"
            lines.append(f"| {name} | {label} | {ms(errs)} | {ms(hist)} |")
            print(lines[-1], flush=True)
    return lines, out


def plot_fields(curves: dict, ns: tuple[int, ...], fig_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    colors = {100: "tab:orange", 1000: "tab:green", 10000: "tab:blue"}
    for name in FIELDS:
        f = as_field(name, dim=1)
        grid = CellGrid(f.domain, 50)
        x = np.linspace(0, 1, 400)
        fig, axes = plt.subplots(2, 2, figsize=(7.0, 4.6), sharex=True, sharey=True)
        for col, width in enumerate(WIDTHS):
            for row, method in enumerate(
                ("fast (H² prior, evidence λ)", "adjoint (λ = 0.1, integral)")
            ):
                ax = axes[row, col]
                ax.plot(x, f.density(x[:, None]), "k", lw=2, label="μ_F")
                ax.axvspan(0.7, 1.0, color="0.9")
                for n in ns:
                    dens = curves[name, width, n][row]
                    ax.stairs(
                        dens,
                        grid.edges(0),
                        color=colors.get(n),
                        lw=1.2,
                        label=f"N = {n}",
                    )
                ax.set_title(f"{method}, cells 1/{round(1 / width)}", fontsize=9)
                ax.set_xlim(0, 1)
        axes[0, 0].legend(fontsize=7, loc="upper left")
        for ax in axes[1]:
            ax.set_xlabel("x (O = (0.7, 1) shaded)")
        for ax in axes[:, 0]:
            ax.set_ylabel("density")
        label = "c(sin πx + 0.01)" if name == "sin" else "c(x² + 0.01)"
        fig.suptitle(
            f"F = {label}: estimates of μ_F from counts in O (seed 0)", fontsize=10
        )
        fig.tight_layout()
        path = fig_dir / f"estimation_{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_t1(study: dict, fig_dir: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for name, color in zip(FIELDS, ("tab:blue", "tab:red")):
        t1s = sorted(t for (nm, t) in study if nm == name and np.isfinite(t))
        m = np.array([study[name, t][0] for t in t1s])
        s = np.array([study[name, t][1] for t in t1s])
        h = np.array([study[name, t][2] for t in t1s])
        ax.errorbar(
            t1s,
            m,
            s,
            color=color,
            marker="o",
            ms=4,
            capsize=2,
            label=f"{name}: estimate",
        )
        ax.plot(t1s, h, color=color, ls=":", marker=".", label=f"{name}: swarm at T1")
        ax.axhline(study[name, np.inf][0], color=color, ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("T1 (end of the convergence phase)")
    ax.set_ylabel("relative L² error")
    ax.set_title("Too small T1 spoils the estimate (N = 10⁴, cells 1/100)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = fig_dir / "estimation_t1.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ============================================================ issue 17 parts
def claims(seeds: int) -> list[str]:
    """The paper's three claims under each reading of its objective (λ = 0.1)."""
    from swarm_envs.estimation import SCALINGS

    ns = (100, 1000, 10000)
    lines = [
        "| F | reading | N = 100 coarse / fine | N = 1000 | N = 10⁴ | uniform | "
        "fine beats coarse | error falls with N | 100 agents usable |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in FIELDS:
        f = as_field(name, dim=1)
        grid = CellGrid(f.domain, 50)
        uni = estimation_error(np.full(50, 0.02), f, grid, True)
        err: dict = {}
        for n in ns:
            fine = simulate_counts(
                f, n, cell_width=0.01, n_trials=seeds, rng=1000 + n, **SETTINGS
            )
            for width in WIDTHS:
                rec = fine if width == 0.01 else fine.coarsen(width)
                for sc in SCALINGS:
                    est = SpectralEstimator(
                        grid,
                        rec.cells,
                        rec.taus,
                        rec.diffusivity,
                        lam=0.1,
                        constraint="nonnegative",
                        prior="l2",
                        scaling=sc,
                        n_agents=n,
                    )
                    err[sc, n, width] = np.mean(
                        [
                            estimation_error(
                                est.fit(rec.trial(i).fractions, n).probabilities,
                                f,
                                grid,
                                True,
                            )
                            for i in range(seeds)
                        ]
                    )
        for sc in SCALINGS:
            fine_wins = sum(err[sc, n, 0.01] < err[sc, n, 0.1] for n in ns)
            falls = sum(
                err[sc, 100, w] > err[sc, 1000, w] > err[sc, 10000, w] for w in WIDTHS
            )
            usable = sum(err[sc, 100, w] < 0.75 * uni for w in WIDTHS)
            cols = [f"{err[sc, n, 0.1]:.2f} / {err[sc, n, 0.01]:.2f}" for n in ns]
            lines.append(
                f"| {name} | {sc} | " + " | ".join(cols) + f" | {uni:.2f} | "
                f"{fine_wins}/3 N | {falls}/2 widths | {usable}/2 widths |"
            )
            print(lines[-1], flush=True)
    return lines


def priors(seeds: int) -> list[str]:
    """Priors × λ rules, error and 90 % band coverage, at the paper's settings."""
    ns = (100, 1000, 10000)
    combos = (("l2", "lcurve"), ("h1", "evidence"), ("h2", "gcv"), ("h2", "evidence"))
    lines = [
        "| F | cells | N | "
        + " | ".join(f"{p}, {r}" for p, r in combos)
        + " | coverage of the 90 % band (h2, evidence) | time per estimate "
        "(with std) | all-Ω histogram at T1 |",
        "|---|---|---|" + "---|" * (len(combos) + 3),
    ]
    for name in FIELDS:
        f = as_field(name, dim=1)
        grid = CellGrid(f.domain, 50)
        p_true = f.cell_masses(grid)
        for n in ns:
            fine, x1 = simulate_counts(
                f,
                n,
                cell_width=0.01,
                n_trials=seeds,
                rng=3000 + n,
                return_swarm=True,
                **SETTINGS,
            )
            hist = [
                estimation_error(grid.fractions(x1[i][None])[0], f, grid, True)
                for i in range(seeds)
            ]
            for width in WIDTHS:
                rec = fine if width == 0.01 else fine.coarsen(width)
                cols, inside, secs = [], [], []
                for prior, rule in combos:
                    est = SpectralEstimator(
                        grid,
                        rec.cells,
                        rec.taus,
                        rec.diffusivity,
                        prior=prior,
                        lam=rule,
                    )
                    e = []
                    for i in range(seeds):
                        t0 = time.perf_counter()
                        r = est.fit(rec.trial(i).fractions, n)
                        dt = time.perf_counter() - t0
                        e.append(estimation_error(r.probabilities, f, grid, True))
                        if (prior, rule) == ("h2", "evidence"):
                            secs.append(dt)
                            inside.append(
                                np.abs(r.probabilities - p_true) <= 1.645 * r.std
                            )
                    cols.append(ms(e))
                lines.append(
                    f"| {name} | 1/{round(1 / width)} | {n} | "
                    + " | ".join(cols)
                    + f" | {np.mean(inside):.2f} | {1e3 * np.mean(secs):.0f} ms | "
                    f"{ms(hist)} |"
                )
                print(lines[-1], flush=True)
    return lines


def identification(seeds: int, n: int) -> list[str]:
    """Without T1 (law throughout, observe [0, T]) vs two-phase (T1 = T/2, observe
    (T/2, T]) at equal total time T, and vs two-phase observing as long (T1 = 0.5)."""
    from swarm_envs.estimation import IdentificationEstimator, simulate_law_counts

    lines = [
        "| F | T | without T1: observe [0, T] | two-phase: T1 = T/2, observe (T/2, T] "
        "| two-phase: T1 = 0.5, observe (0.5, 0.5 + T] |",
        "|---|---|---|---|---|",
    ]
    for name in FIELDS:
        f = as_field(name, dim=1)
        grid = CellGrid(f.domain, 50)
        for t_end in (0.5, 1.0):
            k = round(100 * t_end)
            rec = simulate_law_counts(
                f, n, t_end=t_end, dt=1e-4, n_snapshots=k, n_trials=seeds, rng=5
            )
            est = IdentificationEstimator(grid, rec.cells, rec.times)
            e_id = [
                estimation_error(
                    est.fit(rec.trial(i).fractions).probabilities, f, grid, True
                )
                for i in range(seeds)
            ]
            cols = []
            for t1 in (t_end / 2, 0.5):
                kw = dict(
                    SETTINGS, t1=t1, t2=t1 + (t_end - t_end / 2 if t1 != 0.5 else t_end)
                )
                kw["n_snapshots"] = max(1, round(100 * (kw["t2"] - t1)))
                two = simulate_counts(
                    f, n, cell_width=0.01, n_trials=seeds, rng=6, **kw
                )
                sp = SpectralEstimator(grid, two.cells, two.taus, two.diffusivity)
                cols.append(
                    ms(
                        [
                            estimation_error(
                                sp.fit(two.trial(i).fractions, n).probabilities,
                                f,
                                grid,
                                True,
                            )
                            for i in range(seeds)
                        ]
                    )
                )
            lines.append(f"| {name} | {t_end:g} | {ms(e_id)} | {cols[0]} | {cols[1]} |")
            print(lines[-1], flush=True)
    return lines


def two_d(seeds: int) -> list[str]:
    """2-D: error vs N, the sin field on the unit square, O the corner (0.7, 1)²."""
    from swarm_envs.core import Box

    f = as_field("sin", dim=2)
    grid = CellGrid(f.domain, 16)
    p_true = f.cell_masses(grid)
    uni = estimation_error(np.full(grid.n_cells, 1 / grid.n_cells), f, grid, True)
    lines = [
        "| N | l2, L-curve | h2, evidence | coverage (h2) | all-Ω histogram at T1 | "
        "uniform |",
        "|---|---|---|---|---|---|",
    ]
    for n in (1000, 10000, 100000):
        rec, x1 = simulate_counts(
            f,
            n,
            observed=Box([0.7, 0.7], [1.0, 1.0]),
            cell_width=0.05,
            n_trials=seeds,
            rng=9,
            init="stationary",
            return_swarm=True,
            **dict(SETTINGS, dt=1e-3),
        )
        old = SpectralEstimator(
            grid, rec.cells, rec.taus, 0.1, prior="l2", lam="lcurve"
        )
        new = SpectralEstimator(grid, rec.cells, rec.taus, 0.1)
        e_old, e_new, inside = [], [], []
        for i in range(seeds):
            y = rec.trial(i).fractions
            e_old.append(estimation_error(old.fit(y, n).probabilities, f, grid, True))
            r = new.fit(y, n)
            e_new.append(estimation_error(r.probabilities, f, grid, True))
            inside.append(np.abs(r.probabilities - p_true) <= 1.645 * r.std)
        hist = [
            estimation_error(grid.fractions(x1[i][None])[0], f, grid, True)
            for i in range(seeds)
        ]
        lines.append(
            f"| {n} | {ms(e_old)} | {ms(e_new)} | {np.mean(inside):.2f} | "
            f"{ms(hist)} | {uni:.2f} |"
        )
        print(lines[-1], flush=True)
    return lines


def run_parts(parts: list[str], seeds: int, out: Path) -> None:
    """Run the issue-17 sections and print them (docs/estimation.md quotes them)."""
    t0 = time.perf_counter()
    md = ["# Field estimation: scalings, priors, error bars, no T1, 2-D", ""]
    if "claims" in parts:
        md += [
            "## The paper's claims under each reading of its objective "
            f"(exact minimiser, λ = 0.1, {seeds} seeds)",
            "",
            *claims(seeds),
            "",
        ]
    if "priors" in parts:
        md += [
            f"## Priors and λ rules (relative L², {seeds} seeds)",
            "",
            *priors(seeds),
            "",
        ]
    if "identification" in parts:
        md += [
            f"## Without T1 vs two-phase (N = 10⁴, cells 1/100, {seeds} seeds)",
            "",
            *identification(seeds, 10000),
            "",
        ]
    if "2d" in parts:
        md += [
            f"## 2-D: error against N (sin, 16² cells, {seeds} seeds)",
            "",
            *two_d(seeds),
            "",
        ]
    cmd = " ".join(["--part", *parts, "--seeds", str(seeds)])
    md.append(
        f"Produced by `python benchmarks/estimation_table.py {cmd}` in "
        f"{time.perf_counter() - t0:.0f} s (a loaded 2-core machine)."
    )
    print("\n".join(md))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--quick", action="store_true", help="3 seeds, N ≤ 1000")
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    parser.add_argument(
        "--part",
        nargs="+",
        choices=("claims", "priors", "identification", "2d"),
        help="run only these issue-17 sections and print them (see docs/estimation.md)",
    )
    args = parser.parse_args()
    if args.part:
        run_parts(args.part, args.seeds, args.out)
        return
    seeds = 3 if args.quick else args.seeds
    ns = (100, 1000) if args.quick else (100, 1000, 10000)
    fig_dir = args.out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    table, curves = reproduce(seeds, ns)
    t1_lines, study = t1_study(min(seeds, 5), ns[-1])
    figs = [*plot_fields(curves, ns, fig_dir), plot_t1(study, fig_dir)]
    wall = time.perf_counter() - t0
    settings = (
        f"T1 = {SETTINGS['t1']}, T2 = {SETTINGS['t2']}, d = {SETTINGS['diffusivity']}, "
        f"dt = {SETTINGS['dt']} (phase 1), {SETTINGS['n_snapshots'] + 1} snapshots, "
        f"50 reconstruction cells, c = 1, Gaussian start (std 0.1); {seeds} seeds"
    )
    md = [
        "# Field estimation: reproduction of the paper's Section V",
        "",
        f"Relative L² error of the estimated μ_F (mean ± sd over seeds). {settings}.",
        "Times are per estimate on one core (the one-off setup excluded).",
        "",
        *table,
        "",
        f"## Dependence on T1 (N = {ns[-1]}, cells 1/100, {min(seeds, 5)} seeds)",
        "",
        *t1_lines,
        "",
        f"Produced by `python benchmarks/estimation_table.py` in {wall:.0f} s (a "
        "loaded 2-core machine), with the figures docs/figures/estimation_sin.png, "
        "estimation_quadratic.png (one seed's estimates per N, field and partition) "
        "and estimation_t1.png (the T1 table).",
        "",
        "## Further studies (docs/estimation.md)",
        "",
        "* the paper's three claims under each reading of its objective: "
        "`python benchmarks/estimation_table.py --part claims --seeds 6`;",
        "* priors × λ rules, coverage of the 90 % band and time per estimate: "
        "`python benchmarks/estimation_table.py --part priors --seeds 6`;",
        "* estimation without T1 against the two-phase method: "
        "`python benchmarks/estimation_table.py --part identification --seeds 3`;",
        "* 2-D error against N: "
        "`python benchmarks/estimation_table.py --part 2d --seeds 4`;",
        "* speed against the adjoint (N = 10⁴, fine cells): "
        "`python benchmarks/bench_estimation.py --seeds 3 --skip-rules`.",
        "",
    ]
    text = "\n".join(md)
    print("\n" + text)
    (args.out / "estimation_table.md").write_text(text, encoding="utf-8")
    for p in figs:
        print(
            f"wrote {p.relative_to(ROOT) if p.is_relative_to(ROOT) else p} "
            f"({p.stat().st_size / 1024:.0f} kB)"
        )


if __name__ == "__main__":
    main()
