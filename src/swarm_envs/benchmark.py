"""The benchmark: analytic laws, shipped learned policies and baselines on one task.

Every policy runs on the coverage VectorEnv (B swarms = B seeds in one batch) with the
same field, swarm size, step and actuation bounds; each uses the observation/action
layout it needs. For each policy it reports the final distance to μ_F (mean ± sd over
swarms), the time to first reach 1.2× the sampling floor, and the area under the
distance curve; for the analytic laws also the mean-field spectral gap and the
stationary distance of the mean field (the reaction law's bias), under the same bounds.

Run ``swarm-envs benchmark --help`` for the options.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core import as_field
from swarm_envs.policies import (
    AdvectionDiffusionLaw,
    DiffusionLaw,
    MLPPolicy,
    ReactionLaw,
    available_policies,
    load_policy,
)

__all__ = ["BenchmarkResult", "default_policies", "run_benchmark"]

ANALYTIC = {
    "diffusion law": (DiffusionLaw, ("diffusion",), ("field",)),
    "advection–diffusion law": (
        AdvectionDiffusionLaw,
        ("diffusion", "drift"),
        ("field", "gradient"),
    ),
    "reaction law": (ReactionLaw, ("diffusion", "switching"), ("field",)),
}


@dataclass
class BenchmarkResult:
    """One policy's row of the benchmark table."""

    policy: str
    final_mean: float
    final_sd: float
    floor: float
    time_to_floor: float
    reached: int
    swarms: int
    auc_mean: float
    auc_sd: float
    spectral_gap: float = float("nan")
    stationary_distance: float = float("nan")
    wall_s: float = 0.0
    curve: NDArray = field(default_factory=lambda: np.zeros(0), repr=False)
    curve_sd: NDArray = field(default_factory=lambda: np.zeros(0), repr=False)
    final_positions: NDArray = field(
        default_factory=lambda: np.zeros((0, 2)), repr=False
    )

    def row(self) -> dict[str, Any]:
        """The CSV row (no arrays)."""
        d = asdict(self)
        for k in ("curve", "curve_sd", "final_positions"):
            d.pop(k)
        return d


def default_policies() -> list[str]:
    """Analytic laws, every shipped learned policy, constant diffusion, random."""
    return [
        *ANALYTIC,
        *(f"learned:{n}" for n in available_policies()),
        "constant diffusion",
        "random actions",
    ]


def _make_policy(
    name: str, env_kwargs: dict[str, Any], seed: int
) -> tuple[Callable[[NDArray], NDArray], dict[str, Any]]:
    """The policy callable (n, k) -> (n, m) and the env keywords it needs."""
    from swarm_envs.envs.coverage import CoverageVectorEnv

    kw = dict(env_kwargs)
    if name in ANALYTIC:
        cls, controls, observations = ANALYTIC[name]
        kw.update(controls=controls, observations=observations)
        probe = CoverageVectorEnv(1, **kw)
        return cls.for_env(probe), kw
    if name.startswith("learned:") or name.endswith(".npz"):
        pol = (
            load_policy(name.split(":", 1)[1])
            if name.startswith("learned:")
            else MLPPolicy.load(name)
        )
        kw.update(controls=pol.controls, observations=pol.observations)
        return pol, kw
    if name == "constant diffusion":
        kw.update(controls=("diffusion",), observations=("field",))
        d_max = kw.get("d_max", 1.0)
        return (lambda obs: np.full((len(obs), 1), d_max, dtype=np.float32)), kw
    if name == "random actions":
        kw.update(controls=("diffusion", "drift", "switching"), observations=("field",))
        probe = CoverageVectorEnv(1, **kw)
        low, high = probe.task.act_low, probe.task.act_high
        rng = np.random.default_rng(seed + 7919)
        return (
            lambda obs: rng.uniform(low, high, size=(len(obs), len(low))).astype(
                np.float32
            )
        ), kw
    raise ValueError(f"unknown policy {name!r}; known: {default_policies()}")


