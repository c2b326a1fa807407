"""Step cost on a domain with obstacles against the box step, in the same run.

Run: ``.venv/bin/python benchmarks/bench_domains.py --repeats 21`` (defaults
``--n 100000 --repeats 7``; figures in ``docs/domains.md``).

The domain is the ``"obstacles"`` preset on a 64×64 occupancy array (16 discs of
radius 0.09, seed 1: 30.6 % of the cells blocked). Both steps do the same work as
``Swarm.step`` (float32 state, one normal per agent and axis, per-axis update) and
differ only in the reflection: the box folds every coordinate
(``Box.reflect``), the domain follows each path through its walls
(``OccupancyDomain.reflect_segment`` from the positions before the step, which it
needs, so the step also copies them). Timings interleave box and domain in one
process, best of ``repeats``. Two control settings:

* ``law``: the diffusion law D = c/√F on the clipped case-1 field with
  c = d_max·√min F, d_max = 1, dt = 0.002 (the coverage env's defaults), D read
  from the field's lookup table, as in ``bench_core.py``'s full step;
* ``d_max``: D = d_max = 1 everywhere (the largest steps the env allows: RMS
  0.063 per axis, 4 cells of the array), the worst case for the reflection.

It also prints the share of agents whose step met a wall.

``--gap-table`` prints instead the mean-field spectral gap of the ``"rooms"`` preset
against its door width (two unit-square rooms' worth of box, a wall 2 cells thick at
mid-x, finite volumes on the occupancy's own 64² cells), for free diffusion (D = 1)
and for the diffusion law D = c/√F on the clipped case-1 field with c = √min F (so
D ≤ 1), with the time to shrink the distance to μ_F by e³ (3/gap).

``--estimation`` prints instead the relative L² error of the spectral estimator of μ_F
(on the free space) against the box: sin field, 16² reconstruction cells, O = (0.7, 1)²
with cells of 0.05, N = 100 000 i.i.d. from μ_F at T1, d = 0.1 for one time unit,
51 snapshots, phase-2 steps of 1e-3 on the domains; on ``rooms_domain(0.25, 32)``
and ``obstacles_domain(6, 0.08, seed=1, 32)`` (whose O is free); mean ± std over
``--seeds`` record seeds, and the same counts estimated with the box's cosine
series (the wrong model there).

``--figure PATH`` draws the README's figure instead: 3000 agents under the diffusion
law (d_max = 1, dt = 0.002, exact reflection) on the two-room plan (door 0.125,
started in the left room) and on the obstacle field (started at the centre) after
t = 8, over μ_F on the free space, with their TV to μ_F against the floor.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarm_envs.core import Box, as_field
from swarm_envs.core.domain_presets import obstacles_domain, rooms_domain


def _best(fn, repeats: int, inner: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t0) / inner)
    return best


def make_step(domain, x: np.ndarray, rng: np.random.Generator, scale_fn):
    """A Swarm-like step: noise, per-axis update, then the domain's reflection."""
    noise = np.empty((x.shape[1], x.shape[0]), dtype=x.dtype)
    start = np.empty_like(x)

    def step() -> None:
        rng.standard_normal(dtype=x.dtype, out=noise)
        scale = scale_fn(x)
        if not domain.is_box:
            np.copyto(start, x)
        for a in range(x.shape[1]):
            za = noise[a]
            za *= scale
            x[:, a] += za
        if domain.is_box:
            domain.reflect(x, out=x)
        else:
            domain.reflect_segment(start, x, out=x)

    return step


def gap_table(resolution: int = 64) -> None:
    """Spectral gap of the rooms preset against door width (see the docstring)."""
    from swarm_envs.core import MeanField

    box = Box.unit(2)
    field = as_field("case1", box)
    box_free = MeanField.from_controls(
        field, box.grid(resolution), lambda f, g: (np.ones_like(f), None, None)
    ).spectral_gap()
    print(
        f"rooms preset, {resolution}² cells; box without wall: free gap {box_free:.3f}"
    )
    print(
        "| door width | free diffusion gap (D = 1) | diffusion-law gap | 3/gap (law) |"
    )
    print("|---|---|---|---|")
    for cells in (1, 2, 4, 8, 16, 32, 62):
        dom = rooms_domain(cells / resolution, resolution=resolution)
        grid = dom.grid(resolution)
        c = np.sqrt(dom.check_field(field)[0])
        free = MeanField.from_controls(
            field, grid, lambda f, g: (np.ones_like(f), None, None)
        ).spectral_gap()
        law = MeanField.from_controls(
            field, grid, lambda f, g, c=c: (c / np.sqrt(f), None, None)
        ).spectral_gap()
        w = dom.meta["door_width"]
        print(f"| {w:.4f} | {free:.4f} | {law:.4f} | {3 / law:.1f} |")


