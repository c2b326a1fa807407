"""Graph coverage: B diffusive swarms random-walking on a graph (the paper's Remark 1).

:class:`GraphCoverageTask` follows the task protocol of :mod:`swarm_envs.tasks.base`,
so the graph gets the same faces as the box: Gymnasium ``Env`` and ``VectorEnv``,
PettingZoo parallel/AEC and the SB3 ``AgentVecEnv``. An agent at node i with hop
rate r jumps to each neighbour j at rate r · w_ij; each step simulates the jumps
exactly in continuous time (:class:`~swarm_envs.core.graph.GraphSwarm`). The rows of
an observation/action are the agents (``action_mode="agent"``: each agent holds the
rate it chose for the whole step) or the nodes (``"node"``: agents re-read the rate
of the node they stand on after every jump, which makes a node-local law exact).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.fields import check_float32_range
from swarm_envs.core.graph import (
    Graph,
    GraphMetric,
    GraphSwarm,
    as_graph,
    node_counts,
    node_values,
)
from swarm_envs.core.layout import GRAPH_CONTROL_NAMES, GRAPH_OBSERVATION_NAMES, Layout
from swarm_envs.core.validate import check_int
from swarm_envs.tasks.base import Describe, Task, check_options
from swarm_envs.tasks.config import GraphCoverageConfig

__all__ = ["GraphCoverageTask"]


class GraphCoverageTask(Task):
    """B swarms on one graph, stepped as one batch.

    Args:
        n_swarms: B.
        config: A :class:`~swarm_envs.tasks.GraphCoverageConfig`; keywords override
            it.
        version: The env id version whose defaults apply when ``config`` is None
            (``GraphCoverage-v1``: ``action_mode="node"``).
        **kw: Fields of :class:`~swarm_envs.tasks.GraphCoverageConfig`.

    Raises:
        ValueError: On any bad parameter, naming it.
        TypeError: On a misspelt keyword or a value of the wrong kind.
    """

    name: ClassVar[str] = "graph_coverage"
    config_class: ClassVar[type] = GraphCoverageConfig
    reset_options: ClassVar[tuple[str, ...]] = ("nodes", "init")
    face_attributes: ClassVar[frozenset[str]] = frozenset(
        {
            "graph",
            "field_values",
            "target",
            "observations",
            "r_max",
            "dt",
            "n_agents",
            "max_steps",
            "metric",
            "action_mode",
            "reward",
            "floor",
            "obs_layout",
            "act_layout",
            "node_observations",
            "n_rows",
        }
    )

    def __init__(
        self,
        n_swarms: int = 1,
        *,
        config: GraphCoverageConfig | Mapping[str, Any] | None = None,
        version: int = 0,
        **kw: Any,
    ) -> None:
        cfg = GraphCoverageConfig.make(config, version, **kw)
        self.version = version
        self.config = cfg
        self.n_swarms = check_int("n_swarms", n_swarms, 1, 10**6)
        self.graph: Graph = as_graph(cfg.graph, **dict(cfg.graph_options or {}))
        self.field_values = node_values(self.graph, cfg.field)
        self.field_values.setflags(write=False)
        # (observed as float32, as on every task)
        v = self.field_values
        check_float32_range(float(v.min()), float(v.max()), float(v.sum()))
        self.n_agents = cfg.n_agents
        self.observations = cfg.observations
        self.r_max = cfg.r_max
        s_max = float(self.graph.strength.max())
        self.dt = 1.0 / (self.r_max * s_max) if cfg.dt is None else cfg.dt
        self.max_steps = cfg.max_steps
        self.metric = GraphMetric(self.field_values, cfg.metric)
        self.target = self.metric.target
        self.init = self._check_init(cfg.init)
        self.action_mode = cfg.action_mode
        self.reward = cfg.reward
        bounds: dict[str, tuple[float, float]] = {"time": (0.0, 1.0)}
        for name, v in (("field", self.field_values), ("degree", self.graph.strength)):
            bounds[name] = (float(np.float32(v.min())), float(np.float32(v.max())))
        self.obs_layout = Layout(
            self.observations, 1, GRAPH_OBSERVATION_NAMES, bounds, "observations"
        )
        self.act_layout = Layout(
            ("rate",), 1, GRAPH_CONTROL_NAMES, {"rate": (0.0, self.r_max)}, "controls"
        )
        # Observation features that do not change: f and the weighted degree per node.
        self._node_obs = np.zeros(
            (self.graph.n_nodes, len(self.observations)), np.float32
        )
        for j, name in enumerate(self.observations):
            if name == "field":
                self._node_obs[:, j] = self.field_values
            elif name == "degree":
                self._node_obs[:, j] = self.graph.strength
        self._time_col = (
            self.observations.index("time") if "time" in self.observations else None
        )
        b = self.n_swarms
        self.swarm = GraphSwarm(self.graph, np.zeros((b, self.n_agents), dtype=np.intp))
        self.steps = np.zeros(b, dtype=np.int64)
        self.distance = np.full(b, np.nan)
        self._prev_distance = np.full(b, np.nan)
        self.floor = self.metric.floor(self.n_agents)
        self.record_history = False

    # -------------------------------------------------------------- set-up
    def _check_init(self, init: Any) -> Any:
        if isinstance(init, str):
            if init not in ("single", "uniform", "target"):
                raise ValueError(
                    "init must be 'single', 'uniform', 'target' or node "
                    f"probabilities, got {init!r}"
                )
            return init
        p = np.asarray(init, dtype=np.float64)
        n = self.graph.n_nodes
        if p.shape != (n,) or not np.isfinite(p).all() or p.min() < 0 or p.sum() <= 0:
            raise ValueError(
                "init probabilities must be finite, ≥ 0, with a positive sum and "
                f"shape ({n},), got shape {p.shape}"
            )
        return p / p.sum()

    @property
    def n_rows(self) -> int:
        """Rows of an observation/action: agents, or nodes in ``action_mode='node'``."""
        return self.graph.n_nodes if self.action_mode == "node" else self.n_agents

    @property
    def positions(self) -> NDArray[np.intp]:
        """Each agent's node index (B, N), a copy."""
        return self.swarm.nodes.copy()

    @property
    def active(self) -> NDArray[np.bool_]:
        """All agents are always active on a graph (B, N)."""
        return np.ones((self.n_swarms, self.n_agents), dtype=bool)

    @property
    def fractions(self) -> NDArray[np.float64]:
        """Fraction of each swarm on each node (B, n_nodes)."""
        return node_counts(self.swarm.nodes, self.graph.n_nodes) / float(self.n_agents)

    # --------------------------------------------------------------- reset
    def reset(
        self,
        rng: np.random.Generator,
        swarms: ArrayLike | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> None:
        """Draw the initial nodes of the given swarms (all by default).

        ``options={"nodes": nodes}`` sets them ((N,) for every swarm reset, or
        (n, N)); ``options={"init": ...}`` overrides ``init`` for this reset.

        Raises:
            ValueError: On bad nodes or probabilities.
            TypeError: If ``options`` is not a dict or has an unknown key.
        """
        opts = check_options(options, self.reset_options)
        idx = np.arange(self.n_swarms) if swarms is None else np.asarray(swarms)
        k, n, big_n = idx.size, self.graph.n_nodes, self.n_agents
        if opts.get("nodes") is not None:
            nodes = self.graph.check_nodes(opts["nodes"], "options['nodes']")
            if nodes.shape == (big_n,):
                nodes = np.broadcast_to(nodes, (k, big_n))
            if nodes.shape != (k, big_n):
                raise ValueError(
                    f"options['nodes'] must have shape ({big_n},) or ({k}, {big_n}), "
                    f"got {nodes.shape}"
                )
        else:
            init = self._check_init(opts.get("init", self.init))
            if isinstance(init, str) and init == "single":
                start = rng.integers(n) if k == 1 else rng.integers(n, size=k)
                nodes = np.broadcast_to(np.reshape(start, (k, 1)), (k, big_n))
            elif isinstance(init, str) and init == "uniform":
                nodes = rng.integers(0, n, (k, big_n) if k > 1 else big_n)
            else:
                p = self.target if isinstance(init, str) else init
                u = rng.random((k, big_n) if k > 1 else big_n) * p.sum()
                nodes = np.minimum(np.searchsorted(np.cumsum(p), u), n - 1)
        self.swarm.nodes[idx] = np.reshape(nodes, (k, big_n)).astype(np.intp)
        self.steps[idx] = 0
        self.distance[idx] = self.metric(self.swarm.nodes[idx])
        self._prev_distance[idx] = self.distance[idx]

    # ---------------------------------------------------------------- step
    def check_actions(
        self,
        actions: ArrayLike,
        *,
        batched: bool = True,
        normalized: bool = False,
        describe: Describe | None = None,
    ) -> NDArray[np.float64]:
        """Validate rates (B, R, 1) (or (R, 1)/(R,) unbatched) and clip them to [0, r_max].

        Returns:
            Rates (B, R), float64.

        Raises:
            ValueError: On NaN/inf, a non-numeric dtype or a wrong shape.
        """
        arr = self.check_actions_array(actions, batched=batched, describe=describe)
        a = arr[..., 0].astype(np.float64)
        if normalized:
            return (np.clip(a, -1.0, 1.0) + 1.0) * (0.5 * self.r_max)
        return np.clip(a, 0.0, self.r_max)

    def step(self, rng: np.random.Generator, actions: NDArray[np.float64]) -> None:
        """Advance one step with rates from :meth:`check_actions`."""
        self._prev_distance[:] = self.distance
        if self.action_mode == "node":
            rates = actions[0] if self.n_swarms == 1 else actions
            self.swarm.step(rng, self.dt, node_rates=rates, check=False)
        else:
            self.swarm.step(rng, self.dt, rates=actions, check=False)
        self.steps += 1
        self.distance = np.asarray(self.metric(self.swarm.nodes), dtype=np.float64)

    # ----------------------------------------------------------- readouts
    def node_observations(self, swarm: int = 0) -> NDArray[np.float32]:
        """The observation an agent would have on each node, (n_nodes, k)."""
        obs = self._node_obs.copy()
        if self._time_col is not None:
            obs[:, self._time_col] = min(self.steps[swarm] / self.max_steps, 1.0)
        return obs

    def observe(self) -> NDArray[np.float32]:
        """Observation rows (B, R, k): per agent, or per node in ``"node"`` mode."""
        b = self.n_swarms
        if self._time_col is None:
            per_node = np.broadcast_to(self._node_obs, (b, *self._node_obs.shape))
        else:
            per_node = np.repeat(self._node_obs[None], b, axis=0)
            per_node[:, :, self._time_col] = self.clock[:, None]
        if self.action_mode == "node":
            return np.array(per_node)
        return np.take_along_axis(per_node, self.swarm.nodes[..., None], axis=1)

    def agent_rewards(self) -> NDArray[np.float64]:
        """Per-row rewards (B, R): the shared reward, or the difference reward.

        The difference reward of an agent on node j is −(q_j / p_j − 1), its
        marginal effect on the χ² distance Σ_j (q_j − p_j)² / p_j (its mean over
        agents is −χ²); in ``"node"`` mode row j gets node j's value.
        """
        if self.reward != "difference":
            return np.repeat(self.team_rewards()[:, None], self.n_rows, axis=1)
        per_node = -(self.fractions / self.target - 1.0)
        if self.action_mode == "node":
            return per_node
        return np.take_along_axis(per_node, self.swarm.nodes, axis=1)

    def team_rewards(self) -> NDArray[np.float64]:
        """The shared reward (B,): −distance (``"improvement"``: its decrease)."""
        if self.reward == "improvement":
            return self._prev_distance - self.distance
        return -self.distance

    def info(self, swarm: int = 0, agent_rewards: bool = True) -> dict[str, Any]:
        """The info: distance, floor, step, time and jumps of the last step."""
        info: dict[str, Any] = {
            "distance": float(self.distance[swarm]),
            "floor": self.floor,
            "step": int(self.steps[swarm]),
            "time": float(self.time[swarm]),
            "jumps": int(self.swarm.last_jumps),
        }
        if agent_rewards and self.reward == "difference":
            info["agent_rewards"] = self.agent_rewards()[swarm].astype(np.float32)
        return info

    def state(self, swarm: int = 0) -> NDArray[np.float32]:
        """The node occupancy fractions of one swarm (n_nodes,)."""
        return self.fractions[swarm].astype(np.float32)

    def state_bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Low and high of :meth:`state`."""
        n = self.graph.n_nodes
        return np.zeros(n, np.float32), np.ones(n, np.float32)

    # ----------------------------------------------------------- rendering
    def title(self, swarm: int = 0) -> str:
        """A caption for rendered frames."""
        return (
            f"t = {self.time[swarm]:.3g}   {self.metric.metric.upper()} = "
            f"{self.distance[swarm]:.3f} (floor {self.floor:.3f})"
        )

    #: The renderers :meth:`make_renderer` can build (docs/rendering.md).
    render_backends: ClassVar[tuple[str, ...]] = ("raster", "matplotlib")

    def make_renderer(
        self, render_mode: str, fps: float, backend: str | None = None
    ) -> Any:
        """Numpy raster frames for ``rgb_array``, matplotlib for ``human``.

        ``backend="matplotlib"`` gives the matplotlib
        :class:`~swarm_envs.render.GraphRenderer`'s ``rgb_array`` frames.
        """
        from swarm_envs.render.swarm import check_render_backend

        backend = check_render_backend(backend, render_mode)
        if backend == "raster" or (backend is None and render_mode == "rgb_array"):
            from swarm_envs.render.raster import GraphRasterRenderer

            return GraphRasterRenderer(self.graph, self.field_values, fps=fps)
        from swarm_envs.render.graph import GraphRenderer

        return GraphRenderer(self.graph, self.field_values, render_mode, fps=fps)

    def render_frame(self, renderer: Any, swarm: int = 0) -> NDArray[np.uint8] | None:
        """Draw one swarm's node occupancy."""
        counts = node_counts(self.swarm.nodes[swarm], self.graph.n_nodes)
        return renderer.frame(counts, self.title(swarm))

    def describe(self) -> str:  # noqa: D102 - documented on the base class
        return (
            f"graph={self.graph!r}, n_agents={self.n_agents}, "
            f"observations={list(self.observations)}, action_mode={self.action_mode!r}"
        )
