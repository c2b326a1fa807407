"""The benchmark: analytic laws, shipped learned policies and baselines on one task.

Every policy runs on the coverage VectorEnv (B swarms = B seeds in one batch) with the
same field, swarm size, step and actuation bounds; each uses the observation/action
layout it needs. For each policy it reports the final distance to μ_F (mean ± sd over
swarms), the time to first reach 1.2× the sampling floor, and the area under the
distance curve; for the analytic laws also the mean-field spectral gap and the
stationary distance of the mean field (the reaction law's bias), under the same bounds.

Over many fields (``run_field_benchmark``, ``swarm-envs benchmark --fields random:K``)
every policy runs on each of K held-out seeded random fields (see
:func:`swarm_envs.core.fields.random_field`); the result is a table per field and an
aggregate: per policy, the ratio of its final distance and of its time to 1.2× the
floor to those of its reference analytic law on the same field and swarms.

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
from swarm_envs.core.fields import parse_random_spec
from swarm_envs.policies import (
    AdvectionDiffusionLaw,
    DiffusionLaw,
    LangevinLaw,
    ReactionLaw,
    SpeedLaw,
    TumbleLaw,
    available_policies,
    load_policy,
)
from swarm_envs.policies.laws import AnalyticLaw

__all__ = [
    "BenchmarkResult",
    "FieldBenchmark",
    "default_policies",
    "field_specs",
    "reference_law",
    "run_benchmark",
    "run_field_benchmark",
]

#: First seed of the held-out random fields (``--field-seed``'s default). Training on
#: random fields uses seeds below it (see ``baselines/hyperparams/ppo.yml``).
HELD_OUT_FIELD_SEED = 10_000

ANALYTIC: dict[str, tuple[type[AnalyticLaw], tuple[str, ...], tuple[str, ...]]] = {
    "diffusion law": (DiffusionLaw, ("diffusion",), ("field",)),
    "advection–diffusion law": (
        AdvectionDiffusionLaw,
        ("diffusion", "drift"),
        ("field", "gradient"),
    ),
    "reaction law": (ReactionLaw, ("diffusion", "switching"), ("field",)),
}
#: The kinematic models' laws (docs/kinematics.md): name → (law, controls,
#: observations, the dynamics models it runs).
KINEMATIC_LAWS: dict[str, tuple[Any, tuple[str, ...], tuple[str, ...], tuple]] = {
    "speed law": (SpeedLaw, ("speed", "turn"), ("field",), ("unicycle",)),
    "tumble law": (TumbleLaw, ("speed", "tumble"), ("field",), ("run_and_tumble",)),
    "Langevin law": (LangevinLaw, ("force",), ("field", "gradient"), ("second_order",)),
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


#: Observations of the others (they need ``streams="engine"``, Coverage-v2).
SENSED = frozenset({"density", "density_gradient", "neighbours"})
_SENSING_KEYS = ("streams", "sensing_radius", "k_neighbours", "sensing_method")


def default_policies(dynamics: str = "diffusive") -> list[str]:
    """Analytic laws, every shipped learned policy, constant diffusion, random.

    For a kinematic ``dynamics``: its laws and the shipped learned policies
    trained for it.
    """
    if dynamics != "diffusive":
        laws = [n for n, v in KINEMATIC_LAWS.items() if dynamics in v[3]]
        learned = [
            f"learned:{n}"
            for n in available_policies()
            if load_policy(n).env_kwargs.get("dynamics", "diffusive") == dynamics
        ]
        return [*laws, *learned]
    return [
        *ANALYTIC,
        *(
            f"learned:{n}"
            for n in available_policies()
            if load_policy(n).env_kwargs.get("dynamics", "diffusive") == "diffusive"
        ),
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
    if name in KINEMATIC_LAWS:
        law, controls, observations, _ = KINEMATIC_LAWS[name]
        kw.update(controls=controls, observations=observations)
        return law.for_env(CoverageVectorEnv(1, **kw)), kw
    if name.startswith("learned:") or name.endswith(".npz"):
        pol = load_policy(
            name.split(":", 1)[1] if name.startswith("learned:") else name
        )
        kw.update(controls=pol.controls, observations=pol.observations)
        if SENSED & set(pol.observations):
            # Agents that sense each other: Coverage-v2's engine streams and the
            # sensing settings the policy was trained with.
            kw.update({k: v for k, v in pol.env_kwargs.items() if k in _SENSING_KEYS})
        # for_env checks the layout and gives a log_rel policy its field's minimum.
        return pol.for_env(CoverageVectorEnv(1, **kw)), kw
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
    raise ValueError(
        f"unknown policy {name!r}; known: {default_policies()} or "
        f"{list(KINEMATIC_LAWS)}"
    )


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
    analysis: bool = True,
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
        analysis: Compute the analytic laws' mean-field spectral gap and stationary
            distance (the slow part on a new field).

    Returns:
        One :class:`BenchmarkResult` per policy.
    """
    env_kwargs = dict(env_kwargs or {})
    names = (
        list(policies)
        if policies
        else default_policies(env_kwargs.get("dynamics", "diffusive"))
    )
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
        gap, stat = _analysis(name, kw) if analysis else (float("nan"),) * 2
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
            cw = csv.writer(fh)
            cw.writerow(["time", *(r.policy for r in results)])
            for i, t in enumerate(times):
                cw.writerow([f"{t:.6g}", *(f"{r.curve[i]:.6g}" for r in results)])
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


