"""The numba twin of :func:`swarm_envs.core.engine.neighbours.search_reference`.

Cell lists: one counting sort of every swarm's agents into cells of side ≥ r
(:func:`build_cells`), then each agent scans the 3^d cells around its own
(:func:`search_range`, compiled without the GIL, run in parts on threads). The
same float64 arithmetic as the reference pair by pair; sums are fixed-point
integers, so their order does not matter (see the reference's module).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

__all__ = ["Args", "build_cells", "search_range"]

_Q = float(1 << 32)
#: Adding and subtracting 1.5·2⁵² rounds |v| < 2⁵¹ to the nearest integer (ties to
#: even) in float64 arithmetic, branch-free (it vectorises; floor does not here).
_M = 6755399441055744.0


class Args(NamedTuple):
    """The twin's arguments (flat over the B·N agents)."""

    x: np.ndarray  # (B·N, d) float32
    n_agents: int
    low: np.ndarray  # (d,) float64
    side: np.ndarray  # (d,) float64
    per_axis: np.ndarray  # (d,) int64
    order: np.ndarray  # (B·N,) int64: agents sorted by (swarm, cell)
    start: np.ndarray  # (B·cells + 1,) int64
    xs: np.ndarray  # (3, B·N) float64: the positions in cell order, axis by axis
    radius: float
    sums: bool
    k: int
    counts: np.ndarray
    ksum: np.ndarray
    gsum: np.ndarray
    nearest: np.ndarray
    offsets: np.ndarray


@numba.njit(cache=True, nogil=True)
def _cell_of(x, i, low, side, per_axis):
    d = x.shape[1]
    c = 0
    for a in range(d):
        v = math.floor((np.float64(x[i, a]) - low[a]) / side[a])
        if v < 0:
            v = 0
        elif v >= per_axis[a]:
            v = per_axis[a] - 1
        c = c * per_axis[a] + v
    return c


