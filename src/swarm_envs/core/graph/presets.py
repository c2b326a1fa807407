"""Graph presets: cell-grid, lattice and random geometric graphs; ``as_graph``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.graph.structure import Graph, is_networkx


# ====================================================================== presets
def cell_grid_graph(grid: CellGrid, name: str | None = None) -> Graph:
    """The lattice graph of a box's cell grid: the discretised PDE.

    Nodes are the cells in the grid's C order, at the cell centres; edges join cells
    that share a face, with weight (h_0 / h_axis)² (h_0 the smallest spacing), so a
    hop rate r at a node is the diffusivity D² = r h_0² of the finite-volume scheme.

    Args:
        grid: The cell grid (at least 2 cells in all).
        name: Label.
    """
    if not isinstance(grid, CellGrid):
        raise ValueError(f"grid must be a CellGrid, got {type(grid).__name__}")
    n = grid.n_cells
    if n < 2:
        raise ValueError(f"a graph needs at least 2 cells, got grid shape {grid.shape}")
    idx = np.arange(n).reshape(grid.shape)
    h0 = float(grid.spacing.min())
    rows, cols, vals = [], [], []
    for ax in range(grid.dim):  # loop over axes, not nodes
        lo = np.take(idx, np.arange(grid.shape[ax] - 1), axis=ax).ravel()
        hi = np.take(idx, np.arange(1, grid.shape[ax]), axis=ax).ravel()
        w = np.full(lo.size, (h0 / grid.spacing[ax]) ** 2)
        rows += [lo, hi]
        cols += [hi, lo]
        vals += [w, w]
    a = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(n, n),
    ).tocsr()
    label = name or "grid " + "x".join(map(str, grid.shape))
    return Graph(a, positions=grid.centers(), box=grid.box, grid=grid, name=label)


def free_cell_graph(grid: Any, name: str | None = None) -> Graph:
    """The cell graph of a domain's free cells (walls and obstacles removed).

    Nodes are the cells of ``grid`` (a ``domain.grid(shape)``) with free volume, at
    their centres; edges join free cells through open faces, with weight
    (h_0 / h_axis)² times the face's open fraction. On an occupancy domain whose
    array the grid matches, every cell is free or blocked and this is the lattice of
    the free cells: the graph walk with rate r_i = D_i² / h_0² is the finite-volume
    mean field of the box law restricted to the free space.

    Args:
        grid: A :class:`~swarm_envs.core.free_grid.FreeCellGrid`.
        name: Label.

    Raises:
        ValueError: If ``grid`` has no free volumes, fewer than 2 free cells, or
            free cells in several pieces (naming them).
    """
    faces = getattr(grid, "face_fraction", None)
    if faces is None:
        raise ValueError(
            f"free_cell_graph needs a grid from domain.grid(shape), got "
            f"{type(grid).__name__}"
        )
    grid.check_connected()
    free = grid.free_cells
    if free.size < 2:
        raise ValueError(f"a graph needs at least 2 free cells, got {free.size}")
    n = grid.n_cells
    node_of = np.full(n, -1, dtype=np.intp)
    node_of[free] = np.arange(free.size)
    idx = np.arange(n).reshape(grid.shape)
    h0 = float(grid.spacing.min())
    rows, cols, vals = [], [], []
    for ax, frac in enumerate(faces):  # loop over axes, not nodes
        lo = np.take(idx, np.arange(grid.shape[ax] - 1), axis=ax).ravel()
        hi = np.take(idx, np.arange(1, grid.shape[ax]), axis=ax).ravel()
        open_ = frac.ravel() > 0
        w = (h0 / grid.spacing[ax]) ** 2 * frac.ravel()[open_]
        a, b = node_of[lo[open_]], node_of[hi[open_]]
        rows += [a, b]
        cols += [b, a]
        vals += [w, w]
    m = free.size
    adj = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(m, m),
    ).tocsr()
    label = name or f"free cells {'x'.join(map(str, grid.shape))} of {grid.domain!r}"
    return Graph(adj, positions=grid.centers()[free], box=grid.box, name=label)


def _free_cells_preset(
    domain: Any = "rooms",
    shape: int | Sequence[int] = 16,
    dim: int = 2,
    box: Box | None = None,
    **domain_options: Any,
) -> Graph:
    from swarm_envs.core.domain_presets import as_domain

    dom = as_domain(domain, box or Box.unit(dim), **domain_options)
    if isinstance(dom, Box):  # (only a Box has is_box True)
        return cell_grid_graph(CellGrid(dom, shape))
    return free_cell_graph(dom.grid(shape))


def lattice_graph(shape: int | Sequence[int], spacing: float = 1.0) -> Graph:
    """A d-dimensional lattice (path, grid or cubic lattice), d = 1, 2 or 3.

    The lattice with ``shape`` nodes per axis is the cell-grid graph of the box
    (0, shape · spacing) cut into cells of side ``spacing``: nodes sit at
    (i + ½) · spacing and every edge has weight 1.

    Args:
        shape: Nodes per axis (an int means a 1-D path); 1 to 3 axes.
        spacing: Lattice spacing, > 0.
    """
    shp = (
        (int(shape),) if isinstance(shape, int | np.integer) else tuple(map(int, shape))
    )
    if not 1 <= len(shp) <= 3 or any(s < 1 for s in shp):
        raise ValueError(
            f"lattice shape must be 1 to 3 positive integers, got {shape!r}"
        )
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be > 0, got {spacing!r}")
    box = Box(np.zeros(len(shp)), np.asarray(shp, dtype=np.float64) * spacing)
    return cell_grid_graph(
        CellGrid(box, shp), name="lattice " + "x".join(map(str, shp))
    )


def random_geometric_graph(
    n_nodes: int = 100,
    radius: float = 0.2,
    dim: int = 2,
    box: Box | None = None,
    seed: int = 0,
    max_tries: int = 100,
) -> Graph:
    """A seeded random geometric graph: uniform points, edges shorter than ``radius``.

    Point sets are redrawn (from the same seeded generator) until the graph is
    connected, so the result is a deterministic function of the arguments.

    Args:
        n_nodes: Number of nodes, ≥ 2.
        radius: Connection radius (physical units of the box), > 0.
        dim: Dimension of the unit box used when ``box`` is None.
        box: The box the points are drawn in.
        seed: Seed of the point draws.
        max_tries: Draws before giving up.

    Raises:
        ValueError: On bad arguments, or when no connected draw was found (the
            message suggests a radius).
    """
    from scipy.spatial import cKDTree

    if int(n_nodes) < 2:
        raise ValueError(f"n_nodes must be ≥ 2, got {n_nodes!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be > 0, got {radius!r}")
    box = box or Box.unit(dim)
    n = int(n_nodes)
    rng = np.random.default_rng(seed)
    for _ in range(int(max_tries)):
        pts = box.sample_uniform(rng, n)
        pairs = cKDTree(pts).query_pairs(radius, output_type="ndarray")
        if pairs.size == 0:
            continue
        a = sp.coo_matrix(
            (np.ones(2 * len(pairs)), (pairs.ravel(), pairs[:, ::-1].ravel())),
            shape=(n, n),
        ).tocsr()
        if csgraph.connected_components(a, directed=False)[0] == 1:
            return Graph(
                a, positions=pts, box=box, name=f"geometric n={n} r={radius:g}"
            )
    # Connectivity threshold of random geometric graphs: π r² n ≈ log n (2-D).
    vol = box.volume
    unit_ball = {1: 2.0, 2: np.pi, 3: 4 * np.pi / 3}[box.dim]
    r_star = (1.5 * np.log(n) * vol / (unit_ball * n)) ** (1 / box.dim)
    raise ValueError(
        f"no connected random geometric graph with n_nodes={n}, radius={radius} in "
        f"{max_tries} draws; try radius ≥ {r_star:.3g}"
    )


def _grid_preset(
    shape: int | Sequence[int] = 10, dim: int = 2, box: Box | None = None
) -> Graph:
    box = box or Box.unit(dim)
    return cell_grid_graph(CellGrid(box, shape))


_GRAPH_PRESETS: dict[str, Callable[..., Graph]] = {
    "grid": _grid_preset,
    "free_cells": _free_cells_preset,
    "lattice": lattice_graph,
    "geometric": random_geometric_graph,
}


def graph_preset_names() -> list[str]:
    """Names accepted by :func:`as_graph`."""
    return sorted(_GRAPH_PRESETS)


def as_graph(spec: Any, **options: Any) -> Graph:
    """Build a :class:`Graph` from a preset name, a networkx graph or a matrix.

    Args:
        spec: A :class:`Graph` (returned as is); a preset name: ``"grid"`` (the
            cell-grid graph of a box, options ``shape=10``, ``dim=2``, ``box``),
            ``"lattice"`` (options ``shape``, ``spacing``) or ``"geometric"``
            (options of :func:`random_geometric_graph`); a :class:`CellGrid`; a
            networkx graph; or an adjacency matrix (scipy sparse or dense).
        **options: Preset options, or ``positions``/``box``/``name`` for a matrix,
            or the keywords of :meth:`Graph.from_networkx`.

    Raises:
        ValueError: Unknown preset or options, or an invalid graph.
    """
    if isinstance(spec, Graph):
        if options:
            raise ValueError(f"options {sorted(options)} do not apply to a Graph")
        return spec
    if isinstance(spec, str):
        if spec not in _GRAPH_PRESETS:
            raise ValueError(
                f"unknown graph preset {spec!r}; known: {graph_preset_names()}"
            )
        try:
            return _GRAPH_PRESETS[spec](**options)
        except TypeError as e:
            raise ValueError(f"bad options for graph preset {spec!r}: {e}") from None
    if isinstance(spec, CellGrid):
        return cell_grid_graph(spec, **options)
    if is_networkx(spec):
        return Graph.from_networkx(spec, **options)
    if spec is None:
        raise ValueError(
            "graph must be given (a preset name, networkx graph or matrix)"
        )
    return Graph(spec, **options)
