"""Cost of the engine's normal numbers: ns per float32 normal, three ways.

Run: ``.venv/bin/python benchmarks/bench_streams.py`` (``--n``, ``--rounds``).

* ``numba, philox per agent``: a compiled loop filling ``n`` normals, agents ``0 .. n/2 - 1``,
  variates 0 and 1 of each agent from its one head block
  (``streams_numba.philox4x32`` + ``streams_numba.normal``), as a model kernel
  draws them;
* ``numpy reference``: ``streams.normals`` for the same (agent, variate) pairs
  (the path used where numba is absent);
* ``numpy Generator``: ``np.random.default_rng(0).standard_normal(n,
  dtype=np.float32)`` (numpy's own float32 ziggurat on PCG64), for scale.

Each figure is the best of ``--rounds`` timings, in one process, interleaved.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from swarm_envs.core.engine import streams

try:
    import numba

    from swarm_envs.core.engine import streams_numba
except ImportError:  # numba absent: the numba row is skipped
    numba = None
    streams_numba = None


def _numba_fill() -> tuple[Callable[..., None], Callable[..., None]] | None:
    if numba is None or streams_numba is None:
        return None
    philox = streams_numba.philox4x32
    normal = streams_numba.normal

    @numba.njit(nogil=True)
    def fill(out, k0, k1, swarm, step, ki, wi, fi):
        n_agents = out.size // 2
        c1 = np.uint32(step)
        c3 = np.uint32(swarm)
        for i in range(n_agents):
            w0, w1, _w2, _w3 = philox(np.uint32(i), c1, np.uint32(0), c3, k0, k1)
            out[2 * i] = normal(w0, k0, k1, swarm, i, step, 0, ki, wi, fi)
            out[2 * i + 1] = normal(w1, k0, k1, swarm, i, step, 1, ki, wi, fi)

    head_blocks = streams_numba.head_blocks

    @numba.njit(nogil=True)
    def fill_batched(out, blocks, k0, k1, swarm, step, ki, wi, fi):
        head_blocks(blocks, k0, k1, swarm, 0, step, 0)
        for i in range(out.size // 2):
            out[2 * i] = normal(blocks[0, i], k0, k1, swarm, i, step, 0, ki, wi, fi)
            out[2 * i + 1] = normal(blocks[1, i], k0, k1, swarm, i, step, 1, ki, wi, fi)

    return fill, fill_batched


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200_000, help="normals per call")
    parser.add_argument("--rounds", type=int, default=15, help="timings per path")
    args = parser.parse_args()
    n = args.n - args.n % 2
    key = streams.draw_key(np.random.default_rng(12345))
    k0, k1 = np.uint32(key[0]), np.uint32(key[1])
    ki, wi, fi = streams.ZIG_KI, streams.ZIG_WI, streams.ZIG_FI
    agents = np.repeat(np.arange(n // 2, dtype=np.int64), 2)
    variates = np.tile(np.arange(2, dtype=np.int64), n // 2)
    rng = np.random.default_rng(0)
    out = np.empty(n, dtype=np.float32)
    paths: dict[str, Callable[[], object]] = {}
    fills = _numba_fill()
    if fills is not None:
        fill, fill_batched = fills
        blocks = np.empty((4, n // 2), dtype=np.uint32)
        ref = streams.normals(key, 0, agents, 0, variates)
        for check in (
            lambda: fill(out, k0, k1, 0, 0, ki, wi, fi),
            lambda: fill_batched(out, blocks, k0, k1, 0, 0, ki, wi, fi),
        ):
            out[:] = np.nan
            check()  # compiles
            if not np.array_equal(out.view(np.uint32), ref.view(np.uint32)):
                raise SystemExit("numba and numpy streams differ")
        paths["numba, philox per agent"] = lambda: fill(out, k0, k1, 0, 1, ki, wi, fi)
        paths["numba, head_blocks then normals"] = lambda: fill_batched(
            out, blocks, k0, k1, 0, 1, ki, wi, fi
        )
    paths["numpy reference (streams.normals)"] = lambda: streams.normals(
        key, 0, agents, 1, variates
    )
    paths["numpy Generator.standard_normal f32"] = lambda: rng.standard_normal(
        n, dtype=np.float32
    )
    best = dict.fromkeys(paths, float("inf"))
    for _ in range(args.rounds):
        for name, fn in paths.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    print(f"n = {n} float32 normals, best of {args.rounds}")
    print(f"{'path':40s} {'ns/normal':>10s}")
    for name, t in best.items():
        print(f"{name:40s} {t / n * 1e9:10.2f}")


if __name__ == "__main__":
    main()