@numba.njit(cache=True, nogil=True)
def build_cells(x, n_agents, low, side, per_axis):
    """Counting sort of the agents by (swarm, cell): (order, start, sorted positions)."""
    total = x.shape[0]
    n_cells = 1
    for a in range(per_axis.size):
        n_cells *= per_axis[a]
    n_swarms = total // n_agents if n_agents > 0 else 0
    cell = np.empty(total, dtype=np.int64)
    start = np.zeros(n_swarms * n_cells + 1, dtype=np.int64)
    for i in range(total):
        c = (i // n_agents) * n_cells + _cell_of(x, i, low, side, per_axis)
        cell[i] = c
        start[c + 1] += 1
    for c in range(n_swarms * n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(total, dtype=np.int64)
    d = x.shape[1]
    xs = np.zeros((3, total))
    for i in range(total):  # (stable: agents in index order within a cell)
        c = cell[i]
        p = fill[c]
        order[p] = i
        for a in range(d):
            xs[a, p] = np.float64(x[i, a])
        fill[c] += 1
    return order, start, xs


@numba.njit(cache=True, nogil=True, error_model="numpy")
def search_range(a: Args, p0: int, p1: int) -> bool:
    """Agents ``order[p0 … p1]`` (in cell order): their counts, sums and k nearest."""
    x = a.x
    d = x.shape[1]
    n = a.n_agents
    r = a.radius
    r2 = r * r
    inv_r2 = 1.0 / r2
    inv_r = 1.0 / r
    k = a.k
    sums = a.sums
    per = a.per_axis
    start, order, xs = a.start, a.order, a.xs
    low, side = a.low, a.side
    count, ksum, gsum = a.counts, a.ksum, a.gsum
    nearest, offsets = a.nearest, a.offsets
    per1 = per[1] if d > 1 else 1
    per2 = per[2] if d > 2 else 1
    n_cells = per[0] * per1 * per2
    first = sums or k == 0  # (the branch-free pass: sums, or the count alone)
    lo = np.zeros(3, dtype=np.int64)
    hi = np.zeros(3, dtype=np.int64)
    bb = np.zeros(max(k, 1))  # the k best s², nearest first
    bj = np.zeros(max(k, 1), dtype=np.int64)  # their agents
    for pi in range(p0, p1):
        i = order[pi]
        base = (i // n) * n_cells
        base_agent = (i // n) * n
        for ax in range(3):
            lo[ax] = 0
            hi[ax] = 0
        for ax in range(d):
            v = math.floor((np.float64(x[i, ax]) - low[ax]) / side[ax])
            v = min(max(v, 0), per[ax] - 1)
            lo[ax] = max(v - 1, 0)
            hi[ax] = min(v + 1, per[ax] - 1)
        # (the first pass meets the agent itself in its own cell: taken back)
        cnt = np.int64(-1) if first else np.int64(0)
        ks = -np.int64(_Q)  # (its K = 1 and u = 0)
        g0 = np.int64(0)
        g1 = np.int64(0)
        g2 = np.int64(0)
        xi0 = xs[0, pi]
        xi1 = xs[1, pi]
        xi2 = xs[2, pi]
        for c0 in range(lo[0], hi[0] + 1 if first else lo[0]):
            for c1 in range(lo[1], hi[1] + 1):
                for c2 in range(lo[2], hi[2] + 1):
                    c = base + (c0 * per1 + c1) * per2 + c2
                    # Branch-free over the cell, integer sums: it vectorises.
                    # (without sums the k-nearest pass counts)
                    for p in range(start[c], start[c + 1]):
                        dx0 = xs[0, p] - xi0
                        dx1 = xs[1, p] - xi1
                        dx2 = xs[2, p] - xi2
                        s2 = dx0 * dx0
                        if d > 1:
                            s2 += dx1 * dx1
                        if d > 2:
                            s2 += dx2 * dx2
                        w = s2 < r2
                        cnt += 1 if w else 0
                        if sums:
                            tk = np.int64(((1.0 - s2 * inv_r2) * _Q + _M) - _M)
                            t0 = np.int64((dx0 * inv_r * _Q + _M) - _M)
                            ks += tk if w else 0
                            g0 += t0 if w else 0
                            if d > 1:
                                t1 = np.int64((dx1 * inv_r * _Q + _M) - _M)
                                g1 += t1 if w else 0
                            if d > 2:
                                t2 = np.int64((dx2 * inv_r * _Q + _M) - _M)
                                g2 += t2 if w else 0
        m = 0  # entries in the k-best buffer
        if k > 0:
            for c0 in range(lo[0], hi[0] + 1):
                for c1 in range(lo[1], hi[1] + 1):
                    for c2 in range(lo[2], hi[2] + 1):
                        c = base + (c0 * per1 + c1) * per2 + c2
                        for p in range(start[c], start[c + 1]):
                            dx0 = xs[0, p] - xi0
                            s2 = dx0 * dx0
                            if d > 1:
                                dx1 = xs[1, p] - xi1
                                s2 += dx1 * dx1
                            if d > 2:
                                dx2 = xs[2, p] - xi2
                                s2 += dx2 * dx2
                            if not s2 < r2 or p == pi:
                                continue
                            if not first:
                                cnt += 1
                            # insert (s2, jl) into the sorted k-best buffer
                            jl = order[p] - base_agent
                            if m < k:
                                pos = m
                                m += 1
                            elif s2 < bb[k - 1] or (s2 == bb[k - 1] and jl < bj[k - 1]):
                                pos = k - 1
                            else:
                                continue
                            while pos > 0 and (
                                bb[pos - 1] > s2
                                or (bb[pos - 1] == s2 and bj[pos - 1] > jl)
                            ):
                                bb[pos] = bb[pos - 1]
                                bj[pos] = bj[pos - 1]
                                pos -= 1
                            bb[pos] = s2
                            bj[pos] = jl
        count[i] = cnt
        if sums:
            ksum[i] = ks
            gsum[i, 0] = g0
            if d > 1:
                gsum[i, 1] = g1
            if d > 2:
                gsum[i, 2] = g2
        for q in range(m):
            nearest[i, q] = bj[q]
            j = bj[q] + base_agent
            for ax in range(d):
                xj = np.float64(x[j, ax])
                offsets[i, q, ax] = np.float32(xj - np.float64(x[i, ax]))
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def knn_range(a: Args, reach: int, p0: int, p1: int) -> bool:
    """The counts and k nearest alone (no sums) of agents ``order[p0 … p1]``.

    Cells of side ≥ r/reach, scanned over (2·reach + 1)^d cells as contiguous runs
    along the last axis (agents are sorted by cell); one comparison per candidate
    against the current k-th best decides the rare insertion (the same order,
    (s², j), as the reference).
    """
    x = a.x
    d = x.shape[1]
    n = a.n_agents
    r2 = a.radius * a.radius
    k = a.k
    per = a.per_axis
    start, order, xs = a.start, a.order, a.xs
    low, side = a.low, a.side
    count, nearest, offsets = a.counts, a.nearest, a.offsets
    per1 = per[1] if d > 1 else 1
    per2 = per[2] if d > 2 else 1
    n_cells = per[0] * per1 * per2
    lo = np.zeros(3, dtype=np.int64)
    hi = np.zeros(3, dtype=np.int64)
    bb = np.zeros(k)
    bj = np.zeros(k, dtype=np.int64)
    cs2 = np.empty(n + 1)  # (one more: the last write of a full scan)
    cp = np.empty(n + 1, dtype=np.int64)
    for pi in range(p0, p1):
        i = order[pi]
        base = (i // n) * n_cells
        base_agent = (i // n) * n
        for ax in range(3):
            lo[ax] = 0
            hi[ax] = 0
        for ax in range(d):
            v = math.floor((xs[ax, pi] - low[ax]) / side[ax])  # (= float64 x[i])
            v = min(max(v, 0), per[ax] - 1)
            lo[ax] = max(v - reach, 0)
            hi[ax] = min(v + reach, per[ax] - 1)
        for q in range(k):
            bb[q] = r2
            bj[q] = -1
        thr = r2
        m = 0  # candidates within r (and the agent itself)
        xi0 = xs[0, pi]
        xi1 = xs[1, pi]
        xi2 = xs[2, pi]
        last = d - 1
        for c0 in range(lo[0], hi[0] + 1 if d > 1 else lo[0] + 1):
            for c1 in range(lo[1], hi[1] + 1 if d > 2 else lo[1] + 1):
                if d == 1:
                    row = base
                elif d == 2:
                    row = base + c0 * per1
                else:
                    row = base + (c0 * per1 + c1) * per2
                q0 = start[row + lo[last]]
                q1 = start[row + hi[last] + 1]
                # Branch-free: every candidate is written, those within r kept.
                for p in range(q0, q1):
                    dx0 = xs[0, p] - xi0
                    s2 = dx0 * dx0
                    if d > 1:
                        dx1 = xs[1, p] - xi1
                        s2 += dx1 * dx1
                    if d > 2:
                        dx2 = xs[2, p] - xi2
                        s2 += dx2 * dx2
                    cs2[m] = s2
                    cp[m] = p
                    m += 1 if s2 < r2 else 0
        cnt = m - 1  # (the agent itself, met in its own cell)
        for c in range(m):
            s2 = cs2[c]
            if s2 <= thr:
                p = cp[c]
                if p == pi:
                    continue
                jl = order[p] - base_agent
                if s2 == bb[k - 1] and bj[k - 1] >= 0 and jl > bj[k - 1]:
                    continue
                pos = k - 1
                while pos > 0 and (
                    bb[pos - 1] > s2 or (bb[pos - 1] == s2 and bj[pos - 1] > jl)
                ):
                    bb[pos] = bb[pos - 1]
                    bj[pos] = bj[pos - 1]
                    pos -= 1
                bb[pos] = s2
                bj[pos] = jl
                thr = bb[k - 1]
        count[i] = cnt
        for q in range(k):
            if bj[q] < 0:
                break
            nearest[i, q] = bj[q]
            j = bj[q] + base_agent
            for ax in range(d):
                xj = np.float64(x[j, ax])
                offsets[i, q, ax] = np.float32(xj - xs[ax, pi])
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def knn_range_2d(a: Args, reach: int, p0: int, p1: int) -> bool:
    """:func:`knn_range` for d = 2 (scalars, no per-axis arrays: the same results)."""
    n = a.n_agents
    r2 = a.radius * a.radius
    k = a.k
    per0 = a.per_axis[0]
    per1 = a.per_axis[1]
    start, order, xs = a.start, a.order, a.xs
    low, side = a.low, a.side
    count, nearest, offsets = a.counts, a.nearest, a.offsets
    top0 = per0 - 1.0
    top1 = per1 - 1.0
    bb = np.zeros(k)
    bj = np.zeros(k, dtype=np.int64)
    bp = np.zeros(k, dtype=np.int64)  # their places in cell order (xs)
    cs2 = np.empty(n + 1)
    cp = np.empty(n + 1, dtype=np.int64)
    for pi in range(p0, p1):
        i = order[pi]
        sw = i // n
        base = sw * per0 * per1
        base_agent = sw * n
        xi0 = xs[0, pi]
        xi1 = xs[1, pi]
        v0 = min(max(math.floor((xi0 - low[0]) / side[0]), 0.0), top0)
        v1 = min(max(math.floor((xi1 - low[1]) / side[1]), 0.0), top1)
        c0lo = int(max(v0 - reach, 0.0))
        c0hi = int(min(v0 + reach, top0))
        l1 = int(max(v1 - reach, 0.0))
        h1 = int(min(v1 + reach, top1))
        m = 0
        for c0 in range(c0lo, c0hi + 1):
            row = base + c0 * per1
            for p in range(start[row + l1], start[row + h1 + 1]):
                d0 = xs[0, p] - xi0
                d1 = xs[1, p] - xi1
                s2 = d0 * d0
                s2 += d1 * d1
                cs2[m] = s2
                cp[m] = p
                m += 1 if s2 < r2 else 0
        for q in range(k):
            bb[q] = r2
            bj[q] = -1
        thr = r2
        for c in range(m):
            s2 = cs2[c]
            if s2 <= thr:
                p = cp[c]
                if p == pi:
                    continue
                jl = order[p] - base_agent
                if s2 == bb[k - 1] and bj[k - 1] >= 0 and jl > bj[k - 1]:
                    continue
                pos = k - 1
                while pos > 0 and (
                    bb[pos - 1] > s2 or (bb[pos - 1] == s2 and bj[pos - 1] > jl)
                ):
                    bb[pos] = bb[pos - 1]
                    bj[pos] = bj[pos - 1]
                    bp[pos] = bp[pos - 1]
                    pos -= 1
                bb[pos] = s2
                bj[pos] = jl
                bp[pos] = p
                thr = bb[k - 1]
        count[i] = m - 1  # (the agent itself, met in its own cell)
        for q in range(k):
            if bj[q] < 0:
                break
            nearest[i, q] = bj[q]
            p = bp[q]  # (xs holds float64(x) in cell order: no random read of x)
            offsets[i, q, 0] = np.float32(xs[0, p] - xi0)
            offsets[i, q, 1] = np.float32(xs[1, p] - xi1)
    return True
