"""The graph swarm: B swarms × N agents advanced by exact continuous-time jumps."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.graph.checks import check_dt, positive_scalar, rate_array
from swarm_envs.core.graph.fields import node_values
from swarm_envs.core.graph.metrics import node_counts
from swarm_envs.core.graph.structure import Graph

#: Largest expected number of jumps of one agent in one step before a step is refused
#: (a guard against a huge rate × dt that would loop for a very long time).
MAX_EXPECTED_JUMPS = 10_000.0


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
            check_dt(dt)
        if (rates is None) == (node_rates is None):
            raise ValueError("give exactly one of rates (per agent) and node_rates")
        if rates is not None:
            r = rate_array(rates, (b, n_ag), "rates", check).reshape(-1)
            peak = float(r.max()) if r.size else 0.0

            def rate_of(live: NDArray, nodes: NDArray) -> NDArray:
                return r[live]

        else:
            tab = np.asarray(node_rates)
            if tab.ndim == 1:
                tab = tab[None]
            tab = rate_array(tab, (b, n), "node_rates", check).reshape(-1)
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
        check_dt(dt)
        f = node_values(self.graph, values)
        q = positive_scalar("rate", rate)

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
