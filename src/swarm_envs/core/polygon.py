"""Polygonal domains in 2-D: an outer boundary with polygonal holes (obstacles).

Reflection is exact on the segments: a path is followed from wall to wall, each bounce
found by intersecting the remaining straight path with every edge (vectorised over the
agents near a wall and the edges), and the remaining displacement is mirrored in the
edge's line. A path only meets an edge when it leaves the free side of it, so after a
bounce the same edge is never hit again at distance zero, and a corner is two bounces
in turn. Agents far from every edge skip the search: a raster of cells that no edge
touches, queried through a summed-area table, proves their straight step hits nothing.

Cell volumes (for metrics and the mean field) come from a fine rasterisation of the
polygon (cell free if its centre is free), which is exact only in the limit of a fine
raster; the area itself is exact (shoelace formula).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, BoxBounded
from swarm_envs.core.free_grid import FreeCellGrid, free_fractions
from swarm_envs.core.occupancy import _rejection_gaussian, check_field_on

__all__ = ["PolygonDomain"]

_MAX_ITER = 10_000_000
_CHUNK = 1 << 21  # agent × edge pairs per vectorised block (memory bound)


def _signed_area(v: NDArray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _as_ring(v: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(v, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
        raise ValueError(
            f"{name} must be an array of ≥ 3 vertices (k, 2), got {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} has NaN or inf vertices")
    if np.array_equal(arr[0], arr[-1]):
        arr = arr[:-1]  # a closed ring given with its first vertex repeated
    seg = np.roll(arr, -1, axis=0) - arr
    zero = np.flatnonzero((seg**2).sum(-1) == 0)
    if zero.size:
        raise ValueError(f"{name} repeats vertex {zero[0]} ({arr[zero[0]].tolist()})")
    if arr.shape[0] < 3:
        raise ValueError(f"{name} needs ≥ 3 distinct vertices, got {arr.shape[0]}")
    return arr


def _cross(ax: NDArray, ay: NDArray, bx: NDArray, by: NDArray) -> NDArray:
    return ax * by - ay * bx


class PolygonDomain(BoxBounded):
    """A polygon with polygonal holes in the plane, with reflecting edges.

    Args:
        outer: Vertices of the outer boundary (k, 2), in order (either orientation).
        holes: Vertices of each hole (obstacle), each (k_i, 2).
        resolution: Cells per axis of the raster used for cell volumes and for the
            fast path of the reflection (the longer axis; the other in proportion).
        name: A short label.

    Raises:
        ValueError: On fewer than 3 vertices, repeated vertices, zero area, edges
            that cross or touch (self-intersecting rings, holes touching each other
            or the boundary; the message names both edges and the point), or a hole
            outside the outer boundary or inside another hole.

    Example:
        >>> square = [(0, 0), (1, 0), (1, 1), (0, 1)]
        >>> hole = [(0.4, 0.4), (0.6, 0.4), (0.5, 0.6)]
        >>> dom = PolygonDomain(square, [hole])
        >>> round(dom.volume, 6)
        0.96
    """

    def __init__(
        self,
        outer: ArrayLike,
        holes: Sequence[ArrayLike] = (),
        resolution: int = 256,
        name: str = "polygon",
    ) -> None:
        if not (isinstance(resolution, int | np.integer) and 8 <= resolution <= 4096):
            raise ValueError(
                f"resolution must be an integer in [8, 4096], got {resolution!r}"
            )
        rings = [_as_ring(outer, "outer boundary")]
        rings += [_as_ring(h, f"hole {i}") for i, h in enumerate(holes)]
        # Orientation: free space on the left of every edge (outer CCW, holes CW).
        for i, r in enumerate(rings):
            area = _signed_area(r)
            if (i == 0 and area < 0) or (i > 0 and area > 0):
                rings[i] = r[::-1].copy()
        self.rings = [r.copy() for r in rings]
        for r in self.rings:
            r.setflags(write=False)
        self.name = name
        a_list, b_list, ring_of, k_of = [], [], [], []
        for i, r in enumerate(self.rings):
            a_list.append(r)
            b_list.append(np.roll(r, -1, axis=0))
            ring_of.append(np.full(r.shape[0], i))
            k_of.append(np.arange(r.shape[0]))
        self._a = np.concatenate(a_list)
        self._b = np.concatenate(b_list)
        self._ring = np.concatenate(ring_of)
        self._k = np.concatenate(k_of)
        e = self._b - self._a
        self._e = e
        length = np.sqrt((e**2).sum(-1))
        self._n = np.stack([-e[:, 1], e[:, 0]], -1) / length[:, None]  # inward normal
        self._check_edges()
        for i, r in enumerate(self.rings):
            if _signed_area(r) == 0:
                ring = "outer boundary" if i == 0 else f"hole {i - 1}"
                raise ValueError(f"{ring} has zero area")
        self._check_holes()
        lo = self.rings[0].min(0)
        hi = self.rings[0].max(0)
        self.box = Box(lo, hi)
        self._scale = float(max(np.abs(lo).max(), np.abs(hi).max()))
        self._area = _signed_area(self.rings[0]) + sum(
            _signed_area(h) for h in self.rings[1:]
        )
        side = self.box.lengths
        self._rn = np.maximum(
            2, np.ceil(resolution * side / side.max()).astype(np.intp)
        )
        self._rh = side / self._rn
        self._build_raster()

    # -------------------------------------------------------------- checks
    def _check_edges(self) -> None:
        """Raise if two edges cross or touch (other than neighbours at their vertex)."""
        a, b, e = self._a, self._b, self._e
        m = a.shape[0]
        ring, k = self._ring, self._k
        sizes = np.bincount(ring)
        for i in range(m - 1):  # loop over edges (setup only), vectorised over pairs
            j = np.arange(i + 1, m)
            same = ring[j] == ring[i]
            nxt = same & (
                (k[j] == (k[i] + 1) % sizes[ring[i]])
                | (k[i] == (k[j] + 1) % sizes[ring[i]])
            )
            d1 = _cross(e[i, 0], e[i, 1], a[j, 0] - a[i, 0], a[j, 1] - a[i, 1])
            d2 = _cross(e[i, 0], e[i, 1], b[j, 0] - a[i, 0], b[j, 1] - a[i, 1])
            d3 = _cross(e[j, 0], e[j, 1], a[i, 0] - a[j, 0], a[i, 1] - a[j, 1])
            d4 = _cross(e[j, 0], e[j, 1], b[i, 0] - a[j, 0], b[i, 1] - a[j, 1])
            tol = 1e-12 * max(1.0, float(np.abs(a).max())) ** 2
            proper = (d1 * d2 <= tol) & (d3 * d4 <= tol)
            # Collinear pairs: overlap of the projections on edge i.
            col = (np.abs(d1) <= tol) & (np.abs(d2) <= tol)
            ei2 = float(e[i] @ e[i])
            p1 = ((a[j] - a[i]) @ e[i]) / ei2
            p2 = ((b[j] - a[i]) @ e[i]) / ei2
            overlap = np.minimum(np.maximum(p1, p2), 1) - np.maximum(
                np.minimum(p1, p2), 0
            )
            hit = np.where(col, overlap > 1e-12, proper)
            # Neighbours share a vertex: only a fold-back (collinear overlap) counts.
            hit = np.where(nxt, col & (overlap > 1e-12), hit)
            if hit.any():
                jj = int(j[np.argmax(hit)])
                raise ValueError(
                    "polygon edges must not cross or touch: edge "
                    f"{self._edge_name(i)} and edge {self._edge_name(jj)} meet "
                    "(self-intersecting ring, or a hole touching the boundary or "
                    "another hole)"
                )

    def _edge_name(self, i: int) -> str:
        r = int(self._ring[i])
        ring = "outer" if r == 0 else f"hole {r - 1}"
        return (
            f"{self._k[i]} of {ring} "
            f"({np.round(self._a[i], 4).tolist()} → {np.round(self._b[i], 4).tolist()})"
        )

    def _check_holes(self) -> None:
        for i, h in enumerate(self.rings[1:]):
            p = h[:1]
            outer = self.rings[0]
            if not _even_odd(p, outer, np.roll(outer, -1, 0))[0]:
                raise ValueError(
                    f"hole {i} ({h[0].tolist()}) lies outside the outer boundary"
                )
            for j, g in enumerate(self.rings[1:]):
                if j != i and _even_odd(p, g, np.roll(g, -1, 0))[0]:
                    raise ValueError(f"hole {i} lies inside hole {j}")

    # -------------------------------------------------------------- raster
    def _raster_centres(self) -> NDArray[np.float64]:
        axes = [
            self.box.low[a] + (np.arange(self._rn[a]) + 0.5) * self._rh[a]
            for a in range(2)
        ]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], -1)

    def _build_raster(self) -> None:
        n = self._rn
        free = self.contains(self._raster_centres()).reshape(n)
        if not free.any():
            raise ValueError(
                f"the polygon is thinner than its raster ({n.tolist()} cells)"
            )
        self._raster_free = free
        # Cells touched by an edge: dense samples along every edge (spacing < a cell),
        # then one cell of dilation, so every cell an edge passes through is marked.
        touched = np.zeros(n, dtype=bool)
        step = 0.5 * float(self._rh.min())
        for a, e in zip(self._a, self._e):  # edges (setup only)
            k = int(np.ceil(np.sqrt(e @ e) / step)) + 1
            pts = a + np.linspace(0, 1, k)[:, None] * e
            c = self._raster_cells(pts)
            touched[c[:, 0], c[:, 1]] = True
        from scipy import ndimage

        touched = ndimage.binary_dilation(touched, structure=np.ones((3, 3), bool))
        clear = free & ~touched
        sat = (~clear).astype(np.int32).cumsum(0).cumsum(1)
        self._sat = np.pad(sat, [(1, 0), (1, 0)]).ravel()
        self._sat_w = int(n[1] + 1)
        c = self._raster_centres()[free.ravel()]
        mid = self.box.center
        self._center = (
            mid.copy()
            if bool(self.contains(mid))
            else c[np.argmin(((c - mid) ** 2).sum(-1))]
        )
        self._center.setflags(write=False)

    def _raster_cells(self, x: NDArray) -> NDArray[np.intp]:
        t = (np.asarray(x, dtype=np.float64) - self.box.low) / self._rh
        c = np.floor(t).astype(np.intp)
        np.clip(c, 0, self._rn - 1, out=c)
        return c

    # ---------------------------------------------------------- properties
    @property
    def volume(self) -> float:
        """Exact area of the free space (outer minus holes)."""
        return float(self._area)

    @property
    def center(self) -> NDArray[np.float64]:
        """A free point: the box centre if free, else the nearest free raster cell."""
        return self._center

    @property
    def n_edges(self) -> int:
        """Number of edges (outer and holes)."""
        return int(self._a.shape[0])

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, PolygonDomain)
            and len(self.rings) == len(other.rings)
            and all(np.array_equal(r, s) for r, s in zip(self.rings, other.rings))
            and np.array_equal(self._rn, other._rn)
        )

    def __hash__(self) -> int:
        return hash(tuple(r.tobytes() for r in self.rings))

    def __repr__(self) -> str:
        return (
            f"PolygonDomain({self.name!r}, {self.rings[0].shape[0]} outer vertices, "
            f"{len(self.rings) - 1} holes)"
        )

    def check_points(self, x: ArrayLike, name: str = "positions") -> NDArray:
        """Return ``x`` as a float array of shape (..., 2), or raise ``ValueError``."""
        return self.box.check_points(x, name)

    def contains(self, x: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point lies in the free space (even–odd rule over all edges)."""
        arr = np.asarray(x, dtype=np.float64)
        flat = arr.reshape(-1, 2)
        out = _even_odd(flat, self._a, self._b)
        return out.reshape(arr.shape[:-1])

    def check_field(self, field: object) -> tuple[float, NDArray, float]:
        """Min, argmin and max of a field over the free space, or ``ValueError``.

        The field is checked at the free raster cell centres and the vertices.
        """
        pts = np.concatenate(
            [self._raster_centres()[self._raster_free.ravel()], *self.rings]
        )
        return check_field_on(self, field, pts)

    # ---------------------------------------------------------- reflection
    def reflect_segment(
        self,
        start: ArrayLike,
        end: ArrayLike,
        out: NDArray | None = None,
        max_bounces: int | None = None,
    ) -> NDArray:
        """End of the specularly reflected straight path from ``start`` towards ``end``.

        Exact on the segments for any step length. An end that rounds onto the
        blocked side of an edge in the dtype of ``out`` (within a few units in the
        last place of it) is rejected and the agent stays at ``start``.

        Args:
            start: Positions before the step (..., 2), in the free space.
            end: Unconstrained end positions (..., 2).
            out: Array for the result (may be ``end``); a copy of ``end`` if None.
            max_bounces: Only for tests of approximate schemes: after this many
                reflections a path stops at the next edge it meets. None (exact).

        Returns:
            The reflected end positions, same shape and dtype as ``out``.
        """
        out, s, e = self._segment_arrays(start, end, out)
        c0 = self._raster_cells(s)
        c1 = self._raster_cells(e)
        inside = self.box.contains(e)
        lo = np.minimum(c0, c1)
        hi = np.maximum(c0, c1) + 1
        w = self._sat_w
        sat = self._sat
        blocked = (
            sat[hi[:, 0] * w + hi[:, 1]]
            - sat[lo[:, 0] * w + hi[:, 1]]
            - sat[hi[:, 0] * w + lo[:, 1]]
            + sat[lo[:, 0] * w + lo[:, 1]]
        )
        slow = np.flatnonzero(~inside | (blocked != 0))
        if slow.size:
            p = s[slow].astype(np.float64)
            r = e[slow].astype(np.float64) - p
            res = self._march(p, r, max_bounces).astype(out.dtype)
            ok = self.contains(res)
            if not ok.all():
                res[~ok] = s[slow][~ok]
            e[slow] = res
            if not np.shares_memory(e, out):
                out[...] = e.reshape(out.shape)
        return out

    def _first_hit(self, p: NDArray, r: NDArray) -> tuple[NDArray, NDArray]:
        """Smallest t ∈ [0, 1] at which p + t r leaves the free side of an edge."""
        m = p.shape[0]
        t_best = np.full(m, np.inf)
        j_best = np.zeros(m, dtype=np.intp)
        ax, ay = self._a[:, 0], self._a[:, 1]
        ex, ey = self._e[:, 0], self._e[:, 1]
        nx, ny = self._n[:, 0], self._n[:, 1]
        tol = 1e-12
        rows = max(1, _CHUNK // max(1, self.n_edges))
        for s0 in range(0, m, rows):
            sl = slice(s0, s0 + rows)
            px, py = p[sl, :1], p[sl, 1:]
            rx, ry = r[sl, :1], r[sl, 1:]
            out_ = rx * nx + ry * ny < 0
            den = rx * ey - ry * ex
            wx = ax - px
            wy = ay - py
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (wx * ey - wy * ex) / den
                u = (wx * ry - wy * rx) / den
            ok = out_ & (t >= -tol) & (t <= 1.0) & (u >= -tol) & (u <= 1.0 + tol)
            t = np.where(ok, t, np.inf)
            j = np.argmin(t, axis=1)
            t_best[sl] = t[np.arange(j.size), j]
            j_best[sl] = j
        return np.maximum(t_best, 0.0), j_best

    def _march(self, p: NDArray, r: NDArray, max_bounces: int | None) -> NDArray:
        res = np.empty_like(p)
        idx = np.arange(p.shape[0])
        bounces = np.zeros(p.shape[0], dtype=np.int64)
        for _ in range(_MAX_ITER):
            if idx.size == 0:
                return res
            pp, rr = p[idx], r[idx]
            t, j = self._first_hit(pp, rr)
            done = ~np.isfinite(t)
            res[idx[done]] = pp[done] + rr[done]
            go = ~done
            idx, pp, rr, t, j = idx[go], pp[go], rr[go], t[go], j[go]
            q = pp + t[:, None] * rr
            if max_bounces is not None:
                stop = bounces[idx] >= max_bounces
                res[idx[stop]] = q[stop]
                keep = ~stop
                idx, q, rr, t, j = idx[keep], q[keep], rr[keep], t[keep], j[keep]
                bounces[idx] += 1
            rr = rr * (1.0 - t)[:, None]
            n = self._n[j]
            rr -= 2.0 * (rr * n).sum(-1, keepdims=True) * n
            p[idx] = q
            r[idx] = rr
        raise RuntimeError("reflection did not finish (bounce guard reached)")

    # ------------------------------------------------------------ sampling
    def sample_uniform(
        self, rng: np.random.Generator, shape: Sequence[int] | int
    ) -> NDArray[np.float64]:
        """Uniform points in the free space by rejection from the bounding box."""
        shape = (shape,) if isinstance(shape, int | np.integer) else tuple(shape)
        n = int(np.prod(shape)) if shape else 1
        x = self.box.sample_uniform(rng, n)
        bad = ~self.contains(x)
        while bad.any():
            x[bad] = self.box.sample_uniform(rng, int(bad.sum()))
            bad = ~self.contains(x)
        return x.reshape(*shape, 2)

    def sample_gaussian(
        self,
        rng: np.random.Generator,
        shape: Sequence[int] | int,
        mean: ArrayLike | None = None,
        std: float | ArrayLike = 0.1,
    ) -> NDArray[np.float64]:
        """Gaussian points truncated to the free space, by vectorised rejection.

        Raises:
            ValueError: If ``std`` is not positive, ``mean`` is not free, or the
                rejection cannot place every agent.
        """
        return _rejection_gaussian(self, rng, shape, mean, std)

    # --------------------------------------------------------------- grids
    def free_fractions(
        self, shape: Sequence[int]
    ) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
        """Free volume and open face fractions of a cell grid, from the raster."""
        return free_fractions(self._raster_free, self.box, shape)

    def grid(self, shape: int | Sequence[int]) -> FreeCellGrid:
        """A regular cell grid over the bounding box that knows each cell's free part."""
        return FreeCellGrid(self, shape)


def _even_odd(p: NDArray, a: NDArray, b: NDArray) -> NDArray[np.bool_]:
    """Even–odd point-in-polygon test of points (n, 2) against edges a → b (E, 2)."""
    n = p.shape[0]
    out = np.zeros(n, dtype=bool)
    rows = max(1, _CHUNK // max(1, a.shape[0]))
    ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    for s0 in range(0, n, rows):
        px, py = p[s0 : s0 + rows, :1], p[s0 : s0 + rows, 1:]
        cond = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = ax + (py - ay) * (bx - ax) / (by - ay)
        cross = cond & (px < xint)
        out[s0 : s0 + rows] = (cross.sum(1) % 2) == 1
    return out
