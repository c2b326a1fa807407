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

__all__ = ["EstimationResult", "check_fractions", "trapezoid_weights"]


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
        misfit: ‖Cu − ŷ‖² of the minimiser (the discretised time–space integral).
        penalty: ‖u‖²_{L²(Ω)} of the minimiser (which, with the constraint u ≥ 0
            alone, may have mass below 1 before ``density`` is normalised).
        method: ``"spectral"`` or ``"adjoint"``.
        info: Method-specific details (λ-rule curve, iterations, …).
    """

    probabilities: NDArray[np.float64]
    density: NDArray[np.float64]
    lam: float
    misfit: float
    penalty: float
    method: str
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def objective(self) -> float:
        """J = misfit + λ · penalty, the objective at the minimiser."""
        return self.misfit + self.lam * self.penalty
