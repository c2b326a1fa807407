"""Graphs: validated CSR adjacency, node positions, vectorised neighbour sampling."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid


# ======================================================================= graphs
def is_networkx(obj: Any) -> bool:
    """Whether ``obj`` is a networkx graph (without importing networkx)."""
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
