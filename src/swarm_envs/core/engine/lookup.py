"""The engine's cell lookup (reference numpy; its numba twin is ``kernels.cell_axis``).

See :class:`swarm_envs.core.engine.model.Lookup` for the grids and the arithmetic.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.engine.model import Lookup

__all__ = ["grid_lookup", "locate"]


def grid_lookup(
    table_grid: Any,
    metric_grid: Any,
    values: NDArray[np.float32] | None = None,
) -> Lookup:
    """A :class:`Lookup` of two regular grids over boxes.

    Args:
        table_grid: The observation table's grid (``box.low``, ``box.lengths``,
            ``shape``), e.g. a :class:`~swarm_envs.core.CellGrid`.
        metric_grid: The metric's grid (the same attributes).
        values: Table values gathered per agent (the field observation), flat
            C-ordered over ``table_grid``; None to gather nothing.
    """

    # (fresh writable arrays throughout: the fast twin is then compiled for one
    # set of argument types, whatever the grids' arrays were)
    def axes(g: Any) -> tuple[NDArray, NDArray, NDArray]:
        shape = np.array(g.shape, dtype=np.int64)
        low = np.array(g.box.low, dtype=np.float64)
        inv = shape / np.array(g.box.lengths, dtype=np.float64)
        return low, inv, shape

    t_low, t_inv, t_shape = axes(table_grid)
    m_low, m_inv, m_shape = axes(metric_grid)
    gather = values is not None
    vals = (
        np.array(values, dtype=np.float32).reshape(-1)
        if values is not None
        else np.zeros(1, dtype=np.float32)
    )
    return Lookup(
        t_low, t_inv, t_shape, vals, gather, m_low, m_inv, m_shape, int(m_shape.prod())
    )


def _flat_cells(
    x: NDArray[np.float32], low: NDArray, inv: NDArray, shape: NDArray
) -> NDArray[np.int64]:
    flat = np.zeros(x.shape[0], dtype=np.int64)
    for a in range(x.shape[1]):  # axes (≤ 3), not agents
        c = ((x[:, a].astype(np.float64) - low[a]) * inv[a]).astype(np.int64)
        np.clip(c, 0, int(shape[a] - 1), out=c)
        flat *= shape[a]
        flat += c
    return flat


def locate(
    x: NDArray[np.float32], lookup: Lookup, n_agents: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float32] | None]:
    """Table cells, metric cells and counts of positions ``x`` (B·N, d).

    Returns:
        ``(cells, counts, gathered)``: cells (2, B·N) (table cell, and metric
        cell of the flat (B · cells) histogram: swarm b's cells are b · cells …),
        counts (B, cells) int64 per swarm, and the gathered table values (B·N,)
        float32 (None without ``gather``).
    """
    total = x.shape[0]
    cells = np.empty((2, total), dtype=np.int64)
    cells[0] = _flat_cells(x, lookup.table_low, lookup.table_inv, lookup.table_shape)
    nc = lookup.n_cells
    b = total // n_agents
    swarm = np.repeat(np.arange(b, dtype=np.int64) * nc, n_agents)
    metric = _flat_cells(x, lookup.metric_low, lookup.metric_inv, lookup.metric_shape)
    cells[1] = metric + swarm  # (the cell of the flat (B · cells) histogram)
    counts = np.bincount(cells[1], minlength=b * nc).reshape(b, nc)
    gathered = lookup.values[cells[0]] if lookup.gather else None
    return cells, counts.astype(np.int64, copy=False), gathered