def estimation_table(seeds: int) -> None:
    """Estimation error on domains against the box (see the module docstring)."""
    from swarm_envs.core import CellGrid
    from swarm_envs.estimation.data import estimation_error, simulate_counts
    from swarm_envs.estimation.spectral import SpectralEstimator

    field = as_field("sin", dim=2)
    box = Box.unit(2)
    cases = [
        ("box", None),
        ("rooms (door 0.25)", rooms_domain(0.25, resolution=32)),
        ("obstacles (6 discs)", obstacles_domain(6, 0.08, seed=1, resolution=32)),
    ]
    print("| domain | rel. L² error (finite volumes) | same counts, box model |")
    print("|---|---|---|")
    for name, dom in cases:
        grid = CellGrid(box, 16) if dom is None else dom.grid(16)
        fv, wrong = [], []
        for seed in range(seeds):
            rec = simulate_counts(
                field,
                n_agents=100_000,
                observed=((0.7, 0.7), (1.0, 1.0)),
                cell_width=0.05,
                t1=0.0,
                t2=1.0,
                diffusivity=0.1,
                dt=1e-3,
                n_snapshots=50,
                init="stationary",
                rng=seed,
                domain=dom,
            )
            for model, out in ((dom, fv), (None, wrong)):
                est = SpectralEstimator(
                    CellGrid(box, 16), rec.cells, rec.taus, 0.1, domain=model
                )
                p = est.fit(rec.fractions, n_agents=rec.n_agents).probabilities
                if dom is not None:
                    p = np.where(grid.free, p, 0.0)
                out.append(estimation_error(p / p.sum(), field, grid, relative=True))
        print(
            f"| {name} | {np.mean(fv):.3f} ± {np.std(fv):.3f} | "
            f"{np.mean(wrong):.3f} ± {np.std(wrong):.3f} |"
        )


def figure(path: str) -> None:
    """The README figure (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarm_envs.core import CoverageMetric
    from swarm_envs.core.metrics import free_cell_masses

    box = Box.unit(2)
    field = as_field("case1", box)
    rng = np.random.default_rng(0)
    cases = [
        ("two rooms, door 0.125", rooms_domain(0.125), (0.25, 0.5)),
        ("obstacles (12 discs)", obstacles_domain(12, 0.1, seed=2), None),
    ]
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.4))
    n, dt, t_end = 3000, 0.002, 8.0
    for ax, (title, dom, start) in zip(axes, cases):
        grid = dom.grid(64)
        dens = free_cell_masses(field, grid) / np.maximum(grid.free_volume, 1e-300)
        img = np.where(grid.free, dens, np.nan).reshape(grid.shape).T
        ax.imshow(img, origin="lower", extent=(0, 1, 0, 1), cmap="Greens")
        ax.imshow(
            np.where(dom.free, np.nan, 1.0).T,
            origin="lower",
            extent=(0, 1, 0, 1),
            cmap="Greys",
            vmin=0,
            vmax=1.5,
        )
        c = np.sqrt(dom.check_field(field)[0])
        x = dom.sample_gaussian(rng, n, mean=start, std=0.08)
        for _ in range(int(t_end / dt)):
            d = c / np.sqrt(field.value(x))
            end = x + np.sqrt(2 * dt) * d[:, None] * rng.standard_normal(x.shape)
            x = dom.reflect_segment(x, end, out=end)
        metric = CoverageMetric(field, dom.grid(8), "tv")
        ax.plot(*x.T, ".", ms=1.2, color="C3")
        ax.set_title(
            f"{title}: TV {float(metric(x)):.3f} (floor {metric.floor(n):.3f})",
            fontsize=9,
        )
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"D = c/√F on free space, N = {n}, t = {t_end:g}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--gap-table", action="store_true")
    ap.add_argument("--figure", metavar="PATH")
    ap.add_argument("--estimation", action="store_true")
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    if args.estimation:
        estimation_table(args.seeds)
        return
    if args.figure:
        figure(args.figure)
        return
    if args.gap_table:
        gap_table()
        return
    n = args.n
    dom = obstacles_domain(16, 0.09, seed=1, resolution=64)
    box = Box.unit(2)
    field = as_field("case1", box)
    table = field.table(1024)
    dt, d_max = 0.002, 1.0
    c = np.float32(d_max * np.sqrt(dom.check_field(field)[0]) * np.sqrt(2 * dt))
    settings = {
        "law": lambda x: c / np.sqrt(table.value(x)),
        "d_max": lambda x: np.float32(d_max * np.sqrt(2 * dt)),
    }
    inner = max(3, 1_000_000 // n)
    print(f"domain: {dom!r}, blocked {100 * (1 - dom.free_fraction):.1f} %")
    print(f"N = {n}, float32, best of {args.repeats} × {inner} steps\n")
    print(
        "| setting | box step (ms) | domain step (ms) | ratio | steps meeting a wall |"
    )
    print("|---|---|---|---|---|")
    for name, scale_fn in settings.items():
        rng = np.random.default_rng(0)
        xb = box.sample_uniform(rng, n).astype(np.float32)
        xd = dom.sample_uniform(rng, n).astype(np.float32)
        sb = make_step(box, xb, rng, scale_fn)
        sd = make_step(dom, xd, rng, scale_fn)
        for _ in range(20):  # burn in: the swarm spreads into its own law
            sb()
            sd()
        tb, td = [], []
        for _ in range(args.repeats):  # interleaved, so both see the same load
            tb.append(_best(sb, 1, inner))
            td.append(_best(sd, 1, inner))
        before = xd.copy()
        sc = np.broadcast_to(scale_fn(xd), xd.shape[:1])[:, None]
        z = rng.standard_normal(xd.shape).astype(np.float32) * sc
        free_end = before + z
        end = dom.reflect_segment(before, free_end)
        hit = float(np.mean(np.any(end != free_end, axis=1)))
        b, d = min(tb) * 1e3, min(td) * 1e3
        print(f"| {name} | {b:.2f} | {d:.2f} | {d / b:.2f} | {100 * hit:.1f} % |")


if __name__ == "__main__":
    main()
