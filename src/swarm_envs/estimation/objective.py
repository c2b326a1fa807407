"""The estimation objective shared by both estimators, in the integral scaling.

Both estimators solve the paper's regularised problem (its Theorem in Section IV-B)

    min over u_T in H_f, u_T ≥ 0, ∫u_T = 1:
        J(u_T) = ‖Cu − ŷ‖²_{L²(T1,T2; L²(O))} + λ ‖u_T‖²_{L²(Ω)},
        ∂t u = d Δu (Neumann),  u(T1) = u_T,

with H_f the densities that are piecewise constant on the reconstruction grid. The
data are the observed densities ŷ_ω(t) = y_ω(t)/|ω| (fractions over cell volume), so
on a cell Cu is the cell average of u. The integrals are discretised as

    ‖Cu − ŷ‖² ≈ Σ_k w_k Σ_ω |ω| (⟨u(t_k)⟩_ω − ŷ_ω(t_k))²,   ‖u_T‖² = Σ_j |c_j| u_j²,

with trapezoid weights w_k over the snapshot times (Σ_k w_k = T2 − T1). So λ has the
same meaning whatever the number of snapshots or cells: it weighs the squared L² norm
of the density against a time-integrated squared L² misfit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "SCALINGS",
    "EstimationResult",
    "check_fractions",
    "scaling_weights",
    "trapezoid_weights",
]

# Readings of the paper's "‖y − ŷ‖²₂ + λ‖u_T‖²₂" (see :func:`scaling_weights`).
SCALINGS = ("integral", "sum", "fractions", "counts")


def trapezoid_weights(times: ArrayLike) -> NDArray[np.float64]:
    """Trapezoid quadrature weights on the snapshot times (they sum to t_K − t_0).

    A single snapshot gets weight 1 (a pointwise misfit).
    """
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError("times must be a non-empty 1-D array")
    if t.size == 1:
        return np.ones(1)
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError("times must be strictly ascending")
    w = np.zeros(t.size)
    w[:-1] += dt / 2
    w[1:] += dt / 2
    return w


def scaling_weights(
    scaling: str,
    taus: ArrayLike,
    obs_volume: float,
    grid_volume: float,
    n_agents: int | None = None,
) -> tuple[NDArray[np.float64], float]:
    """Snapshot weights and penalty weight of one reading of the paper's objective.

    Every reading is written in the same variables — the model's cell averages
    ⟨u(t_k)⟩_ω and the observed densities ŷ_ω = y_ω/|ω| on each observed cell, the
    density values u_j on the reconstruction cells — as

        J = Σ_k α_k Σ_ω (⟨u(t_k)⟩_ω − ŷ_ω(t_k))² + λ β Σ_j u_j²,

    and the readings differ only in (α_k, β):

    * ``"integral"``: the L²(T1, T2; L²(O)) and L²(Ω) norms, α_k = w_k |ω|
      (trapezoid weights w_k), β = |c|; λ does not depend on the number of snapshots
      or cells;
    * ``"sum"``: a plain sum over snapshots × cells of the density misfit and of
      the squared coefficients of u_T, α_k = 1, β = 1;
    * ``"fractions"``: a plain sum of the misfit in fractions y_ω (= |ω| ŷ_ω),
      α_k = |ω|², β = 1;
    * ``"counts"``: a plain sum of the misfit in agent counts (N y_ω),
      α_k = N² |ω|², β = 1 (needs N).

    Args:
        scaling: One of :data:`SCALINGS`.
        taus: Snapshot times after T1 (K,).
        obs_volume: |ω|.
        grid_volume: |c|, the volume of a reconstruction cell.
        n_agents: N (``"counts"`` only).

    Returns:
        (α (K,), β).

    Raises:
        ValueError: On an unknown scaling, or ``"counts"`` without N.
    """
    ts = np.asarray(taus, dtype=np.float64)
    if scaling == "integral":
        return trapezoid_weights(ts) * obs_volume, float(grid_volume)
    if scaling == "sum":
        return np.ones(ts.size), 1.0
    if scaling == "fractions":
        return np.full(ts.size, obs_volume**2), 1.0
    if scaling == "counts":
        if n_agents is None or not (
            isinstance(n_agents, int | np.integer) and n_agents >= 1
        ):
            raise ValueError(
                f"the 'counts' scaling needs n_agents, a positive integer, got "
                f"{n_agents!r}"
            )
        return np.full(ts.size, (float(n_agents) * obs_volume) ** 2), 1.0
    raise ValueError(f"scaling must be one of {SCALINGS}, got {scaling!r}")


def check_fractions(fractions: ArrayLike, n_times: int, n_cells: int) -> NDArray:
    """Validate observed fractions (n_times, n_cells): finite, in [0, 1], rows ≤ 1.

    Raises:
        ValueError: On empty data, a wrong shape, NaN/inf or values outside [0, 1].
    """
    y = np.asarray(fractions, dtype=np.float64)
    if y.size == 0:
        raise ValueError("no data: the fractions array is empty")
    if y.shape != (n_times, n_cells):
        raise ValueError(
            f"fractions must have shape ({n_times} snapshots, {n_cells} cells), got "
            f"{y.shape}"
        )
    if not np.isfinite(y).all():
        raise ValueError("fractions contain NaN or inf")
    if y.min() < 0 or y.max() > 1 or y.sum(-1).max() > 1 + 1e-6:
        raise ValueError("fractions must lie in [0, 1] and sum to at most 1 per time")
    return y


@dataclass
class EstimationResult:
    """An estimate of μ_F on the reconstruction grid.

    Attributes:
        probabilities: Cell probabilities p̂_j = |c_j| û_j (n_cells,), ≥ 0, sum 1.
        density: The density û on each cell (n_cells,).
        lam: The regularisation weight λ used (integral scaling).
        misfit: The misfit term of the minimiser in the estimator's reading (for
            ``"integral"``, the discretised time–space integral ‖Cu − ŷ‖²).
        penalty: The penalty term (without λ) of the minimiser — ‖u‖²_{L²(Ω)} for
            the L² prior in the integral reading; with the constraint u ≥ 0 alone
            the minimiser may have mass below 1 before ``density`` is normalised.
        method: ``"spectral"``, ``"adjoint"`` or ``"identification"``.
        info: Method-specific details (λ-rule curve, iterations, …).
        std: Per-cell standard deviation of ``probabilities`` (n_cells,), where the
            estimator provides one (the Gaussian posterior), else None.
    """

    probabilities: NDArray[np.float64]
    density: NDArray[np.float64]
    lam: float
    misfit: float
    penalty: float
    method: str
    info: dict[str, Any] = field(default_factory=dict)
    std: NDArray[np.float64] | None = None

    @property
    def objective(self) -> float:
        """J = misfit + λ · penalty, the objective at the minimiser."""
        return self.misfit + self.lam * self.penalty
