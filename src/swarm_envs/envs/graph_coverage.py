"""Graph coverage faces: a diffusive swarm random-walking on a graph (Remark 1).

The generic faces of :mod:`swarm_envs.envs` over
:class:`~swarm_envs.tasks.graph_coverage.GraphCoverageTask`:

* :class:`GraphCoverageEnv`: the whole swarm as one Gymnasium env
  (``swarm_envs/GraphCoverage-v0``);
* :class:`GraphCoverageVectorEnv`: B swarms in one batched VectorEnv
  (``gymnasium.make_vec("swarm_envs/GraphCoverage-v0", num_envs=B)``);
* :class:`GraphCoverageParallelEnv`: one PettingZoo agent per robot
  (``swarm_envs.graph_coverage_v0.parallel_env``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from swarm_envs.envs.gym_env import TaskEnv
from swarm_envs.envs.parallel_env import TaskParallelEnv
from swarm_envs.envs.vector_env import TaskVectorEnv
from swarm_envs.tasks.graph_coverage import GraphCoverageTask

__all__ = [
    "GraphCoverageEnv",
    "GraphCoverageParallelEnv",
    "GraphCoverageTask",
    "GraphCoverageVectorEnv",
]

_METADATA = {"render_modes": ["rgb_array", "human"], "render_fps": 10}


class GraphCoverageEnv(TaskEnv):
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
    wrong shape raise ``ValueError``, booleans, complex numbers or strings
    ``TypeError`` (also a ``ValueError``).

    ## Rewards

    −distance between the node occupancy and f / Σf (``metric``, TV by default),
    a Python float shared by the swarm (``reward="improvement"``: the decrease of
    the distance during the step). ``info["floor"]`` is the sampling floor:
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

    ``distance``, ``floor``, ``step``, ``time``, ``jumps`` (jumps in the last step),
    the same keys as the box coverage env (``steps`` before 0.2). ``step()`` before
    ``reset()`` raises ``ResetNeeded``, after the truncation ``EpisodeOver``.
    ## Arguments

    ```python
    gymnasium.make(
        "swarm_envs/GraphCoverage-v0",   # or config=GraphCoverageConfig(...)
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
        reward="distance",       # ("shared" is its old name), "improvement",
                                 # or "difference" (info["agent_rewards"])
        graph_options=None,      # options of a graph preset, e.g. {"shape": 16}
        render_mode=None,        # "rgb_array" or "human"
    )
    ```

    ``rgb_array`` frames (384×320) are drawn in numpy: edges, nodes coloured by f
    and sized by occupancy (``render_backend="matplotlib"`` for the matplotlib
    figure with its colour bar and title; ``human`` is matplotlib);
    ``flatten=True`` gives 1-D spaces (R·k,) and (R,) holding the same numbers.

    ``graph="grid"`` is the cell-grid graph of the unit square (``graph_options``
    ``shape=10``, ``dim=2``, ``box``); ``"lattice"`` (``shape``, ``spacing``);
    ``"geometric"`` a seeded random geometric graph (``n_nodes=100``,
    ``radius=0.2``, ``dim``, ``seed``). A box-field preset name or a
    :class:`~swarm_envs.core.ScalarField` is evaluated at the node positions.
    ## Version History

    * v1 (``swarm_envs/GraphCoverage-v1``, since 0.2): ``action_mode="node"`` by
      default (exact within a step; the held rates of ``"agent"`` mode end at 2.9×
      the floor with 20 000 agents on a 4×4 grid graph, docs/defaults.md).
    * v0: Initial version (``config=``, the VectorEnv and ``reward="improvement"``
      since 0.2, same dynamics).
    """

    task_class = GraphCoverageTask
    task: GraphCoverageTask
    metadata: dict[str, Any] = dict(_METADATA)  # noqa: RUF012 (gymnasium's Env.metadata)


