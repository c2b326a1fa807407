"""Stationary excess of the reference laws over the sampling floor, against dt and N.

Run: ``.venv/bin/python benchmarks/bench_bias.py`` (the full table takes a few
minutes); ``--mechanism`` prints the experiments that locate the excess instead.

Setting: the default coverage env (2-D, case-1 field, d_max = 1, v_max = 30,
h_max = 100, k = 10, TV on 8×8 cells, float32 state, the field read from the env's
1024² nearest-cell table). The agents start exactly at the law's own stationary law
(i.i.d. samples of μ_F, or of ∝ 1 + (c2/k)F for the reaction law), run ``--burn``
time units so that the control-period bias settles, and are then observed every
``--every`` steps for ``--avg`` time units.

Agents do not interact, so one run of M agents is M/N independent swarms of N for
every N dividing M: the ``direct`` columns are the mean TV over those swarms and
snapshots. The stationary law of the discrete-time chain is estimated by the cell
fractions pooled over all M agents and snapshots, p_dt; since the stationary swarm is
N i.i.d. samples of it, E TV at any N is the mean TV of Multinomial(N, p_dt)/N, the
``model`` columns (for N > M; p_dt carries the estimation noise of M agents, so the
model slightly overstates the excess when N approaches the pooled sample size).

Columns: ``bias`` = TV(p_dt, p_ref), the stationary distribution's own distance (the
part that does not shrink with N); ``N=...`` = E TV / floor(N) for the reference law
p_ref (μ_F for the diffusion and advection laws; the law's exact stationary law for
the reaction law, whose distance to μ_F is printed apart, as it is the law's
approximation and not the step's).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core import Box, Swarm, as_field, tv_floor
from swarm_envs.core.swarm import stationary_dt
from swarm_envs.estimation.data import sample_density
from swarm_envs.policies import AdvectionDiffusionLaw, DiffusionLaw, ReactionLaw

#: The default coverage env's settings (Coverage-v0).
D_MAX, V_MAX, H_MAX, K = 1.0, 30.0, 100.0, 10.0
CELLS = 8
TABLE = 1024


@dataclass
class LawSetup:
    """Per-table-cell controls of one reference law and its exact stationary law."""

    name: str
    diffusion: NDArray  # (cells,) float32, or a scalar array
    drift: NDArray | None  # (cells, d) float32
    switching: NDArray | None  # (cells,) float32
    k: float
    reference: NDArray  # stationary cell masses on the 8×8 grid
    sampling_field: object  # field whose μ is the law's stationary law


def setup(name: str, field, table_res: int = TABLE) -> LawSetup:
    """Tabulate a law's controls at the table's cell centres (what the env computes)."""
    tab = field.table(table_res)
    f = tab.values
    grid = field.domain.grid(CELLS)
    if name == "diffusion":
        law = DiffusionLaw.from_bounds(field, d_max=D_MAX)
        d, a, h = law.evaluate(f)
        return LawSetup(
            name, d.astype(np.float32), None, None, 0.0, field.cell_masses(grid), field
        )
    if name == "advection":
        law = AdvectionDiffusionLaw.from_bounds(field, d_max=D_MAX, v_max=V_MAX)
        d, a, h = law.evaluate(f, tab.gradients)
        a = np.clip(a, -V_MAX, V_MAX)  # the env clips each component to v_max
        return LawSetup(
            name,
            d.astype(np.float32),
            a.astype(np.float32),
            None,
            0.0,
            field.cell_masses(grid),
            field,
        )
    if name == "reaction":
        law = ReactionLaw.from_bounds(field, d_max=D_MAX, h_max=H_MAX)
        d, a, h = law.evaluate(f)
        r = law.c2 / K
        # Exact stationary law of the reaction law (constant D): ∝ 1 + (c2/k) F.
        stat = as_field(lambda x: 1.0 + r * field.value(x), field.domain)
        return LawSetup(
            name,
            np.full(f.shape, d, np.float32).ravel()[: f.size],
            None,
            h.astype(np.float32),
            K,
            stat.cell_masses(grid),
            stat,
        )
    raise ValueError(f"unknown law {name!r}; known: diffusion, advection, reaction")


def simulate(
    law: LawSetup,
    field,
    m: int,
    dt: float,
    burn: float,
    avg: float,
    groups: list[int],
    seed: int = 0,
    every: int = 10,
    substeps: int = 1,
    resense: bool = True,
    table_res: int = TABLE,
) -> dict:
    """Run M agents of one law; mean TV per group size N and pooled fractions.

    Args:
        law: The tabulated law.
        field: The field (its table gives each agent's cell).
        m: Agents M (every N in ``groups`` must divide it).
        dt: The control period: controls are read at its start.
        burn: Time units before observation starts.
        avg: Time units of observation.
        groups: Swarm sizes N measured directly.
        seed: Seed of the run.
        every: Steps between snapshots.
        substeps: Integration substeps per control period.
        resense: With substeps, re-read the controls at every substep (a shorter
            control period) instead of holding them over the period.
        table_res: Table resolution of the field read.

    Returns:
        dict with ``tv`` {N: mean TV}, ``p`` (pooled cell fractions), ``seconds``.
    """
    rng = np.random.default_rng(seed)
    box: Box = field.domain
    tab = field.table(table_res)
    grid = box.grid(CELLS)
    x0 = sample_density(law.sampling_field, rng, (1, m))
    swarm = Swarm(box, x0, dtype=np.float32, streams="chunked")
    if law.switching is not None:
        # Start the passive share at its stationary value given the position.
        h0 = law.switching[tab.index(swarm.positions[0])]
        swarm.active[0] = rng.random(m) < law.k / (law.k + h0)
    n_burn = round(burn / dt)
    n_avg = round(avg / dt)
    tv = {n: 0.0 for n in groups}
    pooled = np.zeros(grid.n_cells)
    snaps = 0
    t0 = time.perf_counter()
    p_ref = law.reference
    for s in range(n_burn + n_avg):
        for j in range(substeps):
            if j == 0 or resense:
                idx = tab.index(swarm.positions)
                d = law.diffusion[idx]
                a = None if law.drift is None else law.drift[idx]
                h = None if law.switching is None else law.switching[idx]
            swarm.step(rng, dt / substeps, d, a, h, law.k, check=False)
        if s >= n_burn and (s - n_burn) % every == 0:
            cells = grid.cell_index(swarm.positions[0])
            for n in groups:
                flat = (
                    cells.reshape(-1, n) + (np.arange(m // n) * grid.n_cells)[:, None]
                )
                c = np.bincount(flat.ravel(), minlength=m // n * grid.n_cells)
                q = c.reshape(-1, grid.n_cells) / n
                tv[n] += float((0.5 * np.abs(q - p_ref).sum(-1)).mean())
            pooled += np.bincount(cells, minlength=grid.n_cells)
            snaps += 1
    return {
        "tv": {n: v / snaps for n, v in tv.items()},
        "p": pooled / pooled.sum(),
        "seconds": time.perf_counter() - t0,
    }


def model_tv(p_dt: NDArray, p_ref: NDArray, n: int, draws: int = 4000) -> float:
    """E TV(Multinomial(N, p_dt)/N, p_ref), by Monte Carlo (fixed seed)."""
    rng = np.random.default_rng(12345)
    q = rng.multinomial(n, p_dt / p_dt.sum(), size=draws) / n
    return float((0.5 * np.abs(q - p_ref).sum(-1)).mean())


def first_order_bias(field, dt: float, res: int = 1024) -> NDArray:
    """Cell masses predicted to first order in dt for the held diffusion law.

    With D held over the period the chain's generator is D²Δ + (dt/2) D⁴Δ² + O(dt²);
    its stationary density is π (1 + dt (C − ½ Δ(D²))) with π ∝ 1/D² (interior
    expansion; C keeps the mass at 1). Returns the 8×8 cell masses of that density.
    """
    law = DiffusionLaw.from_bounds(field, d_max=D_MAX)
    grid = field.domain.grid(res)
    f = grid.to_array(field.value(grid.centers()))
    d2 = law.c**2 / f
    h = 1.0 / res
    pad = np.pad(d2, 1, mode="edge")  # zero normal derivative at the walls
    lap = (
        pad[2:, 1:-1] + pad[:-2, 1:-1] + pad[1:-1, 2:] + pad[1:-1, :-2] - 4 * d2
    ) / h**2
    pi = 1.0 / d2
    pi /= pi.sum()
    corr = -0.5 * lap
    corr -= (pi * corr).sum()  # C: keep total mass 1
    dens = pi * (1.0 + dt * corr)
    r = res // CELLS
    return dens.reshape(CELLS, r, CELLS, r).sum(axis=(1, 3)).ravel()


def tv(p: NDArray, q: NDArray) -> float:
    """Total variation between two cell-mass vectors."""
    return float(0.5 * np.abs(p - q).sum())


def table(args: argparse.Namespace) -> None:
    """Print the excess table."""
    field = as_field("case1")
    ns = sorted(set(args.n))
    m = args.agents
    direct = [n for n in ns if m % n == 0 and n <= m]
    print(
        f"case-1 field, TV on {CELLS}×{CELLS} cells, d_max={D_MAX}, v_max={V_MAX}, "
        f"h_max={H_MAX}, k={K}; M={m:,} agents from the stationary law, burn "
        f"{args.burn}, average over {args.avg} time units, seed {args.seed}\n"
    )
    head = " | ".join(f"N={n:.0e} {'direct' if n in direct else 'model'}" for n in ns)
    print(f"| law | dt | √(2dt)·d_max | bias TV | {head} | s |")
    print("|" + "---|" * (5 + len(ns)))
    for name in args.laws:
        law = setup(name, field)
        if name == "reaction":
            print(
                f"(reaction law: exact stationary law at TV "
                f"{tv(law.reference, field.cell_masses(field.domain.grid(CELLS))):.4f}"
                " from μ_F)"
            )
        for dt in args.dt:
            r = simulate(
                law, field, m, dt, args.burn, args.avg, direct, args.seed, args.every
            )
            cols = []
            for n in ns:
                fl = tv_floor(law.reference, n)
                e = r["tv"][n] if n in direct else model_tv(r["p"], law.reference, n)
                cols.append(f"{e / fl:.2f}")
            print(
                f"| {name} | {dt:g} | {np.sqrt(2 * dt) * D_MAX:.3f} | "
                f"{tv(r['p'], law.reference):.4f} | {' | '.join(cols)} | "
                f"{r['seconds']:.0f} |",
                flush=True,
            )


def mechanism(args: argparse.Namespace) -> None:
    """Print the experiments that locate the excess (the first of ``--laws``)."""
    field = as_field("case1")
    m, dt = args.agents, args.dt[0]
    name = args.laws[0]
    law = setup(name, field)
    p = law.reference
    print(f"{name} law, M={m:,}, control period dt={dt}, TV on 8×8 cells\n")
    print("| variant | bias TV(p_dt, p_ref) | E TV / floor at N=M | s |")
    print("|---|---|---|---|")
    variants = [
        ("held over dt, 1024² table (env)", {}),
        ("held over dt, 4096² table", {"table_res": 4096}),
        ("held over dt, 4 integration substeps", {"substeps": 4, "resense": False}),
        ("re-read every dt/4 (4 substeps)", {"substeps": 4, "resense": True}),
    ]
    grid = field.domain.grid(CELLS)
    boundary = np.ones(grid.shape, bool)
    boundary[1:-1, 1:-1] = False
    res = {}
    for label, kw in variants:
        lw = setup(name, field, kw.get("table_res", TABLE))
        r = simulate(lw, field, m, dt, args.burn, args.avg, [m], args.seed, **kw)
        res[label] = r
        print(
            f"| {label} | {tv(r['p'], p):.4f} | {r['tv'][m] / tv_floor(p, m):.2f} | "
            f"{r['seconds']:.0f} |",
            flush=True,
        )
    pm = res[variants[0][0]]["p"]
    b_meas = pm - p
    wall = boundary.ravel()
    share = np.abs(b_meas[wall]).sum() / np.abs(b_meas).sum()
    print(
        f"\nshare of |bias| in the 28 wall cells: {share:.2f} (their share of the "
        f"reference: {p[wall].sum():.2f})"
    )
    if name != "diffusion":
        return
    pred = first_order_bias(field, dt)
    b_pred = pred - p
    print(
        f"first-order theory (held D: generator D²Δ + (dt/2)D⁴Δ²): bias TV "
        f"{tv(pred, p):.4f} (measured {tv(pm, p):.4f}); correlation of the 64 cell "
        f"biases {np.corrcoef(b_meas, b_pred)[0, 1]:.3f}; theory's wall share "
        f"{np.abs(b_pred[wall]).sum() / np.abs(b_pred).sum():.2f}"
    )


def rule(args: argparse.Namespace) -> None:
    """Run each law at the period :func:`stationary_dt` picks for each N (direct)."""
    field = as_field("case1")
    print(
        "dt = stationary_dt(floor(N), d_max); M = N agents (one swarm), burn "
        f"{args.burn}, average over {args.avg} time units, seed {args.seed}\n"
    )
    print("| law | N | dt | steps per time unit | E TV / floor | s |")
    print("|---|---|---|---|---|---|")
    for name in args.laws:
        law = setup(name, field)
        for n in sorted(set(args.n)):
            dt = stationary_dt(tv_floor(law.reference, n), D_MAX)
            r = simulate(law, field, n, dt, args.burn, args.avg, [n], args.seed)
            print(
                f"| {name} | {n:,} | {dt:.3g} | {1 / dt:.0f} | "
                f"{r['tv'][n] / tv_floor(law.reference, n):.2f} | {r['seconds']:.0f} |",
                flush=True,
            )


def graph(args: argparse.Namespace) -> None:
    """The graph env's two action modes at its defaults: stationary TV / floor."""
    from swarm_envs.core.graph import held_rate_kernel, stationary_of_kernel
    from swarm_envs.envs.graph_coverage import GraphCoverageEnv
    from swarm_envs.policies import GraphDiffusionLaw

    n = args.graph_agents
    print(
        f"graph env defaults ({args.graph_shape}×{args.graph_shape} grid graph, case-1 field, r_max = 1, dt = "
        f"1/(r_max s_max)), N = {n:,} agents started at the target (init='target'),"
        f" the graph diffusion law, mean TV over steps {args.graph_steps // 2}–"
        f"{args.graph_steps}, seed {args.seed}\n"
    )
    print("| action_mode | E TV / floor (run) | exact stationary TV | model / floor |")
    print("|---|---|---|---|")
    for mode in ("agent", "node"):
        env = GraphCoverageEnv(
            n_agents=n,
            init="target",
            action_mode=mode,
            max_steps=10**9,
            graph_options={"shape": args.graph_shape},
        )
        law = GraphDiffusionLaw.for_env(env)
        obs, info = env.reset(seed=args.seed)
        fl = info["floor"]
        dist = []
        for s in range(args.graph_steps):
            obs, _, _, _, info = env.step(law(obs))
            if s >= args.graph_steps // 2:
                dist.append(info["distance"])
        target = env.target
        g = env.graph
        rates = law.rate(env.field_values)
        if mode == "agent":
            p = stationary_of_kernel(held_rate_kernel(g, rates, env.dt))
        else:
            p = target
        print(
            f"| {mode} | {np.mean(dist) / fl:.2f} | {tv(p, target):.4f} | "
            f"{model_tv(p, target, n) / fl:.2f} |",
            flush=True,
        )


def main() -> None:
    """Parse arguments and print the table (or the mechanism experiments)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laws", nargs="*", default=["diffusion", "advection", "reaction"])
    ap.add_argument("--dt", type=float, nargs="*", default=[0.002, 0.001, 0.0005])
    ap.add_argument(
        "--n", type=int, nargs="*", default=[1000, 10_000, 100_000, 1_000_000]
    )
    ap.add_argument("--agents", type=int, default=200_000, help="M, pooled agents")
    ap.add_argument("--burn", type=float, default=1.5, help="time units")
    ap.add_argument("--avg", type=float, default=1.0, help="time units")
    ap.add_argument("--every", type=int, default=10, help="steps between snapshots")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mechanism", action="store_true")
    ap.add_argument("--rule", action="store_true", help="run at stationary_dt(N)")
    ap.add_argument("--graph", action="store_true", help="the graph env's modes")
    ap.add_argument("--graph-agents", type=int, default=20_000)
    ap.add_argument("--graph-steps", type=int, default=2000)
    ap.add_argument("--graph-shape", type=int, default=10, help="grid graph side")
    args = ap.parse_args()
    if args.mechanism:
        mechanism(args)
    elif args.rule:
        rule(args)
    elif args.graph:
        graph(args)
    else:
        table(args)


if __name__ == "__main__":
    main()
