"""Estimation without T1: identify the diffusion coefficient from counts in O.

The paper's future work: pose the estimation as a PDE coefficient-identification
problem, so that no convergence time T1 needs choosing. Here the swarm runs the
diffusion law D = c / sqrt(F) from t = 0 throughout, from a known start (the
paper's Gaussian at the centre), and the observer sees the fractions y_ω(t_k) of
the agents in the cells of O ⊂ Ω at t_0 = 0 < t_1 < … < t_K = T. Their mean is

    ∂t u = Δ(q u),   q = D² = c² / F,   zero flux,   u(0) = u_0 (known),

so the counts carry q — and hence F up to a constant, i.e. μ_F — through the whole
transient, long before the swarm has converged. With the default gain c² = mean(F)
q = 1 / (|Ω| μ_F); the estimator does not need c: it fits μ_F and a free scale.

:class:`IdentificationEstimator` parameterises log μ_F — by its values on the
reconstruction cells with a second-difference penalty (``basis="cells"``, the
default), or by a few cosine modes with an H¹-type penalty (``basis="cosine"``:
fewer parameters and faster, but log μ_F is steep where F is small and the modes
resolve it poorly) — so that positivity and mass one are automatic. It solves the
mean-field equation with zero-flux finite volumes exactly in time (the generator,
diag(q)^{1/2}-symmetrised, is diagonalised once per evaluation) and fits the
parameters and the scale to the fractions by nonlinear least squares
(``scipy.optimize.least_squares``, finite-difference Jacobian). The penalty weight
is fixed (``smoothing``), not chosen from the data. :func:`simulate_law_counts` produces the data.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.optimize as so
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.fields import ScalarField
from swarm_envs.core.swarm import Swarm
from swarm_envs.estimation.data import (
    CountRecord,
    LawTable,
    ObservedCells,
    snapshot_times,
)
from swarm_envs.estimation.heat import neumann_laplacian
from swarm_envs.estimation.objective import EstimationResult, check_fractions

__all__ = [
    "BASES",
    "IDENTIFICATION_INITS",
    "IdentificationEstimator",
    "initial_masses",
    "law_step",
    "simulate_law_counts",
]

IDENTIFICATION_INITS = ("gaussian", "uniform")
BASES = ("cells", "cosine")
_DEFAULT_SMOOTHING = {"cells": 1e-3, "cosine": 1e-6}


def initial_masses(
    grid: CellGrid, init: str = "gaussian", init_std: float = 0.1
) -> NDArray[np.float64]:
    """Cell masses of the known start: the truncated Gaussian at the centre, or uniform.

    The Gaussian N(centre, (init_std · side)²) truncated to the box factorises over
    the axes, so its cell masses are products of normal-CDF differences.
    """
    if init not in IDENTIFICATION_INITS:
        raise ValueError(f"init must be one of {IDENTIFICATION_INITS}, got {init!r}")
    if init == "uniform":
        return np.full(grid.n_cells, 1.0 / grid.n_cells)
    box = grid.box
    out = np.ones(())
    for a in range(box.dim):
        sd = init_std * box.lengths[a]
        e = (grid.edges(a) - box.center[a]) / sd
        m = np.diff(ndtr(e))
        out = np.multiply.outer(out, m / m.sum())
    return out.ravel()


def law_step(
    swarm: Swarm, rng: np.random.Generator, law: LawTable, duration: float, dt: float
) -> None:
    """Advance a swarm under the diffusion law for ``duration`` in equal steps ≤ dt."""
    n = max(1, math.ceil(duration / dt - 1e-9))
    h = duration / n
    for _ in range(n):  # time steps; each is vectorised over all agents
        swarm.step(rng, h, law(swarm.positions), check=False)


def simulate_law_counts(
    field: ScalarField,
    n_agents: int = 1000,
    observed: Box | ArrayLike = (0.7, 1.0),
    cell_width: float | ArrayLike = 0.01,
    t_end: float = 1.0,
    dt: float = 1e-4,
    n_snapshots: int = 100,
    n_trials: int | None = None,
    init: str = "gaussian",
    init_std: float = 0.1,
    gain: float | None = None,
    rng: np.random.Generator | int | None = None,
) -> CountRecord:
    """Counts in O of a swarm that runs the diffusion law from t = 0 to ``t_end``.

    Args:
        field: The field F.
        n_agents: N.
        observed: O.
        cell_width: Width of the observed cells.
        t_end: T, the end of the observation.
        dt: Euler–Maruyama step.
        n_snapshots: K; snapshots at t_k = k T / K, k = 0 … K.
        n_trials: B independent trials (counts (B, K + 1, n_obs)) or None.
        init: ``"gaussian"`` (the paper's start) or ``"uniform"``.
        init_std: Std of the Gaussian start (fraction of the side).
        gain: c of the law (by default sqrt(mean F)).
        rng: Generator or seed.

    Returns:
        A :class:`CountRecord` with ``t1 = 0``; its ``diffusivity`` field (the
        dispersion phase's d, which this experiment has not) is set to 1 and unused.
    """
    if not isinstance(field, ScalarField):
        raise ValueError(f"field must be a ScalarField, got {type(field).__name__}")
    if init not in IDENTIFICATION_INITS:
        raise ValueError(f"init must be one of {IDENTIFICATION_INITS}, got {init!r}")
    if not (isinstance(n_agents, int | np.integer) and n_agents >= 1):
        raise ValueError(f"n_agents must be a positive integer, got {n_agents!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 and finite, got {dt!r}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    cells = ObservedCells(field.domain, observed, cell_width)
    times = snapshot_times(0.0, t_end, n_snapshots)
    b = 1 if n_trials is None else int(n_trials)
    box = field.domain
    shape = (b, int(n_agents))
    if init == "gaussian":
        x0 = box.sample_gaussian(gen, shape, std=init_std * box.lengths)
    else:
        x0 = box.sample_uniform(gen, shape)
    swarm = Swarm(box, x0)
    law = LawTable(field, gain)
    counts = np.empty((b, times.size, cells.n_cells), dtype=np.int64)
    counts[:, 0] = cells.counts(swarm.positions)
    for k in range(1, times.size):  # snapshots
        law_step(swarm, gen, law, float(times[k] - times[k - 1]), dt)
        counts[:, k] = cells.counts(swarm.positions)
    if n_trials is None:
        counts = counts[0]
    return CountRecord(cells, times, counts, int(n_agents), 0.0, 1.0)


def _refine(grid: CellGrid, cells: ObservedCells, min_cells: int) -> int:
    """Smallest refinement of the 1-D grid that holds the observed cell edges."""
    low, length = grid.box.low[0], grid.box.lengths[0]
    pos0 = (cells.edges(0) - low) / length * grid.shape[0]
    for r in range(1, 65):
        pos = pos0 * r
        if np.all(np.abs(pos - np.rint(pos)) < 1e-6) and grid.shape[0] * r >= min_cells:
            return r
    raise ValueError(
        "the observed cells do not align with any refinement (up to 64×) of the "
        f"{grid.shape[0]}-cell reconstruction grid"
    )


class IdentificationEstimator:
    """μ_F from the counts in O of a swarm that runs the diffusion law throughout (1-D).

    Args:
        grid: 1-D reconstruction grid over Ω.
        cells: The observed cells of O.
        times: Snapshot times t_0 = 0 < … < t_K (from the start of the law).
        init: The known start, ``"gaussian"`` or ``"uniform"``.
        init_std: Std of the Gaussian start (fraction of the side).
        basis: ``"cells"`` (log μ_F on the reconstruction cells) or ``"cosine"``.
        n_modes: Cosine modes of log μ_F (besides the constant), ``"cosine"`` only.
        smoothing: Weight of the penalty — Σ_j (θ_{j−1} − 2θ_j + θ_{j+1})² for
            ``"cells"``, Σ_n (n π)² θ_n² for ``"cosine"`` — relative to the misfit in
            fractions summed over snapshots and cells (by default 1e-3 and 1e-6).
        min_cells: Smallest finite-volume grid of the mean-field model.

    Raises:
        ValueError: On a grid that is not 1-D, or bad sizes.
    """

    method = "identification"

    def __init__(
        self,
        grid: CellGrid,
        cells: ObservedCells,
        times: ArrayLike,
        init: str = "gaussian",
        init_std: float = 0.1,
        basis: str = "cells",
        n_modes: int = 20,
        smoothing: float | None = None,
        min_cells: int = 100,
    ) -> None:
        if basis not in BASES:
            raise ValueError(f"basis must be one of {BASES}, got {basis!r}")
        if smoothing is None:
            smoothing = _DEFAULT_SMOOTHING[basis]
        if not isinstance(grid, CellGrid) or grid.dim != 1:
            raise ValueError("the identification estimator needs a 1-D CellGrid")
        if not isinstance(cells, ObservedCells) or cells.domain != grid.box:
            raise ValueError("cells must be ObservedCells on the grid's domain")
        ts = np.asarray(times, dtype=np.float64)
        if ts.ndim != 1 or ts.size < 2 or ts[0] < 0 or np.any(np.diff(ts) <= 0):
            raise ValueError("times must be ≥ 0, ascending, at least two snapshots")
        if not (isinstance(n_modes, int | np.integer) and n_modes >= 1):
            raise ValueError(f"n_modes must be a positive integer, got {n_modes!r}")
        if not (np.isfinite(smoothing) and smoothing >= 0):
            raise ValueError(f"smoothing must be ≥ 0, got {smoothing!r}")
        self.grid, self.cells, self.times = grid, cells, ts
        self.basis = basis
        self.n_modes = int(n_modes) if basis == "cosine" else grid.shape[0]
        self.smoothing = float(smoothing)
        r = _refine(grid, cells, min_cells)
        self._r = r
        n = grid.shape[0] * r
        self.n_fv = n
        box = grid.box
        self._h = float(box.lengths[0]) / n
        self._lap = neumann_laplacian(n, self._h)
        fv = CellGrid(box, n)
        self._u0 = initial_masses(fv, init, init_std) / self._h  # density
        x = (fv.centers()[:, 0] - box.low[0]) / box.lengths[0]
        if basis == "cosine":
            k = np.arange(1, self.n_modes + 1)
            self._basis = np.cos(np.pi * k[None, :] * x[:, None])  # (n, modes)
            self._pen = np.sqrt(self.smoothing) * np.pi * np.diag(k.astype(float))
        else:  # piecewise constant on the reconstruction cells
            self._basis = np.repeat(np.eye(grid.shape[0]), r, axis=0)
            self._pen = np.sqrt(self.smoothing) * np.diff(
                np.eye(grid.shape[0]), 2, axis=0
            )
        # Observation: the mass of each observed cell (sum of its FV cells).
        centers = fv.centers()[:, 0]
        lo = cells.region.low[0]
        inside = (centers > lo) & (centers < cells.region.high[0])
        which = np.floor((centers - lo) / cells.widths[0]).astype(int)
        self._obs = np.zeros((cells.n_cells, n))
        self._obs[which[inside], np.nonzero(inside)[0]] = self._h
        self._omega = float(box.lengths[0])

    def density(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """μ on the finite volumes for the parameters θ (mass one)."""
        g = self._basis @ theta
        mu = np.exp(g - g.max())
        return mu / (mu.sum() * self._h)

    def predict(self, params: NDArray[np.float64]) -> NDArray[np.float64]:
        """Fractions (K + 1, n_obs) of the mean field for (θ, log scale)."""
        mu = self.density(params[:-1])
        q = np.exp(params[-1]) / (self._omega * mu)  # D² = scale / (|Ω| μ)
        sq = np.sqrt(q)
        # ∂t u = L diag(q) u; with v = sqrt(q) u the generator is symmetric.
        sym = sq[:, None] * self._lap * sq[None, :]
        lam, vec = np.linalg.eigh(sym)
        lam = np.minimum(lam, 0.0)
        c0 = vec.T @ (sq * self._u0)
        v = (np.exp(np.outer(self.times, lam)) * c0) @ vec.T
        u = v / sq[None, :]
        return u @ self._obs.T

    def fit(
        self, fractions: ArrayLike, n_agents: int | None = None
    ) -> EstimationResult:
        """Fit μ_F (and the scale of q) to observed fractions (K + 1, n_obs).

        Args:
            fractions: y_ω(t_k) from t_0 = 0.
            n_agents: Unused; accepted for a common interface.

        Returns:
            The estimate on the reconstruction grid; ``info`` holds the fitted
            ``scale`` (c² / mean F, 1 for the default gain), ``nfev`` and
            ``seconds``.
        """
        del n_agents
        t0 = time.perf_counter()
        y = check_fractions(fractions, self.times.size, self.cells.n_cells)

        def residual(p: NDArray) -> NDArray:
            r = (self.predict(p) - y).ravel()
            return np.concatenate([r, self._pen @ p[:-1]])

        p0 = np.zeros(self.n_modes + 1)
        sol = so.least_squares(residual, p0, method="trf", x_scale=1.0)
        mu = self.density(sol.x[:-1])
        dens = mu.reshape(-1, self._r).mean(1)
        probs = dens * self.grid.cell_volume
        probs = probs / probs.sum()
        r = sol.fun[: y.size]
        return EstimationResult(
            probabilities=probs,
            density=probs / self.grid.cell_volume,
            lam=self.smoothing,
            misfit=float(r @ r),
            penalty=float(((self._pen @ sol.x[:-1]) ** 2).sum()),
            method=self.method,
            info={
                "scale": float(np.exp(sol.x[-1])),
                "theta": sol.x[:-1].copy(),
                "nfev": int(sol.nfev),
                "success": bool(sol.success),
                "seconds": time.perf_counter() - t0,
            },
        )
