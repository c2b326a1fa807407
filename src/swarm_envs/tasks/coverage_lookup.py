"""The coverage task's cell lookup: each agent's table cell and metric cell, and counts.

After every move the task needs, for each agent, its cell of the field's lookup
table (observations, gradients) and its cell of the metric grid (the counts per
cell, the difference rewards). :class:`CellLookup` computes both with
``CellGrid.cell_index``'s float32 arithmetic, and the counts with ``bincount``.

On a cube at the origin whose table and metric grids scale positions by powers of
two (exact in floating point), with metric cells unions of table cells (the
defaults), one integer coordinate per axis gives both indices: the metric cell is
the table cell shifted right, the same integers ``cell_index`` gives
(``tests/test_fast_paths.py`` compares them at cell edges and walls).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["CellLookup"]


def _power_of_two(v: float) -> bool:
    return v > 0 and math.frexp(v)[0] == 0.5


class CellLookup:
    """Table cells, flat metric cells and counts per metric cell of B swarms.

    Args:
        table_grid: The field table's grid (a ``CellGrid`` over the box).
        metric_grid: The metric's grid (``cell_index`` of points).
        is_box: Whether the domain is a box (the grids then share it).
        n_swarms: B.
        n_agents: N.
    """

    def __init__(
        self,
        table_grid: Any,
        metric_grid: Any,
        is_box: bool,
        n_swarms: int,
        n_agents: int,
    ) -> None:
        self.table_grid, self.metric_grid = table_grid, metric_grid
        self.n_swarms, self.n_agents = n_swarms, n_agents
        self.n_cells = int(np.prod(metric_grid.shape))
        total = n_swarms * n_agents
        # Swarm b's cells are b·nc … b·nc + nc − 1 of the flat (B, nc) histogram.
        self._offsets = (np.arange(n_swarms, dtype=np.intp) * self.n_cells)[:, None]
        box = table_grid.box
        res, cells = table_grid.shape, metric_grid.shape
        length = float(box.lengths[0])
        self.aligned = (
            is_box
            and len(set(res)) == 1
            and len(set(cells)) == 1
            and bool(np.all(box.lengths == length))
            and bool(np.all(box.low == 0))
            and res[0] % cells[0] == 0
            and _power_of_two(res[0] / length)
            and _power_of_two(cells[0] / length)
        )
        if not self.aligned:
            return
        ratio = res[0] // cells[0]  # (a power of two: both scales are)
        self._shift = ratio.bit_length() - 1
        self._scale = np.float32(res[0] / length)
        self._top = np.float32(res[0] - 1)
        self._res = np.intp(res[0])
        self._m = np.intp(cells[0])
        self._t = np.empty(total, dtype=np.float32)
        self._axis = np.empty(total, dtype=np.intp)

    def __call__(
        self, x: NDArray[np.float32]
    ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
        """The cells of positions x (B, N, d) inside the box.

        Returns:
            (table cells (B, N), metric cells (B, N) of the flat (B, n_cells)
            histogram, i.e. with swarm b's offset b·n_cells, counts (B·n_cells,)).
        """
        b = x.shape[0]
        if not self.aligned:
            tidx = self.table_grid.cell_index(x)
            cells = self.metric_grid.cell_index(x)
            flat = cells if b == 1 else cells + self._offsets
        else:
            tidx, flat = self._aligned_cells(x)
        counts = np.bincount(flat.ravel(), minlength=b * self.n_cells)
        return tidx, flat, counts

    def _aligned_cells(self, x: NDArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Both cells from one integer coordinate per axis (see the module docstring).

        ``cell_index``'s float32 arithmetic per axis: scale, clip at the upper
        wall, truncate (the points are inside the box, so never below 0).
        """
        b, n, d = x.shape
        total = b * n
        t, ia = self._t, self._axis
        tid = np.empty(total, dtype=np.intp)
        cel = np.empty(total, dtype=np.intp)
        for a in range(d):
            np.multiply(x[..., a].reshape(total), self._scale, out=t)
            np.minimum(t, self._top, out=t)
            dst = tid if a == 0 else ia
            np.copyto(dst, t, casting="unsafe")  # (astype's truncation)
            if a:
                tid *= self._res
                tid += ia
                cel *= self._m
            np.right_shift(dst, self._shift, out=cel if a == 0 else ia)
            if a:
                cel += ia
        flat = cel.reshape(b, n)
        if b > 1:
            flat += self._offsets
        return tid.reshape(b, n), flat
