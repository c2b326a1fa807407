"""Specular walls of a box, and of other domains, as the engine's models use them.

Reference (numpy) versions; ``swarm_envs.core.engine.kernels`` has their scalar
numba twins, written with the same operations in the same order, so that both give
the same bits.

A move is computed in float64 from the float32 position, reflected there and
rounded to float32 once:

* a coordinate below the low wall is mirrored about it, ``(lo + lo) − y``, then one
  above the high wall about that, ``(hi + hi) − y``; that is the specular
  reflection of any path crossing at most one wall per axis;
* a coordinate still outside (a move longer than the box) is folded exactly:
  ``t = y − lo`` taken modulo ``2L`` by ``t − floor(t / 2L) · 2L`` and mirrored on
  the upper half;
* the float32 result is clamped to the box's float32 corners (the rounding of a
  point a few ulp inside a wall could otherwise leave it).

Other domains (occupancy arrays, polygons) reflect the straight path with their own
``reflect_segment(start, end, out=)``, which keeps ends in the free space in the
dtype of ``out``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.engine.model import BoxWalls

__all__ = ["reflect_box", "reflect_segments"]


def reflect_box(
    y: NDArray[np.float64], walls: BoxWalls, axis: int
) -> NDArray[np.float32]:
    """Reflect unfolded float64 coordinates ``y`` of one axis into the box (float32)."""
    lo = walls.low[axis]
    hi = walls.high[axis]
    y = np.where(y < lo, (lo + lo) - y, y)
    y = np.where(y > hi, (hi + hi) - y, y)
    out = (y < lo) | (y > hi)
    if out.any():
        span = hi - lo
        period = span + span
        t = y[out] - lo
        t = t - np.floor(t / period) * period
        t = np.where(t > span, period - t, t)
        y[out] = lo + t
    r = y.astype(np.float32)
    np.clip(r, walls.low32[axis], walls.high32[axis], out=r)
    return r


def reflect_segments(
    domain: Any,
    start: NDArray[np.float32],
    end: NDArray[np.float64],
) -> NDArray[np.float32]:
    """End points (n, d) float32 of the straight moves ``start → end``, reflected."""
    out = np.empty(end.shape, dtype=np.float32)
    if end.shape[0]:
        domain.reflect_segment(start, end, out=out)
    return out