class GraphCoverageVectorEnv(TaskVectorEnv):
    """B independent graph swarms in one natively batched Gymnasium VectorEnv.

    | | |
    |---|---|
    | Action Space | `Box(0, r_max, (B, R, 1), float32)` |
    | Observation Space | `Box(low, high, (B, R, k), float32)` |
    | Import | `gymnasium.make_vec("swarm_envs/GraphCoverage-v0", num_envs=B)` |
    | Autoreset | `NEXT_STEP` (default), `SAME_STEP` or `DISABLED` |

    ## Description
    The dynamics, spaces (per swarm), rewards and starting state of
    :class:`GraphCoverageEnv`, for B swarms on the same graph stepped as one
    batch (R = N agents, or the nodes in ``action_mode="node"``).

    ## Episode End
    Every swarm is truncated after ``max_steps``; autoreset and ``flatten`` as in
    :class:`~swarm_envs.envs.coverage.CoverageVectorEnv`. ``infos`` holds
    ``distance`` and ``floor`` arrays (B,).

    ## Arguments
    ```python
    gymnasium.make_vec("swarm_envs/GraphCoverage-v0", num_envs=1,
                       autoreset_mode="next_step", flatten=False, **kwargs)
    ```
    with the keyword arguments of :class:`GraphCoverageEnv` (or ``config=``).

    ## Version History
    * v1: as :class:`GraphCoverageEnv` v1.
    * v0: Initial version (new in 0.2).
    """

    task_class = GraphCoverageTask
    task: GraphCoverageTask
    metadata: dict[str, Any] = {  # noqa: RUF012 (gymnasium's Env.metadata)
        **_METADATA,
        "autoreset_mode": TaskVectorEnv.metadata["autoreset_mode"],
    }


class GraphCoverageParallelEnv(TaskParallelEnv):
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
    NaN/inf, wrong shapes and unknown or missing agents raise ``ValueError``,
    booleans, complex numbers or strings ``TypeError`` (also a ``ValueError``).

    ## Rewards

    ``reward="distance"`` (``"shared"``): every agent gets −distance (TV by
    default) to f / Σf; ``"improvement"``: its decrease;
    ``reward="difference"``: agent i on node j gets −(q_j / p_j − 1).

    ## Starting State

    As :class:`GraphCoverageEnv` (``init``, ``options={"nodes": ...}``).

    ## Episode End

    No termination; truncation of all agents after ``max_steps`` steps. Infos carry
    ``distance``, ``floor``, ``step``, ``time`` and ``jumps`` (a copy per agent); ``state()`` is the node occupancy (n_nodes,).
    ## Arguments

    ```python
    graph_coverage_v0.parallel_env(config=GraphCoverageConfig(...), render_mode=None)
    graph_coverage_v0.parallel_env(graph="grid", field="case1", n_agents=1000, ...)
    ```

    The keywords of :class:`GraphCoverageEnv` (the fields of
    :class:`~swarm_envs.tasks.GraphCoverageConfig`) except ``action_mode``, which
    must be ``"agent"`` (one PettingZoo agent per robot); ``max_cycles`` is
    PettingZoo's name for ``max_steps``.
    ## Version History

    * v0: Initial version (``config=`` and the PettingZoo registry id since 0.2).
    """

    task_class = GraphCoverageTask
    task: GraphCoverageTask
    metadata: ClassVar[dict[str, Any]] = {
        "name": "graph_coverage_v0",
        **_METADATA,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        *,
        config: Any = None,
        render_mode: str | None = None,
        max_cycles: int | None = None,
        **kw: Any,
    ) -> None:
        mode = kw.get("action_mode")
        if mode is None and isinstance(config, Mapping):
            mode = config.get("action_mode")
        if mode is None and config is not None and not isinstance(config, Mapping):
            mode = getattr(config, "action_mode", None)
        if mode not in (None, "agent"):
            raise ValueError(
                "the PettingZoo graph env has one agent per robot: action_mode must "
                f"be 'agent', got {mode!r} (use GraphCoverageEnv for 'node')"
            )
        super().__init__(
            config=config, render_mode=render_mode, max_cycles=max_cycles, **kw
        )
