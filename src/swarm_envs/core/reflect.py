"""Moves put back into the domain: a box's wall mirrors, and segments elsewhere.

A box reflects end points by the exact fold of :meth:`Box.reflect`; for the
chunked step :class:`Walls` does it with one mirror per wall (the same points
when no move crossed more than one wall). Any other domain (``is_box`` False)
reflects straight moves, start to end, with its ``reflect_segment``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.domain import Box

__all__ = ["Walls", "move_starts", "reflect_moves"]


def move_starts(x: NDArray, active: NDArray, all_active: bool) -> NDArray:
    """Start positions (M, d) of the agents that move (all, or the active ones)."""
    d = x.shape[-1]
    return np.array(x.reshape(-1, d)) if all_active else x[active]


def reflect_moves(
    domain: Any, x: NDArray, start: NDArray, active: NDArray, all_active: bool
) -> None:
    """Replace the moved agents' end points by the domain's reflected ones.

    Args:
        domain: A domain with ``reflect_segment(start, end, out=)``.
        x: Positions (..., d) after the free move, changed in place.
        start: The moved agents' start points, from :func:`move_starts`.
        active: Which agents moved (ignored when ``all_active``).
        all_active: Whether every agent moved.
    """
    d = x.shape[-1]
    end = np.array(x.reshape(-1, d)) if all_active else x[active]
    end = domain.reflect_segment(start, end, out=end)
    if all_active:
        x[...] = end.reshape(x.shape)
    else:
        x[active] = end


class Walls:
    """What the chunked step needs to know of a domain, computed once per swarm.

    Args:
        domain: The swarm's domain.
        dtype: The state's float dtype (the walls are kept in it).

    Attributes:
        domain: The domain.
        dtype: The dtype.
        box: Whether it is a :class:`Box` (then :meth:`reflect` mirrors).
        segments: Whether it reflects segments (``is_box`` False).
    """

    def __init__(self, domain: Any, dtype: np.dtype) -> None:
        self.domain = domain
        self.dtype = np.dtype(dtype)
        self.box = isinstance(domain, Box)
        self.segments = not getattr(domain, "is_box", True)
        if self.box:
            t = dtype.type
            self._lo = [t(v) for v in domain.low]
            self._two_lo = [t(2) * v for v in self._lo]
            self._two_hi = [t(2) * t(v) for v in domain.high]

    def reflect(self, x: NDArray, scratch: NDArray) -> None:
        """Reflect a chunk (d, m) into the box: a mirror per wall, else the exact fold.

        Each mirror (about low, then about high) is a symmetry of the exact fold
        and leaves inside points untouched (no round-off), so when every point
        ends inside the box the result is the fold; a point that crossed more
        than one wall (a move longer than the box) sends the chunk to the fold.

        Args:
            x: The chunk's positions, axis-major (d, m), changed in place.
            scratch: A work buffer of m values of the dtype.
        """
        for a in range(x.shape[0]):
            v = x[a]
            lo = self._lo[a]
            if lo == 0:
                np.abs(v, out=v)
            else:
                np.subtract(self._two_lo[a], v, out=scratch)
                np.maximum(v, scratch, out=v)
            np.subtract(self._two_hi[a], v, out=scratch)
            np.minimum(v, scratch, out=v)
            if v.min() < lo:  # a move longer than the box: the exact fold
                self.domain.reflect(x.T, out=x.T)
                return
