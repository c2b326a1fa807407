"""Core step cost against the cost of drawing its normal numbers, side by side.

Run: ``.venv/bin/python benchmarks/bench_core.py`` (or ``make bench``);
``--n``/``--swarms`` pick the sizes, ``--threads`` the thread counts compared.

For each (B, N) the script times, in one process and interleaved round by round
(so drift in the machine's load hits every row alike), best of ``--rounds``:

* ``normals``: ``rng.standard_normal(out=buf)`` for the (B, N, 2) float32 noise;
* ``single``: ``Swarm.step`` with ``streams="single"`` (the v0 stream and
  arithmetic) on per-agent controls D (B, N) and H (B, N) (H = 0.1: switching on),
  k = 1, no drift, validation off, as the env calls it;
* ``chunked T=t``: the same step with ``streams="chunked"`` on t threads (the
  per-chunk SFC64 streams, mirror reflection, exponential switching draws);
* ``H = 0``: chunked on one thread with every rate 0 (the diffusion law's switching
  column): no switching draws at all;
* ``+drift``: chunked on the largest thread count with a drift array as well.

It prints wall and process-CPU ms per step, agent-steps/s and the ratios to
``normals`` for every path, and the wall speed-up of the largest thread count over
one thread. On a machine shared with other jobs the CPU-time ratios of the
one-thread paths are the robust figures; the thread speed-up needs idle cores.

With several ``--swarms`` (e.g. ``--swarms 1 32 --n 300000``) it also prints, per
N and path, the agent-steps/s of B swarms against those of one swarm (the
batching target: B = 32 × 3·10⁵ within 1.3× of B = 1). ``--paths`` limits the
paths timed (big batches: ``--paths normals "chunked T=1" "chunked T=2"``).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from swarm_envs.core import Box, Swarm


def _time(fn: Callable[[], object], inner: int) -> tuple[float, float]:
    """Wall and process CPU seconds per call."""
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(inner):
        fn()
    return (time.perf_counter() - t0) / inner, (time.process_time() - c0) / inner


def bench(
    b: int,
    n: int,
    threads: list[int],
    rounds: int = 7,
    only: list[str] | None = None,
) -> dict[str, tuple[float, float]]:
    """Best wall and CPU seconds per step of each path, B swarms of N agents, 2-D."""
    box = Box.unit(2)
    rng = np.random.default_rng(0)
    x0 = box.sample_uniform(rng, (b, n))
    d = (0.02 + 0.05 * rng.random((b, n))).astype(np.float32)
    h = np.full((b, n), 0.1, np.float32)
    zero = np.zeros((b, n), np.float32)
    v = rng.normal(size=(b, n, 2)).astype(np.float32)
    dt = 2e-3
    noise = np.empty((b, n, 2), np.float32)
    swarms = {}
    if only is None or "single" in only:
        swarms["single"] = Swarm(box, x0, dtype=np.float32)
    for t in threads:
        swarms[f"chunked T={t}"] = Swarm(
            box, x0, dtype=np.float32, streams="chunked", threads=t
        )
    paths: dict[str, Callable[[], object]] = {
        "normals": lambda: rng.standard_normal(dtype=np.float32, out=noise)
    }
    for name, sw in swarms.items():
        paths[name] = lambda sw=sw: sw.step(rng, dt, d, None, h, 1.0, check=False)
    one = swarms[f"chunked T={min(threads)}"]
    paths[f"H = 0, chunked T={min(threads)}"] = lambda: one.step(
        rng, dt, d, None, zero, 1.0, check=False
    )
    top = swarms[f"chunked T={max(threads)}"]
    paths["+drift"] = lambda: top.step(rng, dt, d, v, h, 1.0, check=False)
    paths[f"H = 0, chunked T={max(threads)}"] = lambda: top.step(
        rng, dt, d, None, zero, 1.0, check=False
    )
    if only is not None:
        paths = {k: v for k, v in paths.items() if k in only}
    inner = max(3, 1_000_000 // (b * n))
    wall = dict.fromkeys(paths, np.inf)
    cpu = dict.fromkeys(paths, np.inf)
    for _ in range(rounds):
        for name, fn in paths.items():
            w, c = _time(fn, inner)
            wall[name] = min(wall[name], w)
            cpu[name] = min(cpu[name], c)
    return {name: (wall[name], cpu[name]) for name in paths}


def main() -> None:
    """Print the benchmark table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="*", default=[3000, 100_000, 1_000_000])
    ap.add_argument("--swarms", type=int, nargs="*", default=[1])
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--paths", nargs="*", default=None, help="paths to time")
    args = ap.parse_args()
    print("2-D, float32, per-agent D and H (switching on), k = 1, no validation\n")
    print(
        "| B × N | path | wall ms / step | agent-steps / s | × normals (wall) |"
        " CPU ms / step | × normals (CPU) |"
    )
    print("|---|---|---|---|---|---|---|")
    t_lo, t_hi = f"chunked T={min(args.threads)}", f"chunked T={max(args.threads)}"
    results: dict[tuple[int, int], dict[str, tuple[float, float]]] = {}
    for b in args.swarms:
        for n in args.n:
            r = results[b, n] = bench(b, n, args.threads, args.rounds, args.paths)
            w0, c0 = r["normals"]
            for name, (w, c) in r.items():
                print(
                    f"| {b} × {n:,} | {name} | {1e3 * w:.3f} | {b * n / w:.3g} | "
                    f"{w / w0:.2f} | {1e3 * c:.3f} | {c / c0:.2f} |"
                )
            if t_lo in r and t_hi in r:
                print(
                    f"| {b} × {n:,} | wall speed-up {t_hi} / {t_lo} | | "
                    f"{r[t_lo][0] / r[t_hi][0]:.2f}× | | | |",
                    flush=True,
                )
    if len(args.swarms) > 1:
        print("\n| B × N | path | agent-steps/s of B swarms / of 1 swarm (wall) |")
        print("|---|---|---|")
        for b in args.swarms:
            for n in args.n:
                if b == 1 or (1, n) not in results:
                    continue
                for name, (w, _) in results[b, n].items():
                    one = results[1, n][name][0]
                    print(f"| {b} × {n:,} | {name} | {(b * n / w) / (n / one):.2f} |")


if __name__ == "__main__":
    main()
