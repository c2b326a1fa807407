"""Diffusive swarms on graphs: the paper's Remark 1 (see ``docs/science.md``).

Agents random-walk on the nodes of a connected undirected graph with edge weights
w_ij > 0 (1 for an unweighted graph). An agent at node i with *hop rate* r jumps to
each neighbour j at rate r · w_ij, so it leaves i at rate r · s_i with s_i = Σ_j w_ij
(the weighted degree) and lands on a neighbour chosen with probability w_ij / s_i.
If every agent at node i uses the rate r_i, the occupation probabilities obey

    ṗ = −L R p,     L = S − W (the graph Laplacian),  R = diag(r_i),

and the invariant distribution is p ∝ 1 / r_i: the flux r_i p_i w_ij from i to j
balances r_j p_j w_ji when r_i p_i is constant. The local law r_i = c / f(i) therefore
gives p ∝ f (the paper prints D_ii = c f(i), which gives p ∝ 1/f).

On the lattice graph of a box's :class:`~swarm_envs.core.CellGrid` (cell-centre nodes,
face neighbours, weights (h_0 / h_axis)² with h_0 the smallest spacing) the graph walk
with r_i = D_i² / h_0² has exactly the generator of the finite-volume mean field of the
box diffusion law with coefficient D (:class:`~swarm_envs.core.MeanField`), so the
graph law with c = c_box² / h_0² is the discretised PDE of the box law D = c_box / √F.

Contents:

* :class:`Graph`: validated CSR adjacency, node positions, vectorised neighbour
  sampling; presets :func:`cell_grid_graph`, :func:`lattice_graph`,
  :func:`random_geometric_graph`; :func:`as_graph` accepts networkx graphs, scipy
  sparse or dense adjacency matrices and preset names.
* :func:`node_values`: a field on the nodes from an array, a callable on node
  positions, a box field or a box-field preset name.
* :class:`GraphSwarm`: B swarms × N agents, advanced by *exact* continuous-time jumps
  over a step (no one-jump-per-step approximation), vectorised over agents.
* :class:`GraphMeanField`: the sparse generator, exact evolution with
  ``expm_multiply``, the stationary distribution and the spectral gap; also the
  Metropolis–Hastings walk (which needs the neighbours' values) for comparison.
* :func:`held_rate_kernel`: the exact one-step transition matrix when each agent
  holds the rate it chose at the start of a step (the env's action semantics).
* :class:`GraphMetric`: distances between node occupancy and f / Σf with their
  sampling floors.

numpy and scipy only; networkx is imported lazily, only when a networkx graph is
passed in or requested.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.fields import ScalarField, as_field
from swarm_envs.core.metrics import CELL_METRICS, cell_distance, tv_floor

__all__ = [
    "GRAPH_METRICS",
    "Graph",
    "GraphMeanField",
    "GraphMetric",
    "GraphSwarm",
    "as_graph",
    "cell_grid_graph",
    "graph_preset_names",
    "held_rate_kernel",
    "lattice_graph",
    "node_counts",
    "node_values",
    "random_geometric_graph",
    "stationary_of_kernel",
]

#: Distances available on graphs: the cell metrics of
#: :mod:`swarm_envs.core.metrics` with one cell per node (``"l2"`` with unit volume).
GRAPH_METRICS = CELL_METRICS

#: Largest expected number of jumps of one agent in one step before a step is refused
#: (a guard against a huge rate × dt that would loop for a very long time).
MAX_EXPECTED_JUMPS = 10_000.0


# ======================================================================= graphs
def _is_networkx(obj: Any) -> bool:
    mod = type(obj).__module__ or ""
    return mod.split(".")[0] == "networkx"


class Graph:
    """A connected undirected graph with positive edge weights, stored as CSR.

    Args:
        adjacency: Square symmetric adjacency matrix (scipy sparse or dense array);
            entry (i, j) > 0 is the weight of edge {i, j}, 0 means no edge. Boolean
            matrices mean weight 1. Diagonal entries (self-loops) are dropped: a
            jump to the same node changes nothing.
        positions: Optional node positions (n, d), used to evaluate fields and to
            draw the graph.
        box: Optional box containing the positions (a box field or preset is
            evaluated on it).
        grid: Optional :class:`CellGrid` whose cells are the nodes (set by
            :func:`cell_grid_graph`).
        name: Label for reprs and plots.

    Raises:
        ValueError: If the matrix is not square, has fewer than 2 nodes, has
            NaN/inf or negative entries, is not symmetric, or the graph is
            disconnected (the message names a node that cannot be reached); if
            positions have the wrong shape or lie outside the box.

    Attributes:
        adjacency: The weight matrix W (CSR, sorted indices, no diagonal).
        strength: Weighted degree s_i = Σ_j w_ij, shape (n,).
        degree: Number of neighbours of each node, shape (n,).
        weighted: False when every weight is 1 (neighbour sampling is then a
            single integer draw).
    """

    def __init__(
        self,
        adjacency: ArrayLike | sp.spmatrix | sp.sparray,
        positions: ArrayLike | None = None,
        box: Box | None = None,
        grid: CellGrid | None = None,
        name: str = "graph",
    ) -> None:
        a = _validated_adjacency(adjacency)
        n = a.shape[0]
        self.adjacency = a
        self.n_nodes = int(n)
        self.indptr = a.indptr
        self.indices = a.indices
        self.weights = a.data
        self.degree = np.diff(a.indptr).astype(np.intp)
        self.strength = np.asarray(a.sum(axis=1)).ravel()
        self.weighted = not bool(np.all(a.data == 1.0))
        self._row_start = np.concatenate([[0.0], np.cumsum(a.data)])
        self._cum = self._row_start[1:]
        self.name = name
        self.box = box
        self.grid = grid
        if positions is not None:
            pos = np.asarray(positions, dtype=np.float64)
            if pos.ndim == 1:
                pos = pos[:, None]
            if pos.ndim != 2 or pos.shape[0] != n or not 1 <= pos.shape[1] <= 3:
                raise ValueError(
                    f"positions must have shape ({n}, d) with d in 1..3 for a graph of "
                    f"{n} nodes, got {np.shape(positions)}"
                )
            if not np.isfinite(pos).all():
                raise ValueError("node positions contain NaN or inf")
            if box is not None:
                if box.dim != pos.shape[1]:
                    raise ValueError(
                        f"box is {box.dim}-D but the positions are {pos.shape[1]}-D"
                    )
                out = ~box.contains(pos)
                if out.any():
                    i = int(np.argmax(out))
                    raise ValueError(
                        f"node {i} at {pos[i].tolist()} lies outside the box {box}"
                    )
            pos.setflags(write=False)
            self.positions: NDArray | None = pos
        else:
            if box is not None:
                raise ValueError("a box needs node positions")
            self.positions = None

    # ----------------------------------------------------------------- basics
    @property
    def n_edges(self) -> int:
        """Number of undirected edges."""
        return int(self.adjacency.nnz // 2)

    @property
    def dim(self) -> int | None:
        """Dimension of the node positions (None without positions)."""
        return None if self.positions is None else int(self.positions.shape[1])

    def laplacian(self) -> sp.csr_matrix:
        """The weighted graph Laplacian L = S − W (CSR)."""
        return (sp.diags(self.strength) - self.adjacency).tocsr()

    def neighbours(self, i: int) -> NDArray[np.intp]:
        """Neighbours of node ``i``."""
        if not 0 <= int(i) < self.n_nodes:
            raise ValueError(f"node {i} out of range 0..{self.n_nodes - 1}")
        return self.indices[self.indptr[i] : self.indptr[i + 1]]

    def check_nodes(self, nodes: ArrayLike, name: str = "nodes") -> NDArray[np.intp]:
        """Return ``nodes`` as an integer array, or raise ``ValueError``."""
        arr = np.asarray(nodes)
        if arr.size and arr.dtype.kind not in "iu":
            if (
                arr.dtype.kind == "f"
                and np.all(np.isfinite(arr))
                and np.all(arr == np.round(arr))
            ):
                arr = arr.astype(np.intp)
            else:
                raise ValueError(
                    f"{name} must be integer node indices, got {arr.dtype}"
                )
        arr = arr.astype(np.intp, copy=True)
        if arr.size and (arr.min() < 0 or arr.max() >= self.n_nodes):
            raise ValueError(
                f"{name} must be node indices in 0..{self.n_nodes - 1}, got range "
                f"{arr.min()}..{arr.max()}"
            )
        return arr

    def sample_neighbours(
        self, rng: np.random.Generator, nodes: NDArray[np.intp]
    ) -> NDArray[np.intp]:
        """One neighbour of each node, chosen with probability w_ij / s_i (vectorised).

        Unweighted graphs use one uniform integer per agent into the CSR row;
        weighted graphs invert the global cumulative weight array with one
        ``searchsorted``.
        """
        u = rng.random(nodes.shape)
        lo = self.indptr[nodes]
        hi = self.indptr[nodes + 1] - 1
        if self.weighted:
            target = self._row_start[lo] + u * self.strength[nodes]
            k = np.searchsorted(self._cum, target, side="right")
            k = np.clip(k, lo, hi)
        else:
            k = np.minimum(lo + (u * self.degree[nodes]).astype(np.intp), hi)
        return self.indices[k]

    def to_networkx(self) -> Any:
        """The graph as a ``networkx.Graph`` (weights in ``"weight"``, ``"pos"``)."""
        nx = _import_networkx()
        g = nx.Graph()
        g.add_nodes_from(range(self.n_nodes))
        coo = sp.triu(self.adjacency, k=1).tocoo()
        g.add_weighted_edges_from(
            zip(coo.row.tolist(), coo.col.tolist(), coo.data, strict=True)
        )
        if self.positions is not None:
            nx.set_node_attributes(
                g, {i: tuple(p) for i, p in enumerate(self.positions)}, "pos"
            )
        return g

    @classmethod
    def from_networkx(
        cls,
        g: Any,
        weight: str | None = "weight",
        pos: str | None = "pos",
        box: Box | None = None,
        name: str | None = None,
    ) -> Graph:
        """Build from a networkx graph; nodes are numbered in ``list(g.nodes)`` order.

        Args:
            g: An undirected ``networkx.Graph`` (directed graphs are refused).
            weight: Edge attribute holding the weight (missing means 1); None for
                an unweighted graph.
            pos: Node attribute holding positions, used when every node has it.
            box: Optional box containing the positions.
            name: Label (the graph's ``name`` attribute by default).
        """
        nx = _import_networkx()
        if g.is_directed():
            raise ValueError(
                "the graph must be undirected (got a directed networkx graph)"
            )
        nodes = list(g.nodes)
        if len(nodes) < 2:
            raise ValueError(f"a graph needs at least 2 nodes, got {len(nodes)}")
        a = nx.to_scipy_sparse_array(g, nodelist=nodes, weight=weight, format="csr")
        positions = None
        if pos is not None:
            attrs = nx.get_node_attributes(g, pos)
            if len(attrs) == len(nodes):
                positions = np.array([np.atleast_1d(attrs[v]) for v in nodes], float)
        return cls(a, positions=positions, box=box, name=name or g.name or "networkx")

    def __repr__(self) -> str:
        return (
            f"Graph({self.name!r}, n_nodes={self.n_nodes}, n_edges={self.n_edges}"
            f"{', weighted' if self.weighted else ''})"
        )


def _import_networkx() -> Any:
    try:
        import networkx as nx
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "networkx is needed for this (pip install swarm-envs[graph])"
        ) from e
    return nx


def _validated_adjacency(adjacency: Any) -> sp.csr_matrix:
    if sp.issparse(adjacency):
        a = sp.csr_matrix(adjacency, dtype=np.float64, copy=True)
    else:
        arr = np.asarray(adjacency)
        if arr.dtype.kind not in "biuf":
            raise ValueError(
                f"adjacency must be a numeric matrix, got dtype {arr.dtype}"
            )
        if arr.ndim != 2:
            raise ValueError(f"adjacency must be a 2-D matrix, got shape {arr.shape}")
        a = sp.csr_matrix(arr.astype(np.float64))
    if a.shape[0] != a.shape[1]:
        raise ValueError(f"adjacency must be square, got shape {a.shape}")
    n = a.shape[0]
    if n < 2:
        raise ValueError(f"a graph needs at least 2 nodes, got {n}")
    if not np.isfinite(a.data).all():
        raise ValueError("adjacency contains NaN or inf")
    a.setdiag(0.0)
    a.eliminate_zeros()
    a.sum_duplicates()
    a.sort_indices()
    if a.nnz and a.data.min() < 0:
        coo = a.tocoo()
        k = int(np.argmin(coo.data))
        raise ValueError(
            f"edge weights must be ≥ 0, got {coo.data[k]:.4g} at "
            f"({coo.row[k]}, {coo.col[k]})"
        )
    diff = abs(a - a.T).tocoo()
    if diff.nnz and diff.data.max() > 1e-12 * max(1.0, float(np.abs(a.data).max())):
        k = int(np.argmax(diff.data))
        raise ValueError(
            "adjacency must be symmetric (an undirected graph); entries "
            f"({diff.row[k]}, {diff.col[k]}) and ({diff.col[k]}, {diff.row[k]}) differ"
        )
    a = ((a + a.T) * 0.5).tocsr()  # exact symmetry after the tolerance check
    a.sort_indices()
    n_comp, labels = csgraph.connected_components(a, directed=False)
    if n_comp > 1:
        sizes = np.bincount(labels)
        lonely = int(np.argmax(labels != labels[0]))
        raise ValueError(
            f"graph is disconnected: {n_comp} components of sizes "
            f"{sorted(sizes.tolist(), reverse=True)[:8]}; node {lonely} cannot be "
            "reached from node 0 (a walk cannot cover it)"
        )
    return a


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
    if _is_networkx(spec):
        return Graph.from_networkx(spec, **options)
    if spec is None:
        raise ValueError(
            "graph must be given (a preset name, networkx graph or matrix)"
        )
    return Graph(spec, **options)


# ======================================================================= fields
def node_values(graph: Graph, field: Any, **kwargs: Any) -> NDArray[np.float64]:
    """The field f on the nodes of ``graph``, checked to be finite and > 0.

    Args:
        graph: The graph.
        field: An array of node values (n,) (or of the grid's shape for a cell-grid
            graph); a callable on node positions (n, d) -> (n,); a
            :class:`ScalarField` evaluated at the node positions; or a box-field
            preset name (:func:`~swarm_envs.core.as_field`) evaluated on the graph's
            box at the node positions.
        **kwargs: Options of the preset.

    Returns:
        f, shape (n,), float64.

    Raises:
        ValueError: On a size mismatch, NaN/inf, a non-positive value (the message
            names the minimum and its node), or a spec that needs node positions /
            a box the graph lacks.
    """
    n = graph.n_nodes
    if isinstance(field, str):
        if graph.box is None:
            raise ValueError(
                f"field preset {field!r} needs a graph embedded in a box (a grid, "
                "lattice or geometric graph); pass node values instead"
            )
        sf = as_field(field, domain=graph.box, **kwargs)
        vals = sf.value(graph.positions)
    elif isinstance(field, ScalarField):
        if kwargs:
            raise ValueError(f"options {sorted(kwargs)} do not apply to a ScalarField")
        pos = _need_positions(graph, "a ScalarField")
        if field.dim != pos.shape[1] or not field.domain.contains(pos).all():
            raise ValueError(
                f"the node positions ({pos.shape[1]}-D) do not lie in the field's "
                f"domain {field.domain}"
            )
        vals = field.value(pos)
    elif callable(field):
        if kwargs:
            raise ValueError(f"options {sorted(kwargs)} do not apply to a callable")
        pos = _need_positions(graph, "a callable field")
        vals = np.asarray(field(pos), dtype=np.float64)
        if vals.shape != (n,):
            raise ValueError(
                f"the field callable returned shape {vals.shape} for positions of "
                f"shape {pos.shape}; expected ({n},)"
            )
    else:
        if kwargs:
            raise ValueError(f"options {sorted(kwargs)} do not apply to an array")
        arr = np.asarray(field)
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"field values must be numeric, got dtype {arr.dtype}")
        vals = arr.astype(np.float64)
        if graph.grid is not None and vals.shape == graph.grid.shape:
            vals = vals.ravel()
        if vals.shape != (n,):
            raise ValueError(
                f"field has shape {arr.shape} but the graph has {n} nodes; expected "
                f"({n},)"
            )
    if not np.isfinite(vals).all():
        i = int(np.argmax(~np.isfinite(vals)))
        raise ValueError(f"field is NaN or inf at node {i}")
    i = int(np.argmin(vals))
    if vals[i] <= 0:
        where = (
            "" if graph.positions is None else f" (at {graph.positions[i].tolist()})"
        )
        raise ValueError(
            f"field must be strictly positive on every node, but its minimum is "
            f"{vals[i]:.4g} at node {i}{where}"
        )
    return vals


def _need_positions(graph: Graph, what: str) -> NDArray:
    if graph.positions is None:
        raise ValueError(f"{what} needs node positions, and this graph has none")
    return graph.positions


def node_counts(nodes: NDArray[np.intp], n_nodes: int) -> NDArray[np.int64]:
    """Agents per node: node indices (..., N) -> counts (..., n_nodes)."""
    nodes = np.asarray(nodes)
    lead = nodes.shape[:-1]
    m = int(np.prod(lead)) if lead else 1
    flat = nodes.reshape(m, -1) + (np.arange(m, dtype=np.intp) * n_nodes)[:, None]
    c = np.bincount(flat.ravel(), minlength=m * n_nodes)
    return c.reshape(*lead, n_nodes)


# =================================================================== simulation
class GraphSwarm:
    """B swarms × N agents on the nodes of a graph, with exact jump dynamics.

    A step of length dt is simulated exactly in continuous time, in *jump rounds*:
    every agent still in play draws an exponential waiting time at its current
    total rate r · s_node; agents whose wait fits in their remaining time jump to a
    neighbour (chosen ∝ w_ij) and stay in play, the others are done. Each round is a
    handful of vectorised operations over the agents still jumping; the number of
    rounds is the largest number of jumps any agent makes (≈ r s dt plus a few).

    How the rate behaves within a step is chosen by the caller of :meth:`step`:

    * ``rates`` (per agent, (B, N)): each agent **holds** its rate for the whole
      step, also after it jumps (an env action: chosen from the observation at the
      start of the step). The step is then exactly the walk with generator −r L
      for that agent; :func:`held_rate_kernel` gives its transition matrix, whose
      stationary distribution differs from f / Σf by O(r dt).
    * ``node_rates`` ((n,) or (B, n)): after every jump the agent **re-reads** the
      rate of the node it landed on (a node-local law evaluated on every node), so
      the step is exactly exp(dt · (−L R)) and f / Σf is exactly stationary.

    Args:
        graph: The graph.
        nodes: Initial node of each agent, (B, N) or (N,) (then B = 1).

    Attributes:
        nodes: (B, N) integer array of node indices.
        time: Elapsed time.
        last_jumps: Total number of jumps in the last step.
    """

    def __init__(self, graph: Graph, nodes: ArrayLike) -> None:
        arr = graph.check_nodes(nodes)
        if arr.ndim == 1:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] < 1:
            raise ValueError(
                f"nodes must have shape (B, N) or (N,), got {np.shape(nodes)}"
            )
        self.graph = graph
        self.nodes = arr
        self.time = 0.0
        self.last_jumps = 0

    @property
    def n_swarms(self) -> int:
        """B."""
        return self.nodes.shape[0]

    @property
    def n_agents(self) -> int:
        """N."""
        return self.nodes.shape[1]

    def counts(self) -> NDArray[np.int64]:
        """Agents per node, (B, n_nodes)."""
        return node_counts(self.nodes, self.graph.n_nodes)

    def fractions(self) -> NDArray[np.float64]:
        """Fraction of each swarm per node, (B, n_nodes)."""
        return self.counts() / float(self.n_agents)

    def step(
        self,
        rng: np.random.Generator,
        dt: float,
        rates: ArrayLike | None = None,
        node_rates: ArrayLike | None = None,
        check: bool = True,
    ) -> None:
        """Advance every agent by exact continuous-time jumps over ``dt``, in place.

        Give exactly one of ``rates`` (held per agent) and ``node_rates`` (re-read
        after each jump); see the class docstring.

        Args:
            rng: Generator (the env's ``np_random``).
            dt: Step length, > 0.
            rates: Hop rate per neighbour of each agent, ≥ 0, broadcastable to
                (B, N).
            node_rates: Hop rate at each node, ≥ 0, shape (n,) or (B, n).
            check: Validate the inputs.

        Raises:
            ValueError: Bad dt, NaN/inf or negative rates, wrong shapes, both or
                neither rate given, or rate × dt so large that a step would need
                more than ``MAX_EXPECTED_JUMPS`` jumps per agent.
        """
        b, n_ag = self.nodes.shape
        n = self.graph.n_nodes
        if check:
            _check_dt(dt)
        if (rates is None) == (node_rates is None):
            raise ValueError("give exactly one of rates (per agent) and node_rates")
        if rates is not None:
            r = _rate_array(rates, (b, n_ag), "rates", check).reshape(-1)
            peak = float(r.max()) if r.size else 0.0

            def rate_of(live: NDArray, nodes: NDArray) -> NDArray:
                return r[live]

        else:
            tab = np.asarray(node_rates)
            if tab.ndim == 1:
                tab = tab[None]
            tab = _rate_array(tab, (b, n), "node_rates", check).reshape(-1)
            peak = float(tab.max())

            def rate_of(live: NDArray, nodes: NDArray) -> NDArray:
                return tab[(live // n_ag) * n + nodes]

        self._run(rng, dt, rate_of, peak)

    def step_metropolis(
        self,
        rng: np.random.Generator,
        dt: float,
        values: ArrayLike,
        rate: float = 1.0,
    ) -> None:
        """Advance by the continuous-time Metropolis–Hastings walk targeting f / Σf.

        Each agent proposes each neighbour j at rate ``rate`` · w_ij and accepts
        with probability min(1, f_j / f_i): exact thinning of the proposal process.
        Unlike the diffusion law it needs the value at the proposed neighbour.

        Args:
            rng: Generator.
            dt: Step length.
            values: f on the nodes (n,), > 0.
            rate: Proposal rate per unit edge weight, > 0.
        """
        _check_dt(dt)
        f = node_values(self.graph, values)
        q = _positive_scalar("rate", rate)

        def rate_of(live: NDArray, nodes: NDArray) -> NDArray:
            return np.full(live.shape, q)

        def accept(rng: np.random.Generator, old: NDArray, new: NDArray) -> NDArray:
            return rng.random(old.shape) * f[old] < f[new]

        self._run(rng, dt, rate_of, q, accept)

    def _run(
        self,
        rng: np.random.Generator,
        dt: float,
        rate_of: Callable[[NDArray, NDArray], NDArray],
        peak_rate: float,
        accept: Callable[[np.random.Generator, NDArray, NDArray], NDArray]
        | None = None,
    ) -> None:
        g = self.graph
        expected = peak_rate * float(g.strength.max()) * dt
        if expected > MAX_EXPECTED_JUMPS:
            raise ValueError(
                f"rate × degree × dt = {expected:.3g} jumps per agent per step is too "
                f"many (limit {MAX_EXPECTED_JUMPS:g}); use a smaller dt or rate"
            )
        flat = self.nodes.reshape(-1)
        remaining = np.full(flat.size, float(dt))
        live = np.arange(flat.size)
        jumps = 0
        while live.size:  # one round per jump, vectorised over the agents in play
            nodes = flat[live]
            lam = rate_of(live, nodes) * g.strength[nodes]
            wait = rng.standard_exponential(live.size)
            go = wait < lam * remaining[live]
            live = live[go]
            if not live.size:
                break
            remaining[live] -= wait[go] / lam[go]
            old = nodes[go]
            new = g.sample_neighbours(rng, old)
            if accept is not None:
                new = np.where(accept(rng, old, new), new, old)
            flat[live] = new
            jumps += live.size
        self.last_jumps = jumps
        self.time += dt


def _check_dt(dt: float) -> None:
    if not (isinstance(dt, int | float | np.floating | np.integer) and np.isfinite(dt)):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")


def _positive_scalar(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number > 0, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be > 0 and finite, got {value!r}")
    return v


def _rate_array(values: ArrayLike, shape: tuple[int, ...], name: str, check: bool):
    arr = np.asarray(values)
    if check and arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    try:
        arr = np.broadcast_to(arr.astype(np.float64, copy=False), shape)
    except ValueError:
        raise ValueError(
            f"{name} has shape {np.shape(values)}, which does not broadcast to {shape}"
        ) from None
    if check:
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or inf")
        if arr.size and arr.min() < 0:
            raise ValueError(f"{name} must be ≥ 0, got minimum {arr.min():.4g}")
    return arr


# =================================================================== mean field
class GraphMeanField:
    """The mean field of a graph walk: ṗ = Q p with Q a sparse rate matrix.

    Columns of Q sum to zero (probability is conserved). Build it with
    :meth:`diffusion` (Q = −L R, the local law) or :meth:`metropolis`.

    Args:
        graph: The graph.
        generator: Q, (n, n) sparse, off-diagonal entries ≥ 0, zero column sums.
        name: Label.
    """

    def __init__(
        self, graph: Graph, generator: sp.spmatrix, name: str = "walk"
    ) -> None:
        q = sp.csc_matrix(generator, dtype=np.float64)
        n = graph.n_nodes
        if q.shape != (n, n):
            raise ValueError(f"generator must have shape ({n}, {n}), got {q.shape}")
        if not np.isfinite(q.data).all():
            raise ValueError("generator contains NaN or inf")
        scale = float(np.abs(q.diagonal()).max())
        colsum = np.abs(np.asarray(q.sum(axis=0)).ravel()).max()
        if colsum > 1e-10 * max(scale, 1e-300):
            raise ValueError(
                f"generator columns must sum to 0 (max |sum| {colsum:.3g})"
            )
        off = q - sp.diags(q.diagonal())
        if off.nnz and off.data.min() < 0:
            raise ValueError("generator has negative off-diagonal rates")
        self.graph = graph
        self.generator = q
        self.name = name

    @classmethod
    def diffusion(cls, graph: Graph, rates: ArrayLike) -> GraphMeanField:
        """Q = −L R for node rates r_i > 0: stationary p ∝ 1 / r_i.

        Args:
            graph: The graph.
            rates: Hop rate r_i at each node (n,), > 0.
        """
        r = np.asarray(rates, dtype=np.float64)
        if r.shape != (graph.n_nodes,):
            raise ValueError(
                f"rates must have shape ({graph.n_nodes},), got {np.shape(rates)}"
            )
        if not np.isfinite(r).all() or r.min() <= 0:
            raise ValueError("rates must be finite and > 0 on every node")
        # Column i: rate r_i w_ji into each neighbour j, −r_i s_i on the diagonal.
        q = sp.csc_matrix(graph.adjacency.multiply(r[None, :])) - sp.diags(
            graph.strength * r
        )
        out = cls(graph, q, name="diffusion law")
        out.rates = r
        return out

    @classmethod
    def metropolis(
        cls, graph: Graph, values: ArrayLike, rate: float = 1.0
    ) -> GraphMeanField:
        """The continuous-time Metropolis–Hastings walk targeting f / Σf.

        Rate i → j is ``rate`` · w_ij · min(1, f_j / f_i): it is reversible with
        respect to f / Σf, but an agent must know f at its neighbours.

        Args:
            graph: The graph.
            values: f on the nodes, > 0.
            rate: Proposal rate per unit edge weight, > 0.
        """
        f = node_values(graph, values)
        q_rate = _positive_scalar("rate", rate)
        coo = graph.adjacency.tocoo()
        # Entry (j, i): from i to j.
        j, i = coo.row, coo.col
        vals = q_rate * coo.data * np.minimum(1.0, f[j] / f[i])
        q = sp.csc_matrix((vals, (j, i)), shape=(graph.n_nodes,) * 2)
        q = q - sp.diags(np.asarray(q.sum(axis=0)).ravel())
        return cls(graph, q, name="Metropolis-Hastings")

    @property
    def size(self) -> int:
        """Number of nodes."""
        return self.generator.shape[0]

    def initial(self, masses: ArrayLike) -> NDArray[np.float64]:
        """A probability vector from non-negative node masses (normalised)."""
        m = np.asarray(masses, dtype=np.float64).ravel()
        if m.shape != (self.size,) or not np.isfinite(m).all() or m.min() < 0:
            raise ValueError(f"masses must be finite, ≥ 0, with shape ({self.size},)")
        if not m.sum() > 0:
            raise ValueError("masses must have a positive total")
        return m / m.sum()

    def evolve(self, state: ArrayLike, times: ArrayLike) -> NDArray[np.float64]:
        """The state p at each of ``times`` (ascending, ≥ 0) from p(0) = ``state``.

        Exact in time: ``scipy.sparse.linalg.expm_multiply`` between consecutive
        times.

        Returns:
            Array (len(times), n).
        """
        y = np.asarray(state, dtype=np.float64).copy()
        if y.shape != (self.size,):
            raise ValueError(f"state must have shape ({self.size},), got {y.shape}")
        ts = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if ts.ndim != 1 or np.any(np.diff(ts) < 0) or (ts.size and ts[0] < 0):
            raise ValueError("times must be a 1-D ascending array of values ≥ 0")
        out = np.empty((ts.size, self.size))
        t = 0.0
        for k, tk in enumerate(ts):
            if tk > t:
                y = spla.expm_multiply(self.generator * (tk - t), y)
                t = tk
            out[k] = y
        return out

    def kernel(self, dt: float) -> NDArray[np.float64]:
        """The exact transition matrix exp(Q dt) (dense; column i = law from node i)."""
        _check_dt(dt)
        return sla.expm(self.generator.toarray() * dt)

    def stationary(self) -> NDArray[np.float64]:
        """The stationary distribution (null vector of Q, sums to 1)."""
        q = self.generator.tolil(copy=True)
        q[0, :] = 1.0
        rhs = np.zeros(self.size)
        rhs[0] = 1.0
        p = spla.spsolve(q.tocsc(), rhs)
        return p / p.sum()

    def residual(self, p: ArrayLike) -> float:
        """Max |Q p| relative to the largest rate times max p (0 if p is stationary)."""
        m = np.asarray(p, dtype=np.float64)
        scale = np.abs(self.generator.diagonal()).max() * np.abs(m).max()
        return float(np.abs(self.generator @ m).max() / scale)

    def spectral_gap(self) -> float:
        """The slowest decay rate: the smallest nonzero eigenvalue of −Q.

        Both walks here are reversible, so Π^{-1/2} Q Π^{1/2} (Π = diag of the
        stationary distribution) is symmetric with the same real spectrum; it is
        solved densely up to 2000 nodes and by shift-invert Lanczos above.
        """
        pi = self.stationary()
        sq = np.sqrt(pi)
        q = self.generator
        s = sp.diags(1.0 / sq) @ q @ sp.diags(sq)
        asym = abs(s - s.T)
        scale = float(np.abs(q.diagonal()).max())
        if asym.nnz and asym.max() > 1e-8 * scale:
            vals = spla.eigs(
                q,
                k=min(6, self.size - 2),
                sigma=-1e-7 * scale,
                which="LM",
                return_eigenvectors=False,
            )
            vals = -vals.real
            return float(np.sort(vals[vals > 1e-9 * scale])[0])
        s = 0.5 * (s + s.T)
        if self.size <= 2000:
            vals = sla.eigh(-s.toarray(), eigvals_only=True, subset_by_index=[0, 1])
        else:
            vals = spla.eigsh(
                -s.tocsc(),
                k=2,
                sigma=-1e-6 * scale,
                which="LM",
                return_eigenvectors=False,
            )
            vals = np.sort(vals)
        return float(vals[1])


def held_rate_kernel(graph: Graph, rates: ArrayLike, dt: float) -> NDArray[np.float64]:
    """The exact one-step transition matrix when agents hold their start-node rate.

    An agent that starts the step at node i with rate r_i walks with generator −r_i L
    for the whole step, so column i of the kernel is exp(−r_i dt L) e_i. With
    L = V Λ Vᵀ this is V diag(exp(−r_i dt λ)) Vᵀ e_i for all i at once (dense;
    meant for graphs of up to a few thousand nodes).

    Args:
        graph: The graph.
        rates: Rate chosen at each node (n,), ≥ 0.
        dt: Step length.

    Returns:
        M (n, n), column-stochastic: p_next = M p.
    """
    _check_dt(dt)
    r = _rate_array(rates, (graph.n_nodes,), "rates", True)
    lam, v = np.linalg.eigh(graph.laplacian().toarray())
    e = np.exp(-dt * np.maximum(lam, 0.0)[:, None] * r[None, :])
    return v @ (e * v.T)


def stationary_of_kernel(kernel: NDArray) -> NDArray[np.float64]:
    """The stationary vector of a column-stochastic matrix (eigenvalue 1)."""
    k = np.asarray(kernel, dtype=np.float64)
    n = k.shape[0]
    a = k - np.eye(n)
    a[0, :] = 1.0
    rhs = np.zeros(n)
    rhs[0] = 1.0
    p = np.linalg.solve(a, rhs)
    return p / p.sum()


# ====================================================================== metrics
class GraphMetric:
    """Distance between a swarm's node occupancy and the target f / Σf.

    Each node is a cell: the distances are the cell metrics of
    :mod:`swarm_envs.core.metrics` (``"tv"`` ½Σ|q − p|, ``"l2"`` ‖q − p‖₂,
    ``"hellinger"``, ``"kl"``, ``"chi2"``) between the fractions q and the target p.

    Args:
        target: Target masses p (n,), or field values (normalised here).
        metric: One of :data:`GRAPH_METRICS`.
        kl_floor: ε of the KL floor.
    """

    def __init__(self, target: ArrayLike, metric: str = "tv", kl_floor: float = 1e-3):
        if metric not in GRAPH_METRICS:
            raise ValueError(f"unknown metric {metric!r}; known: {list(GRAPH_METRICS)}")
        p = np.asarray(target, dtype=np.float64)
        if p.ndim != 1 or p.size < 2 or not np.isfinite(p).all() or p.min() <= 0:
            raise ValueError("target must be a 1-D array of ≥ 2 positive values")
        if not 0 < kl_floor < 1:
            raise ValueError(f"kl_floor must be in (0, 1), got {kl_floor}")
        self.target = p / p.sum()
        self.metric = metric
        self.kl_floor = kl_floor
        self._floors: dict[tuple[int, int], float] = {}

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return int(self.target.size)

    def from_fractions(self, q: ArrayLike) -> NDArray:
        """The distance from node fractions (..., n)."""
        return cell_distance(
            np.asarray(q, np.float64), self.target, self.metric, 1.0, self.kl_floor
        )

    def __call__(self, nodes: ArrayLike) -> NDArray:
        """Distances for node indices (..., N); returns shape (...)."""
        nodes = np.asarray(nodes)
        c = node_counts(nodes, self.n_nodes)
        return self.from_fractions(c / float(nodes.shape[-1]))

    def floor(self, n_agents: int, n_draws: int = 400, seed: int = 12345) -> float:
        """Expected distance of N i.i.d. samples of the target (cached).

        Exact for ``"tv"`` (de Moivre) and ``"chi2"`` ((n − 1) / N, since each
        multinomial count has variance N p (1 − p)); Monte Carlo over ``n_draws``
        multinomial draws with a fixed seed otherwise.
        """
        n_agents = int(n_agents)
        if n_agents < 1:
            raise ValueError(f"n_agents must be ≥ 1, got {n_agents}")
        exact = self.metric in ("tv", "chi2")
        key = (n_agents, 0 if exact else int(n_draws))
        if key not in self._floors:
            if self.metric == "tv":
                self._floors[key] = tv_floor(self.target, n_agents)
            elif self.metric == "chi2":
                self._floors[key] = (self.n_nodes - 1) / n_agents
            else:
                rng = np.random.default_rng(seed)
                counts = rng.multinomial(n_agents, self.target, size=int(n_draws))
                self._floors[key] = float(
                    np.mean(self.from_fractions(counts / n_agents))
                )
        return self._floors[key]
