"""Distances between node occupancy and f / Σf, with their sampling floors."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.metrics import CELL_METRICS, cell_distance, tv_floor

#: Distances available on graphs: the cell metrics of
#: :mod:`swarm_envs.core.metrics` with one cell per node (``"l2"`` with unit volume).
GRAPH_METRICS = CELL_METRICS


def node_counts(nodes: NDArray[np.intp], n_nodes: int) -> NDArray[np.int64]:
    """Agents per node: node indices (..., N) -> counts (..., n_nodes)."""
    nodes = np.asarray(nodes)
    lead = nodes.shape[:-1]
    m = int(np.prod(lead)) if lead else 1
    flat = nodes.reshape(m, -1) + (np.arange(m, dtype=np.intp) * n_nodes)[:, None]
    c = np.bincount(flat.ravel(), minlength=m * n_nodes)
    return c.reshape(*lead, n_nodes)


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
