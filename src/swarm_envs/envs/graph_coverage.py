"""Graph coverage: a diffusive swarm random-walking on a graph (the paper's Remark 1).

Two faces over one simulator (:class:`GraphCoverageSim`):

* :class:`GraphCoverageEnv`: the whole swarm as one Gymnasium env, registered as
  ``swarm_envs/GraphCoverage-v0``;
* :class:`GraphCoverageParallelEnv`: one PettingZoo agent per robot
  (``swarm_envs.graph_coverage_v0.parallel_env``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import ArrayLike, NDArray
from pettingzoo import ParallelEnv

from swarm_envs.core.graph import (
    GRAPH_METRICS,
    Graph,
    GraphMetric,
    GraphSwarm,
    as_graph,
    node_counts,
    node_values,
)
from swarm_envs.policies.graph_laws import check_graph_observations

__all__ = ["GraphCoverageEnv", "GraphCoverageParallelEnv", "GraphCoverageSim"]

RENDER_MODES = ("rgb_array", "human")


def _positive(name: str, value: Any, integer: bool = False) -> Any:
    if integer:
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if value < 1:
            raise ValueError(f"{name} must be ≥ 1, got {value!r}")
        return int(value)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number > 0, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be > 0 and finite, got {value!r}")
    return v


class GraphCoverageSim:
    """The simulator shared by the graph env faces (no gymnasium/pettingzoo API).

    Holds the graph, the field on its nodes, the swarm, the metric and the
    observation layout; both env faces are thin shells over it. The arguments are
    those of :class:`GraphCoverageEnv`.
    """

    def __init__(
        self,
        graph: Any = "grid",
        field: Any = "case1",
        n_agents: int = 1000,
        observations: Any = ("field",),
        r_max: float = 1.0,
        dt: float | None = None,
        max_steps: int = 1000,
        metric: str = "tv",
        init: Any = "single",
        action_mode: str = "agent",
        reward: str = "shared",
        graph_options: Mapping[str, Any] | None = None,
    ) -> None:
        self.graph: Graph = as_graph(graph, **dict(graph_options or {}))
        self.field_values = node_values(self.graph, field)
        self.field_values.setflags(write=False)
        self.n_agents = _positive("n_agents", n_agents, integer=True)
        self.observations = check_graph_observations(observations)
        self.r_max = _positive("r_max", r_max)
        s_max = float(self.graph.strength.max())
        self.dt = 1.0 / (self.r_max * s_max) if dt is None else _positive("dt", dt)
        self.max_steps = _positive("max_steps", max_steps, integer=True)
        if metric not in GRAPH_METRICS:
            raise ValueError(f"unknown metric {metric!r}; known: {list(GRAPH_METRICS)}")
        self.metric = GraphMetric(self.field_values, metric)
        self.target = self.metric.target
        self.init = self._check_init(init)
        if action_mode not in ("agent", "node"):
            raise ValueError(
                f"action_mode must be 'agent' or 'node', got {action_mode!r}"
            )
        self.action_mode = action_mode
        if reward not in ("shared", "difference"):
            raise ValueError(f"reward must be 'shared' or 'difference', got {reward!r}")
        self.reward_mode = reward
        # Observation features that do not change: f and the weighted degree per node.
        feats = []
        lows, highs = [], []
        for name in self.observations:
            if name == "field":
                v = self.field_values
            elif name == "degree":
                v = self.graph.strength
            else:
                v = np.array([0.0, 1.0])
            feats.append(name)
            lows.append(np.float32(v.min()))
            highs.append(np.float32(v.max()))
        self.obs_low = np.array(lows, dtype=np.float32)
        self.obs_high = np.array(highs, dtype=np.float32)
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
        self.swarm = GraphSwarm(self.graph, np.zeros(self.n_agents, dtype=np.intp))
        self.steps = 0
        self.distance = float("nan")
        self.floor = self.metric.floor(self.n_agents)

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
    def obs_size(self) -> int:
        """Features per observation row."""
        return len(self.observations)

    @property
    def time(self) -> float:
        """Elapsed time."""
        return self.swarm.time

    def reset(
        self, rng: np.random.Generator, options: Mapping[str, Any] | None
    ) -> None:
        """Draw the initial nodes (``options['nodes']`` sets them explicitly).

        ``options`` keys other than ``"nodes"`` and ``"init"`` are ignored.
        """
        options = dict(options or {})
        n = self.graph.n_nodes
        if options.get("nodes") is not None:
            nodes = self.graph.check_nodes(options["nodes"], "options['nodes']")
            if nodes.shape != (self.n_agents,):
                raise ValueError(
                    f"options['nodes'] must have shape ({self.n_agents},), got "
                    f"{nodes.shape}"
                )
        else:
            init = self._check_init(options.get("init", self.init))
            if isinstance(init, str) and init == "single":
                nodes = np.full(self.n_agents, rng.integers(n), dtype=np.intp)
            elif isinstance(init, str) and init == "uniform":
                nodes = rng.integers(0, n, self.n_agents)
            else:
                p = self.target if isinstance(init, str) else init
                nodes = np.searchsorted(
                    np.cumsum(p), rng.random(self.n_agents) * p.sum()
                )
                nodes = np.minimum(nodes, n - 1)
        self.swarm = GraphSwarm(self.graph, nodes.astype(np.intp))
        self.steps = 0
        self.distance = float(self.metric(self.swarm.nodes[0]))

    # ---------------------------------------------------------------- step
    def check_actions(self, actions: ArrayLike) -> NDArray[np.float64]:
        """Validate rates of shape (rows, 1) or (rows,) and clip them to [0, r_max].

        Raises:
            ValueError: On NaN/inf, a non-numeric dtype or a wrong shape.
        """
        a = np.asarray(actions)
        if a.dtype.kind not in "fiu":
            raise ValueError(f"actions must be numeric, got dtype {a.dtype}")
        rows = self.n_rows
        if a.shape not in ((rows, 1), (rows,)):
            raise ValueError(f"actions must have shape ({rows}, 1), got {a.shape}")
        a = a.astype(np.float64).reshape(rows)
        if not np.isfinite(a).all():
            raise ValueError("actions contain NaN or inf")
        return np.clip(a, 0.0, self.r_max)

    def step(self, rng: np.random.Generator, actions: ArrayLike) -> None:
        """Advance one step with the validated, clipped rates."""
        a = self.check_actions(actions)
        if self.action_mode == "node":
            self.swarm.step(rng, self.dt, node_rates=a, check=False)
        else:
            self.swarm.step(rng, self.dt, rates=a[None], check=False)
        self.steps += 1
        self.distance = float(self.metric(self.swarm.nodes[0]))

    @property
    def truncated(self) -> bool:
        """Whether the episode reached ``max_steps``."""
        return self.steps >= self.max_steps

    # ----------------------------------------------------------- readouts
    def node_observations(self) -> NDArray[np.float32]:
        """The observation an agent would have on each node, (n_nodes, k)."""
        obs = self._node_obs.copy()
        if self._time_col is not None:
            obs[:, self._time_col] = min(self.steps / self.max_steps, 1.0)
        return obs

    def observation(self) -> NDArray[np.float32]:
        """Observation rows: per agent (N, k), or per node in ``action_mode='node'``."""
        obs = self.node_observations()
        if self.action_mode == "node":
            return obs
        return obs[self.swarm.nodes[0]]

    def agent_rewards(self) -> NDArray[np.float64]:
        """Per-agent rewards: the shared −distance, or the difference reward.

        The difference reward of an agent on node j is −(q_j / p_j − 1), its
        marginal effect on the χ² distance Σ_j (q_j − p_j)² / p_j (DESIGN.md §2,
        learning); its mean over agents is −χ².
        """
        if self.reward_mode == "shared":
            return np.full(self.n_agents, -self.distance)
        q = self.fractions()
        nodes = self.swarm.nodes[0]
        return -(q[nodes] / self.target[nodes] - 1.0)

    def fractions(self) -> NDArray[np.float64]:
        """Fraction of the swarm on each node, (n_nodes,)."""
        return node_counts(self.swarm.nodes[0], self.graph.n_nodes) / float(
            self.n_agents
        )

    def info(self) -> dict[str, Any]:
        """The info dict: distance, floor, time, steps and jumps of the last step."""
        return {
            "distance": self.distance,
            "floor": self.floor,
            "time": float(self.swarm.time),
            "steps": int(self.steps),
            "jumps": int(self.swarm.last_jumps),
        }

    def title(self) -> str:
        """A caption for rendered frames."""
        return (
            f"t = {self.swarm.time:.3g}   {self.metric.metric.upper()} = "
            f"{self.distance:.3f} (floor {self.floor:.3f})"
        )


class _GraphFaceMixin:
    """Attributes both faces expose, delegated to the simulator."""

    sim: GraphCoverageSim

    @property
    def graph(self) -> Graph:
        """The graph."""
        return self.sim.graph

    @property
    def field_values(self) -> NDArray[np.float64]:
        """The field f on the nodes (read-only)."""
        return self.sim.field_values

    @property
    def target(self) -> NDArray[np.float64]:
        """The target distribution f / Σf."""
        return self.sim.target

    @property
    def positions(self) -> NDArray[np.intp]:
        """Each agent's node index, (N,)."""
        return self.sim.swarm.nodes[0]

    @property
    def active(self) -> NDArray[np.bool_]:
        """Active flags (N,): all agents are always active on a graph."""
        return np.ones(self.sim.n_agents, dtype=bool)

    @property
    def observations(self) -> tuple[str, ...]:
        """The observation layout."""
        return self.sim.observations

    @property
    def r_max(self) -> float:
        """Largest hop rate."""
        return self.sim.r_max

    @property
    def dt(self) -> float:
        """Step length."""
        return self.sim.dt

    @property
    def n_agents(self) -> int:
        """N."""
        return self.sim.n_agents

    @property
    def max_steps(self) -> int:
        """Episode length."""
        return self.sim.max_steps

    @property
    def metric(self) -> GraphMetric:
        """The distance to f / Σf and its floor."""
        return self.sim.metric

    def node_observations(self) -> NDArray[np.float32]:
        """The observation an agent would have on each node, (n_nodes, k)."""
        return self.sim.node_observations()

    def _check_render_mode(self, render_mode: str | None) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {list(RENDER_MODES)} or None, got "
                f"{render_mode!r}"
            )
        self.render_mode = render_mode
        self._renderer: Any = None

    def _render_frame(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; nothing drawn")
            return None
        if self._renderer is None:
            from swarm_envs.render_graph import GraphRenderer

            self._renderer = GraphRenderer(
                self.sim.graph,
                self.sim.field_values,
                self.render_mode,
                fps=self.metadata["render_fps"],
            )
        counts = node_counts(self.sim.swarm.nodes[0], self.sim.graph.n_nodes)
        return self._renderer.frame(counts, self.sim.title())

    def _close_renderer(self) -> None:
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None


class GraphCoverageEnv(_GraphFaceMixin, gym.Env):
    """A diffusive swarm on a graph, as one Gymnasium env.

    | | |
    |---|---|
    | Action Space | `Box(0, r_max, (N, 1), float32)` |
    | Observation Space | `Box(low, high, (N, k), float32)` |
    | Import | `gymnasium.make("swarm_envs/GraphCoverage-v0")` |

    ## Description

    The graph analogue of the paper's diffusion law (its Remark 1, with the rate
    corrected): N agents random-walk on the nodes of a connected undirected graph,
    each choosing how fast it leaves its node from what it senses there. The team
    objective is that the swarm's occupation of the nodes approach f / Σf.
    ``swarm_envs.policies.GraphDiffusionLaw.for_env(env)`` is the analytic law
    (rate c / f(node)).

    ## Dynamics

    An agent at node i with hop rate r jumps to each neighbour j at rate r · w_ij
    (w_ij = 1 on unweighted graphs; (h_0 / h_axis)² on cell-grid graphs): it leaves
    at rate r · s_i (s_i the weighted degree) to a neighbour chosen ∝ w_ij. Each step
    simulates the jumps **exactly** in continuous time over dt (any number of jumps
    per step; see :class:`swarm_envs.core.graph.GraphSwarm`). With r_i = c / f(i) the
    occupation probabilities follow ṗ = −L R p, whose invariant distribution is
    f / Σf. Time is in the units of 1 / r_max.

    How the rate is held within a step (``action_mode``):

    * ``"agent"`` (default): each agent keeps the rate it chose at the start of the
      step for the whole step, also after jumping. An agent that chose c / f(i) and
      jumped to j keeps c / f(i), so the stationary distribution is off f / Σf by
      O(r_max dt). Measured exactly with
      :func:`swarm_envs.core.graph.held_rate_kernel` for the law at its bound on the
      10×10 grid graph with the case-1 field: TV 0.0047, 0.0092, 0.0215, 0.0382,
      0.0608 for r_max · s_max · dt = 0.2, 0.4, 1, 2, 4 (the default dt is
      1 / (r_max s_max), i.e. 1 expected jump per step at the fastest node).
    * ``"node"``: one action per **node** (observation and action have n_nodes
      rows, row i the observation an agent on node i has); every agent re-reads the
      rate of the node it stands on after each jump, so a node-local law is exact
      within a step: the step kernel is exp(−dt L R) and f / Σf is stationary. For a
      shared deterministic policy this is the same swarm with the law evaluated on
      every node instead of on every agent.

    ## Observation Space

    One row per agent (``action_mode="agent"``) of the features in
    ``observations``, in that order:

    | Name | Observation | Min | Max |
    |---|---|---|---|
    | `"field"` | f at the agent's node | min f | max f |
    | `"degree"` | weighted degree s_i of the node | min s | max s |
    | `"time"` | t / (max_steps · dt) | 0 | 1 |

    ## Action Space

    One hop rate per agent (per node in ``action_mode="node"``), shape (rows, 1), in
    [0, r_max]. Finite actions outside the box are clipped to it; NaN/inf or a
    wrong shape raise ``ValueError``.

    ## Rewards

    −distance between the node occupancy and f / Σf (``metric``, TV by default),
    a Python float shared by the swarm. ``info["floor"]`` is the sampling floor:
    the expected distance of N i.i.d. samples of f / Σf (exact for TV). With
    ``reward="difference"`` the per-agent difference rewards −(q_j / p_j − 1) (the
    agent's marginal effect on χ²) are also in ``info["agent_rewards"]`` (N,).

    ## Starting State

    ``init="single"``: all agents on one node drawn uniformly; ``"uniform"``: each
    agent on an independent uniform node; ``"target"``: i.i.d. from f / Σf; or node
    probabilities (n,). ``reset(options={"nodes": nodes})`` sets the nodes (N,).

    ## Episode End

    No termination; truncation after ``max_steps`` steps.

    ## Info

    ``distance``, ``floor``, ``time``, ``steps``, ``jumps`` (jumps in the last step).
    ## Arguments

    ```python
    gymnasium.make(
        "swarm_envs/GraphCoverage-v0",
        graph="grid",            # preset name, networkx graph, adjacency matrix, Graph
        field="case1",           # node values, callable on positions, box field/preset
        n_agents=1000,
        observations=("field",), # subset of "field", "degree", "time", in this order
        r_max=1.0,               # largest hop rate per neighbour
        dt=None,                 # None: 1 / (r_max · max weighted degree)
        max_steps=1000,
        metric="tv",             # "tv", "l2", "hellinger", "kl", "chi2" over nodes
        init="single",           # "single", "uniform", "target" or probabilities
        action_mode="agent",     # "agent" (rates held) or "node" (exact law)
        reward="shared",         # or "difference" (info["agent_rewards"])
        graph_options=None,      # options of a graph preset, e.g. {"shape": 16}
        render_mode=None,        # "rgb_array" or "human"
    )
    ```

    ``graph="grid"`` is the cell-grid graph of the unit square (``graph_options``
    ``shape=10``, ``dim=2``, ``box``); ``"lattice"`` (``shape``, ``spacing``);
    ``"geometric"`` a seeded random geometric graph (``n_nodes=100``,
    ``radius=0.2``, ``dim``, ``seed``). A box-field preset name or a
    :class:`~swarm_envs.core.ScalarField` is evaluated at the node positions.
    ## Version History

    * v0: Initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": list(RENDER_MODES),
        "render_fps": 10,
    }

    def __init__(
        self,
        graph: Any = "grid",
        field: Any = "case1",
        n_agents: int = 1000,
        observations: Any = ("field",),
        r_max: float = 1.0,
        dt: float | None = None,
        max_steps: int = 1000,
        metric: str = "tv",
        init: Any = "single",
        action_mode: str = "agent",
        reward: str = "shared",
        graph_options: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.sim = GraphCoverageSim(
            graph,
            field,
            n_agents,
            observations,
            r_max,
            dt,
            max_steps,
            metric,
            init,
            action_mode,
            reward,
            graph_options,
        )
        self._check_render_mode(render_mode)
        rows, k = self.sim.n_rows, self.sim.obs_size
        self.observation_space = spaces.Box(
            np.broadcast_to(self.sim.obs_low, (rows, k)),
            np.broadcast_to(self.sim.obs_high, (rows, k)),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(
            0.0, np.float32(self.sim.r_max), (rows, 1), dtype=np.float32
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode; see the class docstring for ``options``."""
        super().reset(seed=seed)
        self.sim.reset(self.np_random, options)
        return self.sim.observation(), self._info()

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One step of length dt with the hop rates ``action``."""
        self.sim.step(self.np_random, action)
        return (
            self.sim.observation(),
            -float(self.sim.distance),
            False,
            self.sim.truncated,
            self._info(),
        )

    def _info(self) -> dict[str, Any]:
        info = self.sim.info()
        if self.sim.reward_mode == "difference":
            info["agent_rewards"] = self.sim.agent_rewards().astype(np.float32)
        return info

    def render(self) -> NDArray[np.uint8] | None:
        """A frame (``"rgb_array"``) or a window update (``"human"``)."""
        return self._render_frame()

    def close(self) -> None:
        """Close the render window."""
        self._close_renderer()


class GraphCoverageParallelEnv(_GraphFaceMixin, ParallelEnv):
    """A diffusive swarm on a graph, one PettingZoo agent per robot.

    | | |
    |---|---|
    | Parallel API | Yes |
    | Agents | `agents = ["agent_0", ..., "agent_{N-1}"]` |
    | Action Shape | `(1,)` |
    | Action Values | `[0, r_max]` |
    | Observation Shape | `(k,)` |
    | Import | `from swarm_envs import graph_coverage_v0` |

    ## Description

    The agent-level face of :class:`GraphCoverageEnv`: the same simulator, one
    agent per robot, observing only its own node. Agents are never removed before
    the end of an episode; at truncation all of them leave ``agents``.

    ## Dynamics

    As :class:`GraphCoverageEnv` with ``action_mode="agent"``: exact
    continuous-time jumps over dt, each agent holding its chosen rate for the step.

    ## Observation Space

    ``Box(low, high, (k,), float32)``: the features of ``observations``
    (``"field"`` f(node), ``"degree"`` the weighted degree, ``"time"`` t/T).

    ## Action Space

    ``Box(0, r_max, (1,), float32)``: the hop rate to each neighbour. Clipped;
    NaN/inf, wrong shapes and unknown or missing agents raise ``ValueError``.

    ## Rewards

    ``reward="shared"``: every agent gets −distance (TV by default) to f / Σf;
    ``reward="difference"``: agent i on node j gets −(q_j / p_j − 1).

    ## Starting State

    As :class:`GraphCoverageEnv` (``init``, ``options={"nodes": ...}``).

    ## Episode End

    No termination; truncation of all agents after ``max_steps`` steps. Infos carry
    ``distance``, ``floor``, ``time``, ``steps`` and ``jumps``; ``state()`` is the
    node occupancy (n_nodes,).
    ## Arguments

    ```python
    graph_coverage_v0.parallel_env(
        graph="grid",            # preset name, networkx graph, adjacency matrix, Graph
        field="case1",           # node values, callable on positions, box field/preset
        n_agents=1000,
        observations=("field",), # subset of "field", "degree", "time", in this order
        r_max=1.0,               # largest hop rate per neighbour
        dt=None,                 # None: 1 / (r_max · max weighted degree)
        max_steps=1000,
        metric="tv",             # "tv", "l2", "hellinger", "kl", "chi2" over nodes
        init="single",           # "single", "uniform", "target" or probabilities
        reward="shared",         # or "difference"
        graph_options=None,      # options of a graph preset, e.g. {"shape": 16}
        render_mode=None,        # "rgb_array" or "human"
    )
    ```
    ## Version History

    * v0: Initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "graph_coverage_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        graph: Any = "grid",
        field: Any = "case1",
        n_agents: int = 1000,
        observations: Any = ("field",),
        r_max: float = 1.0,
        dt: float | None = None,
        max_steps: int = 1000,
        metric: str = "tv",
        init: Any = "single",
        reward: str = "shared",
        graph_options: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.sim = GraphCoverageSim(
            graph,
            field,
            n_agents,
            observations,
            r_max,
            dt,
            max_steps,
            metric,
            init,
            "agent",
            reward,
            graph_options,
        )
        self._check_render_mode(render_mode)
        self.possible_agents = [f"agent_{i}" for i in range(self.sim.n_agents)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        obs_space = spaces.Box(self.sim.obs_low, self.sim.obs_high, dtype=np.float32)
        act_space = spaces.Box(0.0, np.float32(self.sim.r_max), (1,), dtype=np.float32)
        # One space object per agent, always the same object (PettingZoo's checker).
        self.observation_spaces = dict.fromkeys(self.possible_agents, obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, act_space)
        self.state_space = spaces.Box(0.0, 1.0, (self.sim.graph.n_nodes,), np.float32)
        self.np_random, _ = seeding.np_random(None)
        self._seeded = False

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of ``agent`` (the same object on every call)."""
        self._check_agent(agent)
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """The action space of ``agent`` (the same object on every call)."""
        self._check_agent(agent)
        return self.action_spaces[agent]

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(
                f"unknown agent {agent!r}; agents are 'agent_0' … "
                f"'agent_{self.sim.n_agents - 1}'"
            )

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed`` reseeds the env's generator."""
        if seed is not None or not self._seeded:
            self.np_random, _ = seeding.np_random(seed)
            self._seeded = True
        self.sim.reset(self.np_random, options)
        self.agents = list(self.possible_agents)
        return self._obs_dict(), self._infos()

    def step(
        self, actions: Mapping[str, ArrayLike]
    ) -> tuple[
        dict[str, NDArray[np.float32]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Step every agent at once with ``{agent: rate}``."""
        if not self.agents:
            raise ValueError("the episode is over (all agents truncated); call reset()")
        if not isinstance(actions, Mapping):
            raise ValueError(
                f"actions must be a dict {{agent: action}}, got {type(actions)}"
            )
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"unknown agents in actions: {unknown[:5]}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(
                f"actions missing for {len(missing)} live agents, e.g. {missing[:5]}"
            )
        rows = []
        for a in self.agents:  # the dict API itself; the simulation is vectorised
            v = np.asarray(actions[a])
            if v.shape not in ((1,), ()):
                raise ValueError(f"action of {a} must have shape (1,), got {v.shape}")
            rows.append(v.reshape(1))
        self.sim.step(self.np_random, np.stack(rows))
        obs = self._obs_dict()
        rew = dict(zip(self.agents, self.sim.agent_rewards().tolist(), strict=True))
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, self.sim.truncated)
        infos = self._infos()
        if self.sim.truncated:
            self.agents = []
        return obs, rew, terminations, truncations, infos

    def _obs_dict(self) -> dict[str, NDArray[np.float32]]:
        return dict(zip(self.possible_agents, self.sim.observation(), strict=True))

    def _infos(self) -> dict[str, dict[str, Any]]:
        info = self.sim.info()
        return {a: dict(info) for a in self.possible_agents}

    def state(self) -> NDArray[np.float32]:
        """The node occupancy fractions (n_nodes,)."""
        return self.sim.fractions().astype(np.float32)

    def render(self) -> NDArray[np.uint8] | None:
        """A frame (``"rgb_array"``) or a window update (``"human"``)."""
        return self._render_frame()

    def close(self) -> None:
        """Close the render window."""
        self._close_renderer()