def _analysis(name: str, kw: dict[str, Any]) -> tuple[float, float]:
    """Mean-field spectral gap and stationary TV to μ_F of an analytic law."""
    if name not in ANALYTIC:
        return float("nan"), float("nan")
    cls = ANALYTIC[name][0]
    f = as_field(kw.get("field", "case1"), dim=kw.get("dim"))
    law = cls.from_bounds(
        f,
        d_max=kw.get("d_max", 1.0),
        v_max=kw.get("v_max", 30.0),
        h_max=kw.get("h_max", 100.0),
    )
    n = {1: 200, 2: 64, 3: 16}[f.dim]
    mf = law.mean_field(f, n, k=kw.get("k", 10.0))
    grid = mf.grid
    st = mf.total(mf.stationary())
    return mf.spectral_gap(), float(0.5 * np.abs(st - f.cell_masses(grid)).sum())


def rollout(
    policy: Callable[[NDArray], NDArray],
    env_kwargs: dict[str, Any],
    seeds: int,
    seed: int,
) -> tuple[NDArray, Any]:
    """Run ``policy`` on a batch of ``seeds`` swarms for one episode.

    Returns:
        The distance curve (max_steps + 1, seeds) and the (closed) VectorEnv, whose
        ``positions``, ``floor`` and ``dt`` can still be read.
    """
    from swarm_envs.envs.coverage import CoverageVectorEnv

    env = CoverageVectorEnv(seeds, **env_kwargs)
    obs, infos = env.reset(seed=seed)
    b, n, k_obs = obs.shape
    dists = [infos["distance"].copy()]
    for _ in range(env.max_steps):
        act = np.asarray(policy(obs.reshape(b * n, k_obs)), dtype=np.float32)
        obs, _, _, _, infos = env.step(act.reshape(b, n, -1))
        dists.append(infos["distance"].copy())
    env.close()
    return np.array(dists), env


def run_benchmark(
    policies: Sequence[str] | None = None,
    seeds: int = 8,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    out: str | Path | None = "results/benchmark",
    figure: bool = True,
    verbose: bool = True,
) -> list[BenchmarkResult]:
    """Run the benchmark and write ``benchmark.csv``, ``curves.csv`` and figures.

    Args:
        policies: Names (see :func:`default_policies`); all by default.
        seeds: Number of independent swarms per policy (one batched VectorEnv).
        seed: Seed of the batch (the table is reproducible for a fixed seed).
        env_kwargs: Coverage env keywords shared by every policy (field, n_agents,
            d_max, v_max, h_max, k, dt, max_steps, metric, ...).
        out: Output folder (None: write nothing).
        figure: Also write ``benchmark.png`` and ``snapshots.png``.
        verbose: Print the table.

    Returns:
        One :class:`BenchmarkResult` per policy.
    """
    env_kwargs = dict(env_kwargs or {})
    names = list(policies) if policies else default_policies()
    results: list[BenchmarkResult] = []
    times: NDArray | None = None
    for name in names:
        t0 = time.perf_counter()
        policy, kw = _make_policy(name, env_kwargs, seed)
        curve, env = rollout(policy, kw, seeds, seed)
        b = curve.shape[1]
        dt = env.dt
        times = np.arange(curve.shape[0]) * dt
        floor = float(env.floor)
        hit = curve <= 1.2 * floor
        reached = hit.any(0)
        first = np.where(reached, hit.argmax(0), -1)
        t_floor = float(np.mean(first[reached]) * dt) if reached.any() else float("nan")
        auc = ((curve[1:] + curve[:-1]) * 0.5 * dt).sum(0)
        gap, stat = _analysis(name, kw)
        res = BenchmarkResult(
            policy=name,
            final_mean=float(curve[-1].mean()),
            final_sd=float(curve[-1].std(ddof=1)) if b > 1 else 0.0,
            floor=floor,
            time_to_floor=t_floor,
            reached=int(reached.sum()),
            swarms=b,
            auc_mean=float(auc.mean()),
            auc_sd=float(auc.std(ddof=1)) if b > 1 else 0.0,
            spectral_gap=gap,
            stationary_distance=stat,
            wall_s=time.perf_counter() - t0,
            curve=curve.mean(1),
            curve_sd=curve.std(1),
            final_positions=np.asarray(env.positions[0], dtype=np.float64),
        )
        results.append(res)
    if verbose:
        print(format_table(results, env_kwargs, seeds, seed))
    if out is not None:
        _write(results, times, Path(out), figure, env_kwargs)
    return results


