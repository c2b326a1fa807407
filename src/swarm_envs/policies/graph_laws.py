"""The graph analogue of the diffusion law (the paper's Remark 1, corrected).

An agent at node i hops to each neighbour at rate r = c / f(i), read from its own
node alone. The occupation probabilities then follow ṗ = −L R p with invariant
p ∝ 1/r ∝ f (the paper prints D_ii = c f(i), which gives p ∝ 1/f). The law maps a
batch of per-agent observations (n, k), laid out as in the graph env
(``"field"`` f(node), ``"degree"`` the weighted degree, ``"time"`` t/T, in the
order given), to hop rates (n, 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import CellGrid
from swarm_envs.core.graph import Graph, GraphMeanField, node_values
from swarm_envs.core.layout import GRAPH_OBSERVATION_NAMES
from swarm_envs.core.validate import ArgumentTypeError, check_names
from swarm_envs.policies.base import BatchPolicy
from swarm_envs.tasks.base import task_of

__all__ = ["GRAPH_OBSERVATION_NAMES", "GraphDiffusionLaw"]

#: Per-agent features of the graph env, in the order a layout may list them.


def check_graph_observations(observations: Sequence[str]) -> tuple[str, ...]:
    """Validate a graph observation layout (non-empty, known names, no duplicates)."""
    return check_names("observations", observations, GRAPH_OBSERVATION_NAMES)


class GraphDiffusionLaw(BatchPolicy):
    """Hop rate r = c / f(node) to each neighbour: f / Σf is invariant and stable.

    Args:
        c: Gain c > 0. :meth:`from_bounds` picks c = r_max · min f, the largest gain
            that keeps r ≤ r_max on every node.
        observations: Layout of the observation rows; must contain ``"field"``.

    Example:
        >>> law = GraphDiffusionLaw(0.5)
        >>> law(np.array([[0.5], [2.0]]))[:, 0].tolist()
        [1.0, 0.25]
    """

    def __init__(self, c: float, observations: Sequence[str] = ("field",)) -> None:
        try:
            cv = float(c)
        except (TypeError, ValueError):
            raise ValueError(f"c must be a number > 0, got {c!r}") from None
        if not (np.isfinite(cv) and cv > 0):
            raise ValueError(f"c must be > 0 and finite, got {c!r}")
        self.c = cv
        self.observations = check_graph_observations(observations)
        if "field" not in self.observations:
            raise ValueError(
                "GraphDiffusionLaw needs the 'field' observation, which the layout "
                f"{list(self.observations)} lacks"
            )
        self.obs_size = len(self.observations)
        self.action_size = 1
        self._field_col = self.observations.index("field")

    # ------------------------------------------------------------- the law
    def rate(self, f: ArrayLike) -> NDArray[np.float64]:
        """Hop rate c / f for field values f > 0."""
        fv = np.asarray(f, dtype=np.float64)
        if not np.isfinite(fv).all() or (fv.size and fv.min() <= 0):
            raise ValueError("field values must be finite and > 0")
        return self.c / fv

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Hop rates (n, 1) for observations (n, k) (a single (k,) row is allowed)."""
        o, lead = self._batch(obs)
        f = o[:, self._field_col]
        if f.size and f.min() <= 0:
            raise ValueError(
                f"field observations must be > 0, got minimum {f.min():.4g}"
            )
        act = (self.c / f)[:, None].astype(np.float32)
        return self._unbatch(act, lead)

    # ------------------------------------------------------------ analysis
    def node_rates(self, graph: Graph, field: Any) -> NDArray[np.float64]:
        """The rate table r_i = c / f(i) on every node of ``graph``."""
        return self.rate(node_values(graph, field))

    def mean_field(self, graph: Graph, field: Any) -> GraphMeanField:
        """The mean field ṗ = −L R p of this law on ``graph`` with field ``field``."""
        return GraphMeanField.diffusion(graph, self.node_rates(graph, field))

    # ------------------------------------------------------------ builders
    @classmethod
    def from_bounds(
        cls, field_values: ArrayLike, r_max: float = 1.0, **kwargs: Any
    ) -> GraphDiffusionLaw:
        """The fastest law within the bound: c = r_max · min f (so r ≤ r_max).

        Args:
            field_values: f on the nodes (n,), > 0.
            r_max: Largest allowed hop rate, > 0.
            **kwargs: ``c`` (overrides the derived gain) and ``observations``.
        """
        f = np.asarray(field_values, dtype=np.float64)
        if f.ndim != 1 or not f.size or not np.isfinite(f).all() or f.min() <= 0:
            raise ValueError("field_values must be a 1-D array of positive values")
        c = kwargs.pop("c", None)
        if c is None:
            if not (np.isfinite(r_max) and r_max > 0):
                raise ValueError(f"r_max must be > 0, got {r_max!r}")
            c = float(r_max) * float(f.min())
        return cls(c, **kwargs)

    @classmethod
    def for_env(cls, env: Any, **params: Any) -> GraphDiffusionLaw:
        """The law for a graph env: its observation layout, field and bound r_max.

        Finds the task behind any face or wrapper; ``params`` (``c``) override.

        Raises:
            TypeError: If ``env`` is not a graph coverage env.
        """
        task, _ = task_of(env)
        if task.name != "graph_coverage":
            raise ArgumentTypeError(
                f"GraphDiffusionLaw is a law of the graph coverage task, not of "
                f"{task.name!r}; use DiffusionLaw.for_env for box envs"
            )
        base: Any = task
        params.setdefault("observations", base.observations)
        return cls.from_bounds(base.field_values, base.r_max, **params)

    @classmethod
    def from_diffusion_law(
        cls, law: Any, grid: CellGrid, **kwargs: Any
    ) -> GraphDiffusionLaw:
        """The graph law on a cell-grid graph matching the box law D = c_box / √F.

        On :func:`~swarm_envs.core.graph.cell_grid_graph` the hop rate r is the
        diffusivity D² / h_0² (h_0 the smallest cell spacing), so D² = c_box² / F
        becomes r = (c_box² / h_0²) / f: the two mean fields have the same
        generator.

        Args:
            law: A :class:`~swarm_envs.policies.DiffusionLaw` (anything with ``c``).
            grid: The cell grid of the lattice graph.
            **kwargs: ``observations``.
        """
        c_box = float(law.c)
        h0 = float(np.min(grid.spacing))
        return cls(c_box**2 / h0**2, **kwargs)

    @property
    def params(self) -> dict[str, float]:
        """The law's parameters."""
        return {"c": self.c}

    def __repr__(self) -> str:
        return f"GraphDiffusionLaw(c={self.c:.4g})"
