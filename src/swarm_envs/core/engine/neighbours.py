"""Neighbour search: the agents of each swarm within a radius r of each agent.

The engine's service for sensing (:mod:`swarm_envs.core.sensing`) and collisions
(:mod:`swarm_envs.core.engine.collisions`). For every agent i of every swarm b it
finds the other agents j of swarm b with |x_j − x_i|² < r² and returns

* ``count`` (B, N): how many there are;
* ``ksum`` (B, N) and ``gsum`` (B, N, d): Σ_j K_ij and Σ_j u_ij with the
  quadratic kernel K_ij = 1 − |x_j − x_i|²/r² and u_ij = (x_j − x_i)/r, as
  fixed-point integers (units of 2⁻³², each term rounded to the nearest integer once; K = 1 − s²·(1/r²)
  and u = dx·(1/r) in float64): integer sums do
  not depend on their order, so the results are the same bits on every backend,
  thread count and cut into parts;
* ``nearest`` (B, N, k) and ``offsets`` (B, N, k, d): the k nearest (by
  (|x_j − x_i|², j), nearest first) and x_j − x_i, padded with −1 and 0.

Every distance is computed in float64 from the float32 positions the same way
(axis by axis, (x_j − x_i)², summed in axis order), so which pairs are "within r"
is decided identically everywhere.

Two backends, the same results (``tests/test_sensing.py``):

* the numpy reference: :class:`scipy.spatial.cKDTree` per swarm (``query_pairs``
  at a radius a hair larger, then the exact float64 test above), the pairs'
  sums by ``np.add.at`` and the k nearest by one ``np.lexsort``;
* the fast twin (numba, :mod:`swarm_envs.core.engine._neighbours_numba`): cell
  lists — cells of side ≥ r over the domain's box, one counting sort per swarm
  (O(N)), then each agent scans the 3^d cells around its own, compiled without
  the GIL and run in parts on the package's thread pool
  (:func:`swarm_envs.core.parallel.run_chunks`); the k nearest without the sums
  scan cells of side ≥ r/2 instead (:data:`KNN_REACH`), 5^d of them as contiguous
  runs along the last axis.

Why cell lists and not only the tree: at the densities sensing uses (tens of
neighbours within r) the cell-list twin is 10–30× faster than
``cKDTree.query_pairs`` + the numpy sums on the same machine (measured by
``python benchmarks/bench_sensing.py --search``; ``docs/sensing.md``), and its
cost is linear in N. The tree stays as the reference: it is the well-kept
library, and it is independent of the twin it checks.

Walls do not block sensing (an agent senses every agent within r, through walls);
the estimators in :mod:`swarm_envs.core.sensing` correct for the part of the disk
outside the free space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

import swarm_envs.core.engine.backend as backend
from swarm_envs.core.parallel import run_chunks

__all__ = [
    "FIXED_POINT",
    "KNN_REACH",
    "Neighbours",
    "brute_force",
    "search",
    "search_reference",
]

#: Cells per radius of the k-nearest search without sums (side ≥ r/reach).
KNN_REACH = 2
#: Units of the fixed-point sums: a term is round(value · 2³²) (|value| ≤ 1).
FIXED_POINT = float(1 << 32)


@dataclass(frozen=True)
class Neighbours:
    """What :func:`search` returns (see the module docstring).

    Attributes:
        count: (B, N) int32, the agents within r of each agent.
        ksum: (B, N) int64, Σ K_ij in units of 2⁻³² (None when not asked).
        gsum: (B, N, d) int64, Σ u_ij in units of 2⁻³² (None when not asked).
        nearest: (B, N, k) int32, the k nearest (−1: none), or None (k = 0).
        offsets: (B, N, k, d) float32, x_j − x_i of the k nearest (0: none).
    """

    count: NDArray[np.int32]
    ksum: NDArray[np.int64] | None
    gsum: NDArray[np.int64] | None
    nearest: NDArray[np.int32] | None
    offsets: NDArray[np.float32] | None


def _check(x: ArrayLike, radius: float, k: int) -> NDArray[np.float32]:
    arr = np.asarray(x)
    if arr.ndim != 3 or arr.shape[-1] not in (1, 2, 3) or arr.dtype != np.float32:
        raise ValueError(
            f"positions must be (B, N, d) float32 with d in 1-3, got {arr.shape} "
            f"{arr.dtype}"
        )
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"sensing_radius must be > 0 and finite, got {radius!r}")
    if k < 0 or k > max(arr.shape[1] - 1, 0):
        raise ValueError(
            f"k_neighbours must be in [0, N − 1 = {arr.shape[1] - 1}], got {k}"
        )
    return np.ascontiguousarray(arr)


#: 1.5·2⁵²: (v + M) − M rounds |v| < 2⁵¹ to the nearest integer (ties to even).
_ROUND = 6755399441055744.0


def _fixed(v: NDArray[np.float64]) -> NDArray[np.int64]:
    """The fixed-point terms: v · 2³² rounded as the twin rounds it ((t + M) − M)."""
    return ((v * FIXED_POINT + _ROUND) - _ROUND).astype(np.int64)


def _pairs_within(
    xb: NDArray[np.float32], radius: float
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray]:
    """Ordered pairs (i, j), i ≠ j, with |x_j − x_i|² < r² (the exact test), s², dx."""
    from scipy.spatial import cKDTree

    tree = cKDTree(xb.astype(np.float64))
    pairs = tree.query_pairs(radius * (1 + 1e-9) + 1e-300, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(np.int64)
    j = np.concatenate([pairs[:, 1], pairs[:, 0]]).astype(np.int64)
    x64 = xb.astype(np.float64)
    dx = x64[j] - x64[i]
    s2 = np.zeros(i.size)
    for a in range(xb.shape[1]):  # axes (≤ 3), in order, as the twin
        s2 += dx[:, a] * dx[:, a]
    keep = s2 < radius * radius
    return i[keep], j[keep], s2[keep], dx[keep]


def search_reference(
    x: ArrayLike, radius: float, k: int = 0, sums: bool = True
) -> Neighbours:
    """The numpy/scipy reference of :func:`search` (a loop over swarms, not agents)."""
    xs = _check(x, radius, k)
    b, n, d = xs.shape
    r = float(radius)
    count = np.zeros((b, n), dtype=np.int32)
    ksum = np.zeros((b, n), dtype=np.int64) if sums else None
    gsum = np.zeros((b, n, d), dtype=np.int64) if sums else None
    nearest = np.full((b, n, k), -1, dtype=np.int32) if k else None
    offsets = np.zeros((b, n, k, d), dtype=np.float32) if k else None
    for s in range(b):
        i, j, s2, dx = _pairs_within(xs[s], r)
        count[s] = np.bincount(i, minlength=n)
        if sums:
            assert ksum is not None and gsum is not None
            np.add.at(ksum[s], i, _fixed(1.0 - s2 * (1.0 / (r * r))))
            u = dx * (1.0 / r)
            for a in range(d):
                np.add.at(gsum[s, :, a], i, _fixed(u[:, a]))
        if k:
            assert nearest is not None and offsets is not None
            order = np.lexsort((j, s2, i))  # by agent, then distance, then index
            i, j, dx = i[order], j[order], dx[order]
            first = np.searchsorted(i, np.arange(n))
            rank = np.arange(i.size) - first[i]
            sel = rank < k
            nearest[s, i[sel], rank[sel]] = j[sel]
            offsets[s, i[sel], rank[sel]] = dx[sel].astype(np.float32)
    return Neighbours(count, ksum, gsum, nearest, offsets)


def brute_force(
    x: ArrayLike, radius: float, k: int = 0
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """All-pairs (O(N²)) count and k nearest, for tests on small swarms."""
    xs = _check(x, radius, k)
    b, n, d = xs.shape
    x64 = xs.astype(np.float64)
    dx = x64[:, None, :, :] - x64[:, :, None, :]  # (B, i, j, d): x_j − x_i
    s2 = np.zeros((b, n, n))
    for a in range(d):
        s2 += dx[..., a] * dx[..., a]
    within = s2 < radius * radius
    within[:, np.arange(n), np.arange(n)] = False
    count = within.sum(-1).astype(np.int32)
    key = np.where(within, s2, np.inf)
    idx = np.broadcast_to(np.arange(n), (b, n, n))
    order = np.lexsort((idx, key), axis=-1)[..., :k]
    ok = np.take_along_axis(within, order, -1)
    nearest = np.where(ok, order, -1).astype(np.int32)
    return count, nearest


def search(
    x: ArrayLike,
    low: ArrayLike,
    high: ArrayLike,
    radius: float,
    k: int = 0,
    sums: bool = True,
    threads: int = 1,
) -> Neighbours:
    """Neighbours within ``radius`` of every agent of every swarm.

    Args:
        x: Positions (B, N, d) float32, inside the box [low, high].
        low: The domain box's lower corner (the cells' extent).
        high: Its upper corner.
        radius: r > 0.
        k: Nearest neighbours to list (0: none).
        sums: Whether to compute the kernel sums ``ksum`` and ``gsum``.
        threads: Threads of the fast twin (results do not depend on it).

    Returns:
        A :class:`Neighbours`; the same on both backends.

    Raises:
        ValueError: On a bad shape, radius or k.
    """
    xs = _check(x, radius, k)
    if not backend.fast_enabled():
        return search_reference(xs, radius, k, sums)
    from swarm_envs.core.engine import _neighbours_numba as fast

    b, n, d = xs.shape
    lo = np.asarray(low, dtype=np.float64).reshape(d)
    span = np.asarray(high, dtype=np.float64).reshape(d) - lo
    r = float(radius)
    # Cells of side ≥ r (so the 3^d cells around an agent hold every neighbour),
    # at most ~2 per agent on average (finer cells cost more than they save).
    # The k nearest alone scan finer cells (side ≥ r/2, 5^d of them: 2.0 × the
    # disk's area in 2-D against 2.9 × for 3^d cells of side r).
    reach = KNN_REACH if (k > 0 and not sums) else 1
    per_axis = np.maximum(1, np.floor(reach * span / r)).astype(np.int64)
    while int(per_axis.prod()) > max(64, 2 * n) and per_axis.max() > 1:
        per_axis = np.maximum(1, per_axis // 2)
    side = span / per_axis
    flat = xs.reshape(b * n, d)
    order, start, xsorted = fast.build_cells(flat, n, lo, side, per_axis)
    total = b * n
    count = np.zeros(total, dtype=np.int32)
    ksum = np.zeros(total if sums else 0, dtype=np.int64)
    gsum = np.zeros((total if sums else 0, d), dtype=np.int64)
    nearest = np.full((total, k), -1, dtype=np.int32)
    offsets = np.zeros((total, k, d), dtype=np.float32)
    args = fast.Args(
        flat,
        n,
        lo,
        side,
        per_axis,
        order,
        start,
        xsorted,
        r,
        sums,
        k,
        count,
        ksum,
        gsum,
        nearest,
        offsets,
    )
    parts, size = backend.plan_parts(total, threads, backend_chunk(total, threads))

    def part(p0: int, p1: int) -> None:
        if k > 0 and not sums and d == 2:
            fast.knn_range_2d(args, reach, p0, p1)
        elif k > 0 and not sums:
            fast.knn_range(args, reach, p0, p1)
        else:
            fast.search_range(args, p0, p1)

    if parts == 1:
        part(0, total)
    else:
        run_chunks(lambda p: part(p * size, min((p + 1) * size, total)), parts, threads)
    return Neighbours(
        count.reshape(b, n),
        ksum.reshape(b, n) if sums else None,
        gsum.reshape(b, n, d) if sums else None,
        nearest.reshape(b, n, k) if k else None,
        offsets.reshape(b, n, k, d) if k else None,
    )


def backend_chunk(total: int, threads: int) -> int:
    """Agents per part of a search: a few parts per thread (they vary in cost)."""
    return max(1024, -(-total // max(1, 4 * threads)))
