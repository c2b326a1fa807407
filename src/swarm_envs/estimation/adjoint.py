"""The paper-faithful estimator: optimize-then-discretize with an adjoint gradient.

The objective (integral scaling, :mod:`~swarm_envs.estimation.objective`)

    J(u_T) = ∫_{T1}^{T2} ‖Cu(t) − ŷ(t)‖²_{L²(O)} dt + λ ‖u_T‖²_{L²(Ω)},
    ∂t u = d Δu (Neumann), u(T1) = u_T,

has the L² gradient J'(u_T) = p(T1) + 2λ u_T, where the adjoint p solves the backward
heat equation −∂t p = d Δp, p(T2) = 0, with the jumps
p(t_k⁻) = p(t_k⁺) + 2 w_k Σ_ω (⟨u(t_k)⟩_ω − ŷ_ω(t_k)) 1_ω at the snapshot times (the
time integral is the trapezoid sum over snapshots). As in the paper, both equations
are then discretised — cell-centred finite differences in space, implicit Euler in
time (:class:`~swarm_envs.estimation.heat.FiniteDifferenceHeat`) — and J is
minimised by projected gradient descent onto u_T ≥ 0 with a fixed step 1/L (L, the
gradient's Lipschitz constant, by power iteration), λ = 0.1 by default. The implicit
step matrix is symmetric, so the discretised adjoint is exactly the transpose of the
discretised forward map and the computed gradient is the exact gradient of the
discrete objective (a test checks it against finite differences).

The unknown u_T is piecewise constant on the reconstruction grid (the same H_f as the
fast estimator); the finite-difference grid refines it so that every observed cell
is a union of finite-difference cells. 1-D only, as in the paper.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import CellGrid
from swarm_envs.estimation.data import ObservedCells
from swarm_envs.estimation.heat import FiniteDifferenceHeat
from swarm_envs.estimation.objective import (
    SCALINGS,
    EstimationResult,
    check_fractions,
    scaling_weights,
)
from swarm_envs.estimation.spectral import check_setup

__all__ = [
    "ADJOINT_DEFAULT_SCALING",
    "PROJECTIONS",
    "SOLVERS",
    "AdjointEstimator",
    "project_simplex",
]

PROJECTIONS = ("nonnegative", "simplex")
SOLVERS = ("pgd", "fista")
# The reading of the paper's objective that reproduces its three claims best (see
# docs/estimation.md for the measurements).
ADJOINT_DEFAULT_SCALING = "sum"


def project_simplex(v: NDArray, total: float) -> NDArray:
    """Euclidean projection onto {x ≥ 0, Σ x = total} (sort-based, O(n log n))."""
    if not total > 0:
        raise ValueError(f"total must be > 0, got {total}")
    u = np.sort(v)[::-1]
    css = np.cumsum(u) - total
    k = np.arange(1, v.size + 1)
    rho = np.nonzero(u - css / k > 0)[0][-1]
    theta = css[rho] / (rho + 1)
    return np.maximum(v - theta, 0.0)


def _refinement(grid: CellGrid, cells: ObservedCells, max_refine: int = 64) -> int:
    """Smallest r such that the grid refined r times holds every observed cell edge."""
    low, length = grid.box.low[0], grid.box.lengths[0]
    edges = (cells.edges(0) - low) / length
    for r in range(1, max_refine + 1):
        pos = edges * grid.shape[0] * r
        if np.all(np.abs(pos - np.rint(pos)) < 1e-6):
            return r
    raise ValueError(
        f"the observed cells (edges {cells.edges(0)[[0, -1]].tolist()}, width "
        f"{cells.widths[0]:.4g}) do not align with any refinement (up to {max_refine}×) "
        f"of the {grid.shape[0]}-cell reconstruction grid"
    )


class AdjointEstimator:
    """Paper-faithful estimator: adjoint gradient and projected gradient descent (1-D).

    Args:
        grid: 1-D reconstruction grid (the basis H_f of cell indicators).
        cells: The observed cells of O.
        taus: Snapshot times after T1, ascending, ≥ 0.
        diffusivity: d of the dispersion phase.
        lam: λ > 0 (the paper's value 0.1 by default), in the reading ``scaling``.
        time_step: Largest implicit-Euler step; each snapshot interval is split into
            equal steps no longer than this.
        refine: Finite-difference cells per reconstruction cell (by default the
            smallest that aligns with the observed cells and gives at least
            ``min_cells`` cells).
        min_cells: Smallest finite-difference grid (100 cells, the paper's fine
            partition, by default).
        max_iter: Iteration cap of the projected gradient.
        tol: Stop when ‖u_{k+1} − u_k‖ ≤ tol · ‖u_k‖ (L² norms).
        scaling: How the paper's ‖y − ŷ‖²₂ + λ‖u_T‖²₂ is read, one of
            :data:`~swarm_envs.estimation.objective.SCALINGS` (see
            :func:`~swarm_envs.estimation.objective.scaling_weights`); by default
            :data:`ADJOINT_DEFAULT_SCALING`, the reading that reproduces the
            paper's claims best.
        n_agents: N, needed by the ``"counts"`` scaling only.
        solver: ``"pgd"`` (the paper's projected gradient, fixed step 1/L) or
            ``"fista"`` (the same projection with Nesterov momentum: the same
            minimiser in far fewer iterations when λ is small).
        projection: ``"nonnegative"`` (the paper's u_T ≥ 0) or ``"simplex"``
            (u_T ≥ 0 and ∫u_T = 1, the fast estimator's constraint set).

    The returned estimate is normalised to mass 1 (μ_F is a probability measure; with
    the paper's projection the penalty shrinks the mass below 1).
    """

    method = "adjoint"

    def __init__(
        self,
        grid: CellGrid,
        cells: ObservedCells,
        taus: ArrayLike,
        diffusivity: float,
        lam: float = 0.1,
        time_step: float = 1e-3,
        refine: int | None = None,
        min_cells: int = 100,
        max_iter: int = 5000,
        tol: float = 1e-6,
        projection: str = "nonnegative",
        scaling: str = ADJOINT_DEFAULT_SCALING,
        n_agents: int | None = None,
        solver: str = "pgd",
    ) -> None:
        self.taus = check_setup(grid, cells, taus, diffusivity)
        if grid.dim != 1:
            raise ValueError(
                f"the adjoint (paper-faithful) estimator is 1-D only, got a {grid.dim}-D "
                "grid; use SpectralEstimator in 2-D"
            )
        if not (np.isfinite(lam) and lam > 0):
            raise ValueError(f"lam must be > 0, got {lam!r}")
        if not (np.isfinite(time_step) and time_step > 0):
            raise ValueError(f"time_step must be > 0, got {time_step!r}")
        if not (isinstance(max_iter, int | np.integer) and max_iter >= 1):
            raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
        if not (np.isfinite(tol) and tol > 0):
            raise ValueError(f"tol must be > 0, got {tol!r}")
        if projection not in PROJECTIONS:
            raise ValueError(
                f"projection must be one of {PROJECTIONS}, got {projection!r}"
            )
        if scaling not in SCALINGS:
            raise ValueError(f"scaling must be one of {SCALINGS}, got {scaling!r}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        t0 = time.perf_counter()
        self.scaling = scaling
        self.solver = solver
        self.n_agents = None if n_agents is None else int(n_agents)
        self.grid = grid
        self.cells = cells
        self.diffusivity = float(diffusivity)
        self.lam = float(lam)
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.projection = projection
        if refine is None:
            r = _refinement(grid, cells)
            r *= max(1, -(-int(min_cells) // (grid.shape[0] * r)))
        else:
            r = int(refine)
        if r < 1:
            raise ValueError(f"refine must be ≥ 1, got {refine!r}")
        n_rec = grid.shape[0]
        self.n_fd = n_rec * r
        self._r = r
        length = float(grid.box.lengths[0])
        h = length / self.n_fd
        self._h = h
        # Observation operator: mean over each observed cell of the FD cells in it.
        centers = grid.box.low[0] + (np.arange(self.n_fd) + 0.5) * h
        lo, hi = cells.region.low[0], cells.region.high[0]
        inside = (centers > lo) & (centers < hi)
        which = np.floor((centers - lo) / cells.widths[0]).astype(int)
        self._obs_index = np.where(inside, which, -1)
        self._in = inside
        counts = np.bincount(which[inside], minlength=cells.n_cells)
        if counts.min() < 1:
            raise ValueError("an observed cell holds no finite-difference cell")
        self._obs_counts = counts
        # Time stepping: substeps per snapshot interval.
        gaps = np.diff(self.taus)
        self._substeps = np.maximum(np.ceil(gaps / time_step - 1e-9), 1).astype(int)
        self._steppers: dict[float, FiniteDifferenceHeat] = {}
        self._interval_stepper = []
        for gap, s in zip(gaps, self._substeps):
            key = round(float(gap / s), 15)
            if key not in self._steppers:
                self._steppers[key] = FiniteDifferenceHeat(
                    self.n_fd, length, self.diffusivity, key
                )
            self._interval_stepper.append(self._steppers[key])
        self._vol_o = cells.cell_volume
        self._vol_c = grid.cell_volume
        self.weights, self.penalty_weight = scaling_weights(
            scaling, self.taus, self._vol_o, self._vol_c, n_agents
        )
        # L² gradient of Σ α_k res² with respect to u: jumps 2 α_k / |ω| per snapshot.
        self._jumps = 2.0 * self.weights / self._vol_o
        self._pen = self.lam * self.penalty_weight / self._vol_c
        self.lipschitz = self._lipschitz()
        self.setup_seconds = time.perf_counter() - t0

    # ---------------------------------------------------------- operators
    def _observe(self, u_fd: NDArray) -> NDArray:
        return (
            np.bincount(
                self._obs_index[self._in],
                weights=u_fd[self._in],
                minlength=self.cells.n_cells,
            )
            / self._obs_counts
        )

    def _observe_adjoint(self, r: NDArray) -> NDArray:
        out = np.zeros(self.n_fd)
        out[self._in] = r[self._obs_index[self._in]]
        return out

    def forward(self, density: NDArray) -> NDArray:
        """Cell averages ⟨u(t_k)⟩_ω (K, n_obs) of the FD solution from u_T on the grid."""
        u = np.repeat(np.asarray(density, dtype=np.float64), self._r)
        out = np.empty((self.taus.size, self.cells.n_cells))
        out[0] = self._observe(u)
        for k, (stepper, s) in enumerate(
            zip(self._interval_stepper, self._substeps), start=1
        ):
            u = stepper.step(u, int(s))
            out[k] = self._observe(u)
        return out

    def _adjoint(self, residual: NDArray) -> NDArray:
        """p(T1) restricted to the grid (cell means) for residuals (K, n_obs)."""
        p = self._jumps[-1] * self._observe_adjoint(residual[-1])
        for k in range(self.taus.size - 2, -1, -1):
            p = self._interval_stepper[k].step(p, int(self._substeps[k]))
            p = p + self._jumps[k] * self._observe_adjoint(residual[k])
        return p.reshape(-1, self._r).mean(axis=1)

    def objective_and_gradient(
        self, density: ArrayLike, data: NDArray
    ) -> tuple[float, NDArray]:
        """J(u) and its L² gradient on the grid, for observed densities (K, n_obs)."""
        u = np.asarray(density, dtype=np.float64)
        res = self.forward(u) - data
        j = float((self.weights[:, None] * res**2).sum())
        j += self.lam * self.penalty_weight * float((u**2).sum())
        g = self._adjoint(res) + 2.0 * self._pen * u
        return j, g

    def _lipschitz(self, n_iter: int = 30) -> float:
        """L = 2 (‖A‖² + λ) by power iteration on the data term's Hessian."""
        # A deterministic start with components along every cosine mode.
        x = (np.arange(self.grid.n_cells) + 0.5) / self.grid.n_cells
        v = 1.0 + 0.5 * np.sin(7.3 * x) + 0.25 * np.cos(19.1 * x**2)
        norm = 0.0
        for _ in range(n_iter):
            v /= np.sqrt((v**2).sum() * self._vol_c)
            hv = self._adjoint(self.forward(v))  # = 2 A*A v
            norm = float(np.sqrt((hv**2).sum() * self._vol_c))
            v = hv
        return 1.05 * norm + 2.0 * self._pen

    def _project(self, u: NDArray) -> NDArray:
        if self.projection == "nonnegative":
            return np.maximum(u, 0.0)
        return project_simplex(u, 1.0 / self._vol_c)

    # ------------------------------------------------------------------- fit
    def fit(
        self,
        fractions: ArrayLike,
        n_agents: int | None = None,
        initial: ArrayLike | None = None,
    ) -> EstimationResult:
        """Estimate μ_F from observed fractions by projected gradient descent.

        Args:
            fractions: y_ω(t_k), shape (K, n_obs).
            n_agents: N; only checked against the estimator's (``"counts"``).
            initial: Starting density on the grid (uniform by default).

        Returns:
            The :class:`EstimationResult`; ``info`` holds ``iterations``,
            ``converged``, ``objective_history`` and ``seconds``.
        """
        if (
            self.scaling == "counts"
            and n_agents is not None
            and int(n_agents) != self.n_agents
        ):
            raise ValueError(
                f"n_agents = {n_agents} differs from the N = {self.n_agents} this "
                "'counts'-scaled estimator was built for"
            )
        t0 = time.perf_counter()
        y = check_fractions(fractions, self.taus.size, self.cells.n_cells)
        data = y / self._vol_o
        omega = self.grid.n_cells * self._vol_c
        u = (
            np.full(self.grid.n_cells, 1.0 / omega)
            if initial is None
            else np.asarray(initial, dtype=np.float64).copy()
        )
        if u.shape != (self.grid.n_cells,):
            raise ValueError(f"initial must have shape ({self.grid.n_cells},)")
        step = 1.0 / self.lipschitz
        history = []
        converged = False
        it = 0
        v, t_mom = u.copy(), 1.0  # FISTA's extrapolated point and momentum
        for it in range(1, self.max_iter + 1):  # noqa: B007 - reported below
            if self.solver == "pgd":
                j, g = self.objective_and_gradient(u, data)
                new = self._project(u - step * g)
            else:
                j, g = self.objective_and_gradient(v, data)
                new = self._project(v - step * g)
                t_new = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t_mom**2))
                v = new + ((t_mom - 1.0) / t_new) * (new - u)
                t_mom = t_new
            history.append(j)
            change = np.sqrt(((new - u) ** 2).sum())
            u = new
            if change <= self.tol * max(np.sqrt((u**2).sum()), 1e-300):
                converged = True
                break
        res = self.forward(u) - data
        misfit = float((self.weights[:, None] * res**2).sum())
        penalty = self.penalty_weight * float((u**2).sum())
        mass = float(u.sum() * self._vol_c)
        u_out = u / mass if mass > 0 else np.full_like(u, 1.0 / omega)
        return EstimationResult(
            probabilities=u_out * self._vol_c,
            density=u_out,
            lam=self.lam,
            misfit=misfit,
            penalty=penalty,
            method=self.method,
            info={
                "iterations": it,
                "converged": converged,
                "objective_history": np.asarray(history),
                "mass_before_normalising": mass,
                "seconds": time.perf_counter() - t0,
            },
        )