def format_table(
    results: Sequence[BenchmarkResult],
    env_kwargs: dict[str, Any],
    seeds: int,
    seed: int,
) -> str:
    """The Markdown table of a benchmark run."""
    r0 = results[0]
    lines = [
        f"Coverage benchmark: {seeds} swarms (batch seed {seed}), settings {env_kwargs or 'defaults'}; "
        f"sampling floor {r0.floor:.4f}",
        "",
        "| policy | final distance | × floor | time to 1.2× floor | AUC | spectral gap | stationary distance |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        tf = (
            f"{r.time_to_floor:.3f} ({r.reached}/{r.swarms})"
            if r.reached
            else f"never (0/{r.swarms})"
        )
        gap = "" if np.isnan(r.spectral_gap) else f"{r.spectral_gap:.3g}"
        st = "" if np.isnan(r.stationary_distance) else f"{r.stationary_distance:.4f}"
        lines.append(
            f"| {r.policy} | {r.final_mean:.4f} ± {r.final_sd:.4f} | {r.final_mean / r.floor:.2f} | {tf} | "
            f"{r.auc_mean:.4f} ± {r.auc_sd:.4f} | {gap} | {st} |"
        )
    return "\n".join(lines)


def _write(
    results: list[BenchmarkResult],
    times: NDArray | None,
    out: Path,
    figure: bool,
    env_kwargs: dict[str, Any],
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "benchmark.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(results[0].row()))
        w.writeheader()
        for r in results:
            w.writerow(r.row())
    if times is not None:
        with open(out / "curves.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time", *(r.policy for r in results)])
            for i, t in enumerate(times):
                w.writerow([f"{t:.6g}", *(f"{r.curve[i]:.6g}" for r in results)])
    if not figure or times is None:
        return
    try:
        from swarm_envs.render.plots import distance_curves, require_matplotlib
    except ImportError:  # pragma: no cover
        return
    metric = env_kwargs.get("metric", "tv")
    distance_curves(
        times,
        {r.policy: r.curve for r in results},
        floor=results[0].floor,
        path=out / "benchmark.png",
        ylabel=f"{metric} distance to μ_F (mean over swarms)",
        bands={r.policy: r.curve_sd for r in results},
    )
    plt = require_matplotlib()
    f = as_field(env_kwargs.get("field", "case1"), dim=env_kwargs.get("dim"))
    if f.dim != 2:
        return
    cols = min(4, len(results) + 1)
    rows = int(np.ceil((len(results) + 1) / cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.2 * cols, 3.0 * rows), squeeze=False
    )
    grid = f.domain.grid(24)
    target = f.cell_masses(grid) / grid.cell_volume
    vmax = 1.6 * target.max()
    ext = (f.domain.low[0], f.domain.high[0], f.domain.low[1], f.domain.high[1])
    for ax, r in zip(axes.ravel(), results):
        h = (
            grid.counts(r.final_positions[None])[0]
            / len(r.final_positions)
            / grid.cell_volume
        )
        ax.imshow(grid.to_array(h).T, origin="lower", extent=ext, vmin=0, vmax=vmax)
        ax.set_title(r.policy, fontsize=9)
        ax.set(xticks=[], yticks=[])
    ax = axes.ravel()[len(results)]
    ax.imshow(grid.to_array(target).T, origin="lower", extent=ext, vmin=0, vmax=vmax)
    ax.set_title("μ_F", fontsize=9)
    ax.set(xticks=[], yticks=[])
    for ax in axes.ravel()[len(results) + 1 :]:
        ax.axis("off")
    fig.suptitle("Final agent density (swarm 0) per policy")
    fig.tight_layout()
    fig.savefig(out / "snapshots.png", dpi=80)
    plt.close(fig)
