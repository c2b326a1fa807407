"""Core step cost against the cost of drawing its normal numbers, side by side.

Run: ``.venv/bin/python benchmarks/bench_core.py`` (or ``make bench``).

For each N the script times, in one process and interleaved:

* ``normals``: ``rng.standard_normal(out=buf)`` for the (N, 2) noise alone;
* ``full step``: the diffusion law D = c/sqrt(F) evaluated from a precomputed field
  table (nearest cell of a 1024² grid) at every agent, then ``Swarm.step`` with
  drift off, switching on (H = 0.1, k = 1: uniform draws and state flips), exact
  reflection, float32 state, validation on;
* ``bare step``: constant D, no switching (the floor of what a step can cost).

It prints a Markdown table of ms per step, agent-steps/s and the cost ratio
full step / normals, and the case-1 spectral gap timing on 64² cells.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarm_envs.core import Box, Swarm, as_field
from swarm_envs.policies import DiffusionLaw


def _best(fn, repeats: int, inner: int) -> float:
    """Best-of-``repeats`` mean time per call over ``inner`` calls (seconds)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t0) / inner)
    return best


def bench(n: int, dtype: type = np.float32, repeats: int = 7) -> dict[str, float]:
    """Time normals, the full law step and a bare step for N agents in 2-D."""
    box = Box.unit(2)
    field = as_field("case1", box)
    table = field.table(1024)
    law = DiffusionLaw.from_bounds(field, d_max=1.0)
    rng = np.random.default_rng(0)
    swarm = Swarm(box, box.sample_gaussian(rng, (1, n)), dtype=dtype)
    noise = np.empty((1, n, 2), dtype=dtype)
    c = np.asarray(law.c, dtype=dtype)
    dt = 1e-3
    inner = max(3, 2_000_000 // n)

    def normals() -> None:
        rng.standard_normal(dtype=dtype, out=noise)

    def full() -> None:
        f = table.value(swarm.positions)
        d = c / np.sqrt(f)
        swarm.step(rng, dt, d, switching=0.1, k=1.0)

    def bare() -> None:
        swarm.step(rng, dt, 0.05)

    t = {"normals": [], "full": [], "bare": []}
    for _ in range(repeats):  # interleave so drift in machine load hits all alike
        t["normals"].append(_best(normals, 1, inner))
        t["full"].append(_best(full, 1, inner))
        t["bare"].append(_best(bare, 1, inner))
    return {k: float(np.min(v)) for k, v in t.items()}


def main() -> None:
    """Print the benchmark table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="*", default=[3000, 100_000])
    ap.add_argument("--float64", action="store_true", help="float64 state instead")
    args = ap.parse_args()
    dtype = np.float64 if args.float64 else np.float32
    print(
        f"2-D, case-1 field, diffusion law from a 1024² table, {np.dtype(dtype).name}\n"
    )
    print(
        "| N | normals (ms) | full step (ms) | bare step (ms) | full agent-steps/s | full / normals |"
    )
    print("|---|---|---|---|---|---|")
    for n in args.n:
        r = bench(n, dtype)
        print(
            f"| {n:,} | {1e3 * r['normals']:.3f} | {1e3 * r['full']:.3f} | "
            f"{1e3 * r['bare']:.3f} | {n / r['full']:.3g} | {r['full'] / r['normals']:.2f} |"
        )
    field = as_field("case1")
    t0 = time.perf_counter()
    gap = (
        DiffusionLaw.from_bounds(field, d_max=1.0).mean_field(field, 64).spectral_gap()
    )
    dt_gap = time.perf_counter() - t0
    print(
        f"\ncase-1 spectral gap on 64² cells, D_max = 1: {gap:.4f} (computed in {dt_gap:.2f} s)"
    )


if __name__ == "__main__":
    main()