# ============================================================ over many fields
def field_specs(
    fields: str | Sequence[str], field_seed: int = HELD_OUT_FIELD_SEED
) -> list[str]:
    """Field names of a multi-field benchmark.

    Args:
        fields: ``"random:K"`` (K random fields, seeds ``field_seed`` … +K−1), or a
            comma-separated string / sequence of field names (presets or
            ``"random:SEED"``).
        field_seed: First seed of ``"random:K"`` (the held-out range by default).

    Raises:
        TypeError: ``field_seed`` is not an integer.
        ValueError: K < 1, a negative ``field_seed``, an empty list or an unknown
            field name.
    """
    if isinstance(field_seed, bool) or not isinstance(field_seed, int | np.integer):
        raise TypeError(f"field_seed must be an integer ≥ 0, got {field_seed!r}")
    if field_seed < 0:
        raise ValueError(f"field_seed must be an integer ≥ 0, got {field_seed}")
    if isinstance(fields, str):
        if fields.startswith("random:") and "," not in fields:
            k = parse_random_spec(fields)
            assert k is not None
            if k < 1:
                raise ValueError(f"fields 'random:K' needs K ≥ 1, got {fields!r}")
            return [f"random:{field_seed + i}" for i in range(k)]
        names = [f.strip() for f in fields.split(",") if f.strip()]
    else:
        names = [str(f) for f in fields]
    if not names:
        raise ValueError("fields must name at least one field")
    for n in names:
        as_field(n)  # fail early on an unknown name
    return names


def reference_law(controls: Sequence[str]) -> str:
    """The analytic law a policy with these controls is compared with.

    Drift → the advection–diffusion law; switching without drift → the reaction
    law; diffusion alone → the diffusion law.
    """
    for law, (_, ctl, _, _) in KINEMATIC_LAWS.items():
        if tuple(controls) == ctl:
            return law
    if "speed" in controls:
        return "speed law"
    if "force" in controls:
        return "Langevin law"
    if "drift" in controls:
        return "advection–diffusion law"
    if "switching" in controls:
        return "reaction law"
    return "diffusion law"


def _controls_of(name: str) -> tuple[str, ...]:
    if name in ANALYTIC:
        return ANALYTIC[name][1]
    if name in KINEMATIC_LAWS:
        return KINEMATIC_LAWS[name][1]
    if name.startswith("learned:"):
        return load_policy(name.split(":", 1)[1]).controls
    if name.endswith(".npz"):
        return load_policy(name).controls
    if name == "constant diffusion":
        return ("diffusion",)
    return ("diffusion", "drift", "switching")


