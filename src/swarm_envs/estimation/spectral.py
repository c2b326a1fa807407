"""The fast estimator: the estimation problem as one small constrained least squares.

The Neumann heat semigroup is diagonal in the cosine basis, so the map from the
unknown density u_T (piecewise constant on the reconstruction grid, values u_j) to
the observed cell averages ⟨u(t_k)⟩_ω is a dense matrix known in closed form
(:func:`~swarm_envs.estimation.heat.heat_forward_matrix`). With the integral scaling
of :mod:`~swarm_envs.estimation.objective`, the paper's objective becomes

    J(u) = ‖A u − b‖² + λ ‖u‖²_{L²(Ω)},   u ≥ 0,   Σ_j |c_j| u_j = 1,

with rows of A and b weighted by sqrt(w_k |ω|). It is solved as non-negative least
squares (``scipy.optimize.nnls``) on the stacked system [A; sqrt(λ) I; μ·mass row]
(the equality by a heavy weight μ, then an exact rescaling), after one QR of A so
that the NNLS problem has only 2n + 1 rows. ``constraint="nonnegative"`` drops the
mass row: the paper's constraint set u ≥ 0, as the adjoint estimator's default.

λ is chosen by a rule, computed in closed form from one SVD of the problem with the
mass constraint but without the sign constraint:

* ``"gcv"`` — generalised cross-validation, min m ‖r_λ‖² / (m − dof(λ))²;
* ``"discrepancy"`` — Morozov's principle: ‖r_λ‖² = τ δ², with the multinomial noise
  level δ² = Σ_k w_k Σ_ω y_ω(1 − y_ω) / (N |ω|) (needs N);
* ``"lcurve"`` — the corner (maximum curvature) of (log ‖r_λ‖, log ‖u_λ − ū‖);
* ``"evidence"`` — the marginal likelihood of the Gaussian model: the prior and
  white noise of unknown level (closed form in the SVD); given N (and equally spaced
  snapshots), then refitted with the count noise of N independent agents along each
  singular direction (see ``_correlated_evidence``): consecutive snapshots see the
  same agents, so the noise along the smooth directions that carry the estimate is
  larger than white noise of the same total, and the white evidence undersmooths;
* a number — a fixed λ (the paper used 0.1).

**Priors.** ``prior="l2"`` is the paper's ‖u‖²_{L²}. ``"h1"`` and ``"h2"`` weigh the
cosine coefficients a_n = ∫u φ_n of u by the Laplacian's eigenvalues,
Σ_n μ_n^s a_n² with μ_n = Σ_axes (n π / L)², s = 1 (‖∇u‖², the H¹ seminorm) or s = 2
(‖Δu‖²): a smoothness prior matched to the heat semigroup, whose mode n is damped by
exp(−d μ_n τ) in the data. On the grid the coefficients are those of the discrete
cosine transform of the cell values. The constant mode is not penalised; the mass
constraint fixes it.

**Error bars.** With the prior read as a Gaussian (z ~ N(0, τ² I) in the whitened
coefficients), the error of the linear estimate (mass constraint, no sign
constraint) has a smoothing-bias part, from τ², and a noise part; with N given the
noise part is the exact covariance of the estimate under the count noise of N
independent agents (plugged in at the estimate), otherwise that of white noise.
:meth:`SpectralEstimator.fit` returns the per-cell standard deviation of the cell
probabilities in ``EstimationResult.std`` (times ``std_inflation``, 1 by default).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.optimize as so
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import CellGrid
from swarm_envs.estimation.data import ObservedCells, check_observed_free
from swarm_envs.estimation.domain_heat import DomainHeat, default_fv_shape
from swarm_envs.estimation.heat import (
    cosine_cell_integrals,
    heat_forward_matrix,
    heat_transfer,
)
from swarm_envs.estimation.objective import (
    EstimationResult,
    check_fractions,
    scaling_weights,
)

__all__ = [
    "CONSTRAINTS",
    "LAMBDA_RULES",
    "PRIORS",
    "SpectralEstimator",
    "check_lambda",
    "cosine_basis",
    "prior_weights",
]

LAMBDA_RULES = ("gcv", "discrepancy", "lcurve", "evidence")
CONSTRAINTS = ("simplex", "nonnegative")
PRIORS = ("l2", "h1", "h2")
_PRIOR_POWER = {"l2": 0, "h1": 1, "h2": 2}


def _dct_matrix(n: int) -> NDArray[np.float64]:
    """Orthonormal DCT-II basis on n cells: column m is the discrete cosine mode m."""
    j = np.arange(n)[:, None] + 0.5
    m = np.arange(n)[None, :]
    out = np.cos(np.pi * m * j / n) * np.sqrt(2.0 / n)
    out[:, 0] = 1.0 / np.sqrt(n)
    return out


def cosine_basis(grid: CellGrid) -> NDArray[np.float64]:
    """Orthonormal discrete cosine modes on the cells of a grid (n_cells × n_cells).

    Column order is C order over the per-axis mode numbers (mode 0 = constant first).
    """
    out = _dct_matrix(grid.shape[0])
    for n in grid.shape[1:]:
        out = np.asarray(np.kron(out, _dct_matrix(n)), dtype=np.float64)
    return out


def prior_weights(grid: CellGrid, prior: str) -> NDArray[np.float64]:
    """Penalty weight μ_n^s of each cosine mode (C order), μ_n the eigenvalue of −Δ."""
    if prior not in PRIORS:
        raise ValueError(f"prior must be one of {PRIORS}, got {prior!r}")
    power = _PRIOR_POWER[prior]
    if power == 0:
        return np.ones(grid.n_cells)
    mu = np.zeros(())
    for n, length in zip(grid.shape, grid.box.lengths):
        mu = np.add.outer(mu, (np.arange(n) * np.pi / length) ** 2)
    return mu.ravel() ** power


def observed_transfer(
    cells: CellGrid, domain: Any, taus: ArrayLike, diffusivity: float
) -> NDArray[np.float64]:
    """Probabilities T(τ)[i, j] that an agent uniform in cell j is in cell i after τ.

    The cells lie in a sub-box of the domain (the walls are the domain's); the
    result is the product over the axes of the 1-D transfer matrices.

    Returns:
        Array (K, n_cells, n_cells).
    """
    per_axis = [
        heat_transfer(
            cells.edges(a),
            cells.edges(a),
            domain.low[a],
            domain.lengths[a],
            taus,
            diffusivity,
        )
        for a in range(cells.dim)
    ]
    out = per_axis[0]
    for t in per_axis[1:]:
        k = out.shape[0]
        out = np.einsum("kij,kab->kiajb", out, t).reshape(
            k, out.shape[1] * t.shape[1], out.shape[2] * t.shape[2]
        )
    return out


def check_lambda(lam: str | float) -> str | float:
    """Validate a λ rule name or a fixed λ > 0."""
    if isinstance(lam, str):
        if lam not in LAMBDA_RULES:
            raise ValueError(
                f"lam must be a number > 0 or one of {LAMBDA_RULES}, got {lam!r}"
            )
        return lam
    try:
        v = float(lam)
    except (TypeError, ValueError):
        raise ValueError(f"lam must be a number > 0 or one of {LAMBDA_RULES}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"a fixed lam must be > 0 and finite, got {lam!r}")
    return v


def check_setup(
    grid: CellGrid, cells: ObservedCells, taus: ArrayLike, diffusivity: float
) -> NDArray[np.float64]:
    """Validate the shared estimator inputs and return the taus as an array."""
    if not isinstance(grid, CellGrid):
        raise ValueError(f"grid must be a CellGrid, got {type(grid).__name__}")
    if not isinstance(cells, ObservedCells):
        raise ValueError(f"cells must be ObservedCells, got {type(cells).__name__}")
    if grid.box != cells.domain:
        raise ValueError(
            f"grid is on {grid.box} but the observed cells on {cells.domain}"
        )
    ts = np.asarray(taus, dtype=np.float64)
    if ts.ndim != 1 or ts.size == 0:
        raise ValueError(
            "taus must be a non-empty 1-D array of snapshot times after T1"
        )
    if not np.isfinite(ts).all() or ts[0] < 0 or np.any(np.diff(ts) <= 0):
        raise ValueError("taus must be finite, ≥ 0 and strictly ascending")
    if not (np.isfinite(diffusivity) and diffusivity > 0):
        raise ValueError(f"diffusivity must be > 0, got {diffusivity!r}")
    return ts


class SpectralEstimator:
    """Fast estimator of μ_F from observed counts (1-D, 2-D or 3-D boxes).

    Build it once per setting (grid, cells, snapshot times, d); :meth:`fit` then
    costs one QR-reduced NNLS solve plus the λ rule (a few milliseconds).

    Args:
        grid: Reconstruction grid over Ω (the basis H_f of cell indicators).
        cells: The observed cells of O.
        taus: Snapshot times after T1 (t_k − T1), ascending, ≥ 0.
        diffusivity: d of the dispersion phase.
        lam: λ rule (``"evidence"``, the default; ``"gcv"``, ``"discrepancy"``,
            ``"lcurve"``) or a fixed λ > 0.
        lam_bounds: Search range of the λ rules; by default (1e-8, 1e2) divided by
            the largest and the smallest positive mode weight of the prior.
        noise_factor: τ of the discrepancy principle (target ‖r‖² = τ δ²).
        constraint: ``"simplex"`` (u ≥ 0 and ∫u = 1, the default) or
            ``"nonnegative"`` (u ≥ 0 only, the paper's constraint set; the estimate
            is normalised afterwards, as the adjoint estimator's is).
        prior: ``"h2"`` (default: Σ μ_n² a_n², i.e. ‖Δu‖²), ``"h1"`` (‖∇u‖²) or
            ``"l2"`` (the paper's ‖u‖²); see the module docstring.
        scaling: Reading of the objective (see
            :func:`~swarm_envs.estimation.objective.scaling_weights`); the λ rules
            are insensitive to it, a fixed λ is not.
        n_agents: N, for the ``"counts"`` scaling only.
        std_inflation: Factor on the posterior standard deviation (1: as computed).

    Example:
        >>> from swarm_envs.core import as_field
        >>> from swarm_envs.estimation import simulate_counts
        >>> rec = simulate_counts(as_field("sin", dim=1), n_agents=1000, rng=0)
        >>> est = SpectralEstimator(CellGrid(rec.cells.domain, 50), rec.cells,
        ...                         rec.taus, rec.diffusivity)
        >>> p = est.fit(rec.fractions, n_agents=rec.n_agents).probabilities
    """

    method = "spectral"

    def __init__(
        self,
        grid: CellGrid,
        cells: ObservedCells,
        taus: ArrayLike,
        diffusivity: float,
        lam: str | float = "evidence",
        lam_bounds: tuple[float, float] | None = None,
        noise_factor: float = 1.0,
        constraint: str = "simplex",
        prior: str = "h2",
        scaling: str = "integral",
        n_agents: int | None = None,
        std_inflation: float = 1.0,
        domain: Any = None,
        fv_shape: int | tuple[int, ...] | None = None,
    ) -> None:
        self.taus = check_setup(grid, cells, taus, diffusivity)
        # A domain with walls: the semigroup from finite volumes on its free cells
        # (see the module docstring); a Box or None: the cosine series.
        self.domain = None if getattr(domain, "is_box", True) else domain
        model = None
        if self.domain is not None:
            model = _DomainModel(
                self.domain, grid, cells, self.taus, diffusivity, fv_shape
            )
        if prior not in PRIORS:
            raise ValueError(f"prior must be one of {PRIORS}, got {prior!r}")
        if prior != "l2" and constraint != "simplex":
            raise ValueError(
                f"prior {prior!r} leaves the constant mode free: it needs "
                "constraint='simplex' (mass one)"
            )
        if not (np.isfinite(std_inflation) and std_inflation > 0):
            raise ValueError(f"std_inflation must be > 0, got {std_inflation!r}")
        self.prior = prior
        self.scaling = scaling
        self.std_inflation = float(std_inflation)
        self.lam = check_lambda(lam)
        if lam_bounds is None:  # (1e-8, 1e2) relative to the prior's mode weights
            if model is not None:
                w_all = model.prior_weights(prior)
            else:
                w_all = prior_weights(grid, prior) if prior in PRIORS else np.ones(1)
            w_pos = w_all[w_all > 0]
            lam_bounds = (1e-8 / float(w_pos.max()), 1e2 / float(w_pos.min()))
        lo, hi = (float(v) for v in lam_bounds)
        if not (0 < lo < hi < np.inf):
            raise ValueError(
                f"lam_bounds must satisfy 0 < low < high, got {lam_bounds}"
            )
        if not (np.isfinite(noise_factor) and noise_factor > 0):
            raise ValueError(f"noise_factor must be > 0, got {noise_factor!r}")
        if constraint not in CONSTRAINTS:
            raise ValueError(
                f"constraint must be one of {CONSTRAINTS}, got {constraint!r}"
            )
        self.constraint = constraint
        self.lam_bounds = (lo, hi)
        self.noise_factor = float(noise_factor)
        self.grid = grid
        self.cells = cells
        self.diffusivity = float(diffusivity)
        t0 = time.perf_counter()
        #: Cells of the grid that are unknowns (those with free volume on a domain
        #: with walls; None: all of them).
        self.active: NDArray[np.intp] | None = None
        self._vol_c: Any
        if model is None:
            self.forward = heat_forward_matrix(
                grid, cells.all_edges(), self.taus, diffusivity
            )
            n = grid.n_cells
            self._vol_c = grid.cell_volume
        else:
            self.forward = model.forward
            self.active = model.active
            n = model.active.size
            self._vol_c = model.volume  # free volume of each unknown cell
        self._vol_o = cells.cell_volume
        alpha, beta = scaling_weights(
            scaling, self.taus, self._vol_o, grid.cell_volume, n_agents
        )
        self.n_agents = None if n_agents is None else int(n_agents)
        # Any reading is the integral one with rescaled rows and λ: rows sqrt(α_k),
        # and λ β Σu² = (λ β / |c|) ‖s‖² with s = sqrt(|c|) u.
        self.weights = alpha
        self._lam_factor = beta / grid.cell_volume
        self._row_scale = np.broadcast_to(
            np.sqrt(alpha)[:, None], (self.taus.size, cells.n_cells)
        )
        # Rows of A act on u; in s = sqrt(|c|) u the penalty is ‖s‖² and u ≥ 0 ⇔ s ≥ 0.
        a = (self.forward * self._row_scale[:, :, None]).reshape(-1, n)
        self.matrix = a
        self._q, self._r = np.linalg.qr(a / np.sqrt(self._vol_c))
        self._e = np.broadcast_to(np.sqrt(self._vol_c), (n,)).copy()  # e·s = mass
        self._omega = (  # |Ω| (of the free space)
            n * self._vol_c if model is None else float(np.sum(self._vol_c))
        )
        # The penalty is ‖L s‖² with L = diag(sqrt(w)) Φᵀ (Φ the cosine modes; for
        # the L² prior L = I). Mode 0 is the constant, ∝ e: the mass row fixes it.
        if prior == "l2":
            self._penalty_root = np.eye(n)
        else:
            if model is None:
                w, modes = prior_weights(grid, prior), cosine_basis(grid)
            else:  # the eigenmodes of the Neumann Laplacian on the free cells
                w, modes = model.prior_weights(prior), model.modes
            self._penalty_root = np.sqrt(w)[:, None] * modes.T
        if constraint == "simplex":
            self._s0 = self._e / self._omega  # uniform density: min norm, mass 1
            if prior == "l2":
                basis = np.linalg.qr(self._e[:, None], mode="complete")[0]
                z = basis[:, 1:]  # orthonormal complement of e
            else:  # whitened coordinates: s = s0 + Z z with penalty ‖z‖²
                z = modes[:, 1:] / np.sqrt(w[1:])
        else:
            self._s0 = np.zeros(n)
            z = np.eye(n)
        self._z = z
        self._u, self._sv, self._vt = np.linalg.svd(self._r @ z, full_matrices=False)
        self._rs0 = self._r @ self._s0
        self._zv = self._z @ self._vt.T  # posterior directions in s
        # Heat transfer between the observed cells over ℓ snapshot intervals, for
        # the count-noise covariance (equally spaced snapshots only).
        gaps = np.diff(self.taus)
        self._lags: NDArray[np.float64] | None = None
        if gaps.size and np.allclose(gaps, gaps[0], rtol=1e-9, atol=0.0):
            obs_grid = CellGrid(cells.region, cells.shape)
            lag_taus = gaps[0] * np.arange(1, self.taus.size)
            if model is None:
                self._lags = np.stack(
                    [observed_transfer(obs_grid, grid.box, lag_taus, diffusivity)]
                )[0]
            else:
                self._lags = model.observed_transfer(lag_taus)
        # In 1-D the same sums run over the cosine modes of T_ℓ = Σ_n ρ_n^ℓ c_n c_nᵀ
        # / |ω| (ρ_n = exp(−d μ_n Δτ)), which turns the K² lag sum into K
        # recursions per mode.
        self._modal: tuple[NDArray, NDArray] | None = None
        if (
            self._lags is not None
            and model is None
            and grid.dim == 1
            and 4 * self._lags.shape[0] < self.taus.size * cells.n_cells
        ):
            length, low = float(grid.box.lengths[0]), float(grid.box.low[0])
            rate = diffusivity * (np.pi / length) ** 2 * float(gaps[0])
            n_modes = int(np.ceil(np.sqrt(39.2 / rate))) + 2  # ρ_n < 1e-17 beyond
            c = cosine_cell_integrals(cells.edges(0), low, length, n_modes)
            rho = np.exp(-rate * np.arange(n_modes) ** 2)
            self._modal = (c, rho)
        self.setup_seconds = time.perf_counter() - t0

    # ----------------------------------------------------------------- data
    @property
    def n_rows(self) -> int:
        """Number of data rows m = K · n_obs."""
        return self.matrix.shape[0]

    def data_vector(self, fractions: ArrayLike) -> NDArray[np.float64]:
        """b: observed densities y/|ω| weighted by sqrt(w_k |ω|), flattened."""
        y = check_fractions(fractions, self.taus.size, self.cells.n_cells)
        return (y / self._vol_o * self._row_scale).ravel()

    def noise_level(self, fractions: ArrayLike, n_agents: int) -> float:
        """δ² = Σ_k α_k Σ_ω y(1 − y) / (N |ω|²): the expected ‖noise‖² (multinomial)."""
        y = check_fractions(fractions, self.taus.size, self.cells.n_cells)
        if not (isinstance(n_agents, int | np.integer) and n_agents >= 1):
            raise ValueError(f"n_agents must be a positive integer, got {n_agents!r}")
        var = y * (1 - y) / (n_agents * self._vol_o**2)  # of the observed densities
        return float((self.weights[:, None] * var).sum())

    # ------------------------------------------------------- λ rule curves
    def _curves(self, b: NDArray, lams: NDArray) -> dict[str, NDArray]:
        qb = self._q.T @ b
        out2 = max(float(b @ b - qb @ qb), 0.0)
        c = qb - self._rs0
        beta = self._u.T @ c
        in2 = max(float(c @ c - beta @ beta), 0.0)
        s2 = self._sv**2
        # λ in the estimator's reading → λ of the whitened integral problem.
        lam = np.asarray(lams, dtype=np.float64)[:, None] * self._lam_factor
        filt = lam / (s2 + lam)
        res2 = ((filt * beta) ** 2).sum(1) + in2 + out2
        norm2 = ((self._sv * beta / (s2 + lam)) ** 2).sum(1)
        dof = (s2 / (s2 + lam)).sum(1)
        # Gaussian model b = M z + e, z ~ N(0, σ²/λ), e ~ N(0, σ²): with σ² at its
        # maximum-likelihood value q/m, −2 log evidence = m log q + Σ log(1 + s²/λ)
        # up to constants.
        q = (beta**2 * filt).sum(1) + in2 + out2
        m = self.n_rows
        evid = m * np.log(np.maximum(q, 1e-300)) + np.log1p(s2 / lam).sum(1)
        return {"res2": res2, "norm2": norm2, "dof": dof, "q": q, "evidence": evid}

    def choose_lambda(
        self,
        fractions: ArrayLike,
        n_agents: int | None = None,
        rule: str | float | None = None,
    ) -> tuple[float, dict[str, Any]]:
        """λ by a rule, or a fixed λ (the estimator's own by default).

        Returns:
            (λ, details) with the rule's curve on a log grid of λ.
        """
        rule = self.lam if rule is None else check_lambda(rule)
        if not isinstance(rule, str):
            return float(rule), {"rule": "fixed"}
        b = self.data_vector(fractions)
        lo, hi = np.log10(self.lam_bounds)
        grid = np.logspace(lo, hi, 241)
        cur = self._curves(b, grid)
        m = self.n_rows
        info: dict[str, Any] = {"rule": rule, "lams": grid}
        if rule == "gcv":
            score = m * cur["res2"] / np.maximum(m - cur["dof"], 1e-12) ** 2
            i = int(np.argmin(score))
            a, c = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]

            def gcv(loglam: float) -> float:
                cv = self._curves(b, np.array([10.0**loglam]))
                return float(m * cv["res2"][0] / max(m - cv["dof"][0], 1e-12) ** 2)

            if a < c:
                opt = so.minimize_scalar(
                    gcv, bounds=(np.log10(a), np.log10(c)), method="bounded"
                )
                lam = float(10.0**opt.x) if opt.fun <= score[i] else float(grid[i])
            else:
                lam = float(grid[i])
            info["score"] = score
            return lam, info
        if rule == "discrepancy":
            if n_agents is None:
                raise ValueError(
                    "the discrepancy rule needs n_agents (the noise level)"
                )
            target = self.noise_factor * self.noise_level(fractions, n_agents)
            info["target"] = target
            info["score"] = cur["res2"]
            if cur["res2"][0] >= target:
                return float(grid[0]), info
            if cur["res2"][-1] <= target:
                return float(grid[-1]), info

            def gap(loglam: float) -> float:
                return float(
                    self._curves(b, np.array([10.0**loglam]))["res2"][0] - target
                )

            root = so.brentq(gap, lo, hi, xtol=1e-6)
            return float(10.0**root), info
        if rule == "evidence":
            score = cur["evidence"]
            i = int(np.argmin(score))

            def neg_evidence(loglam: float) -> float:
                return float(self._curves(b, np.array([10.0**loglam]))["evidence"][0])

            a, c = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
            lam = float(grid[i])
            if a < c:
                opt = so.minimize_scalar(
                    neg_evidence, bounds=(np.log10(a), np.log10(c)), method="bounded"
                )
                if opt.fun <= score[i]:
                    lam = float(10.0**opt.x)
            info["score"] = score
            if n_agents is not None and self._lags is not None:
                return self._correlated_evidence(b, lam, int(n_agents), info)
            return lam, info
        # L-curve: maximum signed curvature of (log ‖r‖, log ‖v‖) in t = log λ.
        x = 0.5 * np.log(np.maximum(cur["res2"], 1e-300))
        y = 0.5 * np.log(np.maximum(cur["norm2"], 1e-300))
        t = np.log(grid)
        dx, dy = np.gradient(x, t), np.gradient(y, t)
        ddx, ddy = np.gradient(dx, t), np.gradient(dy, t)
        kappa = (dx * ddy - dy * ddx) / np.maximum((dx**2 + dy**2) ** 1.5, 1e-300)
        kappa[[0, -1]] = -np.inf
        info["score"] = kappa
        return float(grid[int(np.argmax(kappa))]), info

    def _correlated_evidence(
        self, b: NDArray[np.float64], lam_white: float, n_agents: int, info: dict
    ) -> tuple[float, dict[str, Any]]:
        """The evidence with the count noise of N agents instead of white noise.

        Along the i-th singular direction d_i of the problem the data component
        β_i has variance τ² s_i² + v_i, v_i = d_iᵀ Σ_b d_i the count-noise variance
        there (computed as in :meth:`posterior_std`, with the white-evidence fit as
        the plug-in density). Agents seen at consecutive snapshots make v_i far
        larger than the white σ² along the smooth directions that carry the
        estimate, so the white evidence undersmooths. τ² maximises
        Σ_i −log(τ² s_i² + v_i) − β_i²/(τ² s_i² + v_i); the single λ of the solver
        is then the mean v_i over the resolved directions (s_i² τ² ≥ v_i) over τ².
        """
        lam_w = lam_white * self._lam_factor
        pilot = self._solve(b, lam_white)
        dirs = (self._q @ self._u).T  # (r, m): the singular directions in b
        v = self._count_noise(dirs, pilot, n_agents)
        v = np.maximum(v, 1e-300)
        beta = self._u.T @ (self._q.T @ b - self._rs0)
        s2 = self._sv**2

        def nll(log_tau2: float) -> float:
            var = np.exp(log_tau2) * s2 + v
            return float((np.log(var) + beta**2 / var).sum())

        t0 = np.log(float(np.median(v)) / lam_w)
        opt = so.minimize_scalar(nll, bounds=(t0 - 25, t0 + 25), method="bounded")
        tau2 = float(np.exp(opt.x))
        resolved = s2 * tau2 >= v
        v_bar = float(v[resolved].mean() if resolved.any() else v.mean())
        lo, hi = self.lam_bounds
        lam = float(np.clip(v_bar / tau2 / self._lam_factor, lo, hi))
        white_sigma2 = float(self._curves(b, np.array([lam_white]))["q"][0])
        info.update(
            rule="evidence",
            noise="agents",
            white_lam=lam_white,
            prior_var=tau2,
            noise_inflation=float(np.median(v)) / (white_sigma2 / self.n_rows),
        )
        return lam, info

    # --------------------------------------------------------------- solve
    def solve(
        self, fractions: ArrayLike, lam: float, normalise: bool = True
    ) -> NDArray[np.float64]:
        """The constrained minimiser (densities on the grid) for λ.

        With ``constraint="nonnegative"`` the minimiser's mass is free;
        ``normalise`` (default) rescales it to 1, otherwise it is returned as is.
        """
        return self.solve_from_vector(self.data_vector(fractions), lam, normalise)

    def solve_from_vector(
        self, b: NDArray[np.float64], lam: float, normalise: bool = True
    ) -> NDArray[np.float64]:
        """:meth:`solve` for a weighted data vector b (:meth:`data_vector`)."""
        return self._expand(self._solve(b, lam, normalise))

    def _expand(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Values on the unknown cells → the whole grid (0 on cells without free space)."""
        if self.active is None:
            return values
        out = np.zeros(self.grid.n_cells)
        out[self.active] = values
        return out

    def _restrict(self, values: ArrayLike) -> NDArray[np.float64]:
        """Values on the whole grid (or already on the unknowns) → the unknowns."""
        v = np.asarray(values, dtype=np.float64)
        if self.active is not None and v.shape == (self.grid.n_cells,):
            return v[self.active]
        return v

    def _mass(self, u: NDArray[np.float64]) -> float:
        if self.active is None:
            return float(u.sum() * self._vol_c)
        return float((u * self._vol_c).sum())

    def _solve(
        self, b: NDArray[np.float64], lam: float, normalise: bool = True
    ) -> NDArray[np.float64]:
        """:meth:`solve_from_vector` on the unknown cells only."""
        n = self._r.shape[1]
        qb = self._q.T @ b
        pen = np.sqrt(lam * self._lam_factor) * self._penalty_root
        if self.constraint == "simplex":
            mu = 1e3 * max(float(np.abs(self._r).max()), float(np.abs(pen).max()), 1.0)
            mat = np.vstack([self._r, pen, mu * self._e[None, :]])
            rhs = np.concatenate([qb, np.zeros(n), [mu]])
        else:
            mat = np.vstack([self._r, pen])
            rhs = np.concatenate([qb, np.zeros(n)])
        s, _ = so.nnls(mat, rhs, maxiter=50 * n)
        u = s / np.sqrt(self._vol_c)
        if not normalise and self.constraint == "nonnegative":
            return u
        mass = self._mass(u)
        if not mass > 0:  # only u = 0 (no data mass at all): the uniform guess
            return np.full(n, 1.0 / self._omega)
        return u / mass

    def fit(
        self,
        fractions: ArrayLike,
        n_agents: int | None = None,
        lam: str | float | None = None,
    ) -> EstimationResult:
        """Estimate μ_F from observed fractions.

        Args:
            fractions: y_ω(t_k), shape (K, n_obs), as in ``CountRecord.fractions``.
            n_agents: N (needed by the discrepancy rule only).
            lam: Override the estimator's λ rule or value for this fit.

        Returns:
            The :class:`EstimationResult` (cell probabilities sum to 1).
        """
        t0 = time.perf_counter()
        lam_v, info = self.choose_lambda(fractions, n_agents, lam)
        b = self.data_vector(fractions)
        u_min = self._solve(b, lam_v, normalise=False)
        mass = self._mass(u_min)
        u = u_min / mass if mass > 0 else np.full(u_min.size, 1.0 / self._omega)
        r = self.matrix @ u_min - b
        std, sigma2 = self.posterior_std(b, lam_v, u, n_agents, info.get("prior_var"))
        info["seconds"] = time.perf_counter() - t0
        info["mass_before_normalising"] = mass
        info["noise_variance"] = sigma2
        return EstimationResult(
            probabilities=self._expand(u * self._vol_c),
            density=self._expand(u),
            lam=lam_v,
            misfit=float(r @ r),
            penalty=self.penalty(u_min),
            method=self.method,
            info=info,
            std=self._expand(std),
        )

    def posterior_std(
        self,
        b: NDArray[np.float64],
        lam: float,
        density: NDArray[np.float64] | None = None,
        n_agents: int | None = None,
        prior_var: float | None = None,
    ) -> tuple[NDArray[np.float64], float]:
        """Per-cell posterior std of the cell probabilities, and the noise level σ².

        The linear-Gaussian posterior of the problem without the sign constraint,
        cov(z) = σ² (MᵀM + λI)⁻¹ in the whitened coefficients, is the sum of a
        prior (smoothing-bias) part σ²/λ · V diag(λ²/(s² + λ)²) Vᵀ and a noise part
        σ² V diag(s²/(s² + λ)²) Vᵀ; σ² = q(λ)/m is the maximum-likelihood noise
        level (see the module docstring). With ``density`` and ``n_agents`` (and
        equally spaced snapshots) the noise part is instead the exact covariance of
        the linear estimate under the count noise of N independent agents started
        from ``density``, whose snapshots are correlated in time (an agent seen in
        a cell is likely seen nearby at the next snapshot); the white-noise part
        under-covers. The result is multiplied by ``std_inflation``.

        Args:
            b: The weighted data vector (:meth:`data_vector`).
            lam: λ in the estimator's reading.
            density: The estimated density at T1 (plugged into the noise model).
            n_agents: N.
            prior_var: τ², the prior variance of the whitened coefficients (by
                default σ²/λ; the correlated evidence rule fits it directly).
        """
        cur = self._curves(b, np.array([lam]))
        sigma2 = float(cur["q"][0]) / self.n_rows
        lam_eff = lam * self._lam_factor
        s2 = self._sv**2
        tau2 = sigma2 / lam_eff if prior_var is None else float(prior_var)
        bias = (self._zv**2 * (lam_eff**2 / (s2 + lam_eff) ** 2)).sum(1) * tau2
        if density is None or n_agents is None or self._lags is None:
            noise = (self._zv**2 * (s2 / (s2 + lam_eff) ** 2)).sum(1) * sigma2
        else:
            noise = self._agent_noise(lam_eff, self._restrict(density), int(n_agents))
        var = (bias + noise) * self._vol_c
        return self.std_inflation * np.sqrt(var), sigma2

    def _agent_noise(
        self, lam_eff: float, density: NDArray[np.float64], n_agents: int
    ) -> NDArray[np.float64]:
        """diag(G Σ Gᵀ) in s for the linear estimate s = G b, Σ the count noise.

        An agent is in cell j at t_k with probability m_k(j) (the model's fractions
        from ``density``) and, given that, in cell i at t_{k+ℓ} with probability
        T_ℓ[i, j] (the heat transfer between observed cells over ℓ intervals, the
        agent taken uniform in its cell). So the fractions have covariance
        (P − m mᵀ)/N with P[(k, j), (k + ℓ, i)] = m_k(j) T_ℓ[i, j].
        """
        # G = Z V diag(s/(s² + λ)) Uᵀ Qᵀ, acting on b = sqrt(α_k) y / |ω|.
        filt = self._sv / (self._sv**2 + lam_eff)
        g = (self._zv * filt) @ self._u.T @ self._q.T  # (n, m)
        return self._count_noise(g, density, n_agents)

    def _count_noise(
        self, g: NDArray[np.float64], density: NDArray[np.float64], n_agents: int
    ) -> NDArray[np.float64]:
        """diag(g Σ_b gᵀ) for rows g (a, m) acting on b, Σ_b the count noise of b."""
        k, n_obs = self.taus.size, self.cells.n_cells
        m = np.clip(
            np.einsum("kin,n->ki", self.forward, density) * self._vol_o, 0.0, 1.0
        )
        h = g.reshape(-1, k, n_obs) * (self._row_scale / self._vol_o)[None]
        out = np.einsum("akj,kj,akj->a", h, m, h)  # lag 0: diag(m_k)
        if self._modal is not None:
            c, rho = self._modal
            x = ((h * m[None]) @ c.T) / self._vol_o
            z = h @ c.T
            acc = np.zeros((h.shape[0], rho.size))
            tail = np.zeros_like(acc)  # S_k = Σ_{ℓ≥1} ρ^ℓ z_{k+ℓ}
            for kk in range(k - 2, -1, -1):  # snapshots, not agents
                tail = rho * (z[:, kk + 1] + tail)
                acc += x[:, kk] * tail
            out += 2.0 * acc.sum(1)
            hm_all = np.einsum("akj,kj->a", h, m)
            return (out - hm_all**2) / n_agents
        assert self._lags is not None  # the callers check it
        for lag in range(1, k):  # snapshot lags, not agents
            hm = h[:, : k - lag] * m[None, : k - lag]
            ht = h[:, lag:] @ self._lags[lag - 1]  # Σ_i h[i] T[i, j]
            out += 2.0 * np.einsum("akj,akj->a", hm, ht)
        hm_all = np.einsum("akj,kj->a", h, m)
        return (out - hm_all**2) / n_agents

    def penalty(self, density: ArrayLike) -> float:
        """The penalty term (without λ) of a density, in the estimator's reading."""
        s = self._restrict(density) * np.sqrt(self._vol_c)
        return float(self._lam_factor * ((self._penalty_root @ s) ** 2).sum())

    def objective(self, density: ArrayLike, fractions: ArrayLike, lam: float) -> float:
        """J(u) = ‖Au − b‖² + λ · penalty(u) for a density on the grid."""
        u = self._restrict(density)
        r = self.matrix @ u - self.data_vector(fractions)
        return float(r @ r + lam * self.penalty(u))


class _DomainModel:
    """The estimation problem's operators on a domain with walls (finite volumes).

    The unknowns are the densities on the reconstruction cells with free volume;
    finite-volume cells nest in them (:func:`default_fv_shape`). The observed cells
    must lie in the free space.
    """

    def __init__(
        self,
        domain: Any,
        grid: CellGrid,
        cells: ObservedCells,
        taus: NDArray[np.float64],
        diffusivity: float,
        fv_shape: int | tuple[int, ...] | None,
    ) -> None:
        check_observed_free(domain, cells)
        rec = domain.grid(grid.shape)  # a FreeCellGrid: free volume per cell
        shape = (
            default_fv_shape(domain, grid.shape)
            if fv_shape is None
            else tuple(np.broadcast_to(np.asarray(fv_shape, dtype=int), (grid.dim,)))
        )
        ratio = np.asarray(shape) // np.asarray(grid.shape)
        if np.any(ratio < 1) or np.any(ratio * np.asarray(grid.shape) != shape):
            raise ValueError(
                f"fv_shape {shape} must be a multiple of the grid's {grid.shape} on "
                "every axis (reconstruction cells are unions of finite volumes)"
            )
        self.heat = DomainHeat(domain, shape, diffusivity)
        self.prior_heat = DomainHeat(domain, grid.shape, 1.0)  # the prior's modes
        self.active = self.prior_heat.active
        if not np.array_equal(self.active, np.flatnonzero(rec.free)):
            raise RuntimeError("reconstruction cells and their heat model disagree")
        self.volume = self.prior_heat.volume
        self.modes = self.prior_heat.modes
        self._eig = self.prior_heat.eigenvalues
        # Which reconstruction cell (among the unknowns) each finite volume is in.
        multi = np.stack(
            np.unravel_index(self.heat.active, self.heat.grid.shape), axis=-1
        )
        parent = np.ravel_multi_index(tuple((multi // ratio).T), grid.shape)
        col = np.full(grid.n_cells, -1, dtype=np.intp)
        col[self.active] = np.arange(self.active.size)
        j = col[parent]
        if np.any(j < 0):  # a finite volume with free space in a cell without
            raise RuntimeError("finite volumes outside the reconstruction cells")
        source = np.zeros((self.heat.active.size, self.active.size))
        source[np.arange(j.size), j] = 1.0
        self.cells = cells
        self.forward = self.heat.transfer(
            source, self.heat.averages(cells.all_edges()), taus
        )

    def prior_weights(self, prior: str) -> NDArray[np.float64]:
        """μ_n^s of each eigenmode of −Δ on the free reconstruction cells."""
        if prior not in PRIORS:
            raise ValueError(f"prior must be one of {PRIORS}, got {prior!r}")
        power = _PRIOR_POWER[prior]
        if power == 0:
            return np.ones(self.active.size)
        return self._eig**power

    def observed_transfer(self, taus: NDArray[np.float64]) -> NDArray[np.float64]:
        """P(agent uniform in observed cell j is in observed cell i after τ)."""
        edges = self.cells.all_edges()
        avg = self.heat.averages(edges) * self.cells.cell_volume
        return self.heat.transfer(self.heat.uniform_sources(edges), avg, taus)
