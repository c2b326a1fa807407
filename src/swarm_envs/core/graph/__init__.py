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


The graph core in parts, like the box core: :mod:`~swarm_envs.core.graph.structure`
(:class:`Graph`), :mod:`~swarm_envs.core.graph.presets`,
:mod:`~swarm_envs.core.graph.fields` (:func:`node_values`),
:mod:`~swarm_envs.core.graph.swarm` (:class:`GraphSwarm`),
:mod:`~swarm_envs.core.graph.mean_field` (:class:`GraphMeanField`) and
:mod:`~swarm_envs.core.graph.metrics` (:class:`GraphMetric`).
"""

from swarm_envs.core.graph.fields import node_values
from swarm_envs.core.graph.mean_field import (
    GraphMeanField,
    held_rate_kernel,
    stationary_of_kernel,
)
from swarm_envs.core.graph.metrics import GRAPH_METRICS, GraphMetric, node_counts
from swarm_envs.core.graph.presets import (
    as_graph,
    cell_grid_graph,
    free_cell_graph,
    graph_preset_names,
    lattice_graph,
    random_geometric_graph,
)
from swarm_envs.core.graph.structure import Graph
from swarm_envs.core.graph.swarm import MAX_EXPECTED_JUMPS, GraphSwarm

__all__ = [
    "GRAPH_METRICS",
    "MAX_EXPECTED_JUMPS",
    "Graph",
    "GraphMeanField",
    "GraphMetric",
    "GraphSwarm",
    "as_graph",
    "cell_grid_graph",
    "free_cell_graph",
    "graph_preset_names",
    "held_rate_kernel",
    "lattice_graph",
    "node_counts",
    "node_values",
    "random_geometric_graph",
    "stationary_of_kernel",
]
