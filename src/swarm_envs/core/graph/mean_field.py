"""The graph mean field ṗ = −L R p: exact evolution, stationary law, spectral gap."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.graph.checks import check_dt, positive_scalar, rate_array
from swarm_envs.core.graph.fields import node_values
from swarm_envs.core.graph.structure import Graph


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

    #: The node rates r_i of a :meth:`diffusion` mean field (absent otherwise).
    rates: NDArray[np.float64]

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
        q_rate = positive_scalar("rate", rate)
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
        check_dt(dt)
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
    check_dt(dt)
    r = rate_array(rates, (graph.n_nodes,), "rates", True)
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