@dataclass
class FieldBenchmark:
    """The results of a benchmark over several fields.

    Attributes:
        fields: The field names, in order.
        results: ``results[field][policy]`` is that policy's :class:`BenchmarkResult`.
        references: The reference analytic law of each non-analytic policy.
    """

    fields: list[str]
    results: dict[str, dict[str, BenchmarkResult]]
    references: dict[str, str]

    def ratios(self, policy: str) -> dict[str, NDArray]:
        """Per field: final-distance and time-to-1.2×-floor ratios to the reference.

        A time is inf where the 1.2× floor was never reached by some swarm (the mean
        over swarms then would hide it), so a ratio is inf where only the reference
        got there on every swarm and nan where neither did.
        """
        ref = self.references[policy]
        fin, tim = [], []
        for f in self.fields:
            a, b = self.results[f][policy], self.results[f][ref]
            fin.append(a.final_mean / b.final_mean)
            ta = a.time_to_floor if a.reached == a.swarms else np.inf
            tb = b.time_to_floor if b.reached == b.swarms else np.inf
            tim.append(np.nan if np.isinf(ta) and np.isinf(tb) else ta / tb)
        return {"final": np.array(fin), "time": np.array(tim)}

    def aggregate(self) -> list[dict[str, Any]]:
        """One row per non-analytic policy: its ratios summarised over the fields."""
        rows = []
        for pol, ref in self.references.items():
            r = self.ratios(pol)
            fin, tim = r["final"], r["time"]
            finite = np.isfinite(tim)
            rows.append(
                {
                    "policy": pol,
                    "reference": ref,
                    "fields": len(self.fields),
                    "final_ratio_mean": float(fin.mean()),
                    "final_ratio_max": float(fin.max()),
                    "within_1.1": int((fin <= 1.1).sum()),
                    "time_ratio_mean": float(tim[finite].mean())
                    if finite.any()
                    else float("nan"),
                    "time_ratio_max": float(tim[finite].max())
                    if finite.any()
                    else float("nan"),
                    "time_compared": int(finite.sum()),
                    "faster": int((tim[finite] < 1).sum()),
                    # fields where every swarm of the reference reached 1.2× floor
                    # and some swarm of this policy did not
                    "never": int(np.isposinf(tim).sum()),
                }
            )
        return rows

    def format(self) -> str:
        """Markdown: the table per field, then the aggregate."""
        lines = []
        for f in self.fields:
            res = list(self.results[f].values())
            r0 = res[0]
            lines += [
                f"### field {f} (sampling floor {r0.floor:.4f})",
                "",
                "| policy | final distance | × floor | time to 1.2× floor |",
                "|---|---|---|---|",
            ]
            for r in res:
                tf = (
                    f"{r.time_to_floor:.3f} ({r.reached}/{r.swarms})"
                    if r.reached
                    else f"never (0/{r.swarms})"
                )
                lines.append(
                    f"| {r.policy} | {r.final_mean:.4f} ± {r.final_sd:.4f} | "
                    f"{r.final_mean / r.floor:.2f} | {tf} |"
                )
            lines.append("")
        lines += [
            f"### aggregate over {len(self.fields)} fields (ratio to the reference law "
            "on the same field and swarms)",
            "",
            "| policy | reference | final ratio mean | final ratio max | fields ≤ 1.1× "
            "| time ratio mean | time ratio max | faster (of compared) | not reached by "
            "every swarm (the law's were) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for a in self.aggregate():
            lines.append(
                f"| {a['policy']} | {a['reference']} | {a['final_ratio_mean']:.3f} | "
                f"{a['final_ratio_max']:.3f} | {a['within_1.1']}/{a['fields']} | "
                f"{a['time_ratio_mean']:.3f} | {a['time_ratio_max']:.3f} | "
                f"{a['faster']}/{a['time_compared']} | {a['never']} |"
            )
        return "\n".join(lines)


def run_field_benchmark(
    policies: Sequence[str] | None = None,
    fields: str | Sequence[str] = "random:16",
    field_seed: int = HELD_OUT_FIELD_SEED,
    seeds: int = 8,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    out: str | Path | None = "results/benchmark_fields",
    verbose: bool = True,
) -> FieldBenchmark:
    """Benchmark policies on each of several fields; tables per field and aggregate.

    Every policy meets the same swarms (batch seed ``seed``) on every field. The
    reference analytic law of each other policy (:func:`reference_law`) is added
    when missing. Writes ``fields.csv`` (one row per field and policy) and
    ``aggregate.csv`` under ``out``.

    Args:
        policies: Names (see :func:`default_policies`); all by default.
        fields: ``"random:K"`` or field names (see :func:`field_specs`).
        field_seed: First seed of ``"random:K"``.
        seeds: Swarms per policy and field.
        seed: Batch seed (the tables are reproducible for fixed seeds).
        env_kwargs: Coverage env keywords shared by every run (``field`` is set per
            field and must not be given).
        out: Output folder (None: write nothing).
        verbose: Print the tables.

    Returns:
        The :class:`FieldBenchmark`.
    """
    env_kwargs = dict(env_kwargs or {})
    if "field" in env_kwargs:
        raise ValueError(
            "env_kwargs must not set 'field' in a multi-field benchmark: use fields="
        )
    names = field_specs(fields, field_seed)
    pols = (
        list(policies)
        if policies
        else default_policies(env_kwargs.get("dynamics", "diffusive"))
    )
    refs = {
        p: reference_law(_controls_of(p))
        for p in pols
        if p not in ANALYTIC and p not in KINEMATIC_LAWS
    }
    for ref in dict.fromkeys(refs.values()):
        if ref not in pols:
            pols.append(ref)
    results: dict[str, dict[str, BenchmarkResult]] = {}
    for name in names:
        spec: Any = name
        if parse_random_spec(name) is not None:
            # The env config takes preset names or ScalarFields: build this one.
            spec = as_field(name, dim=env_kwargs.get("dim"))
        res = run_benchmark(
            pols,
            seeds=seeds,
            seed=seed,
            env_kwargs={**env_kwargs, "field": spec},
            out=None,
            verbose=False,
            analysis=False,
        )
        results[name] = {r.policy: r for r in res}
    fb = FieldBenchmark(names, results, refs)
    if verbose:
        print(
            f"Coverage benchmark over {len(names)} fields: {seeds} swarms per policy "
            f"and field (batch seed {seed}), settings {env_kwargs or 'defaults'}\n"
        )
        print(fb.format())
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "fields.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["field", *next(iter(results[names[0]].values())).row()])
            for f in names:
                for r in results[f].values():
                    w.writerow([f, *r.row().values()])
        agg = fb.aggregate()
        if agg:
            with open(out / "aggregate.csv", "w", newline="") as fh:
                aw = csv.DictWriter(fh, fieldnames=list(agg[0]))
                aw.writeheader()
                aw.writerows(agg)
    return fb
