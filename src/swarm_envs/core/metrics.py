"""Distances between a swarm's empirical distribution and μ_F, and their sampling floors.

Cell metrics compare the fraction q_j of agents in each cell j of a grid with the
target mass p_j = μ_F(cell j):

================  ===============================================  ==========
name              definition                                        range
================  ===============================================  ==========
``"tv"``          ½ Σ |q_j − p_j|                                    [0, 1]
``"l2"``          ‖q/|c| − p/|c|‖_L² = sqrt(Σ (q_j − p_j)² / |c|)    [0, ∞)
``"hellinger"``   sqrt(½ Σ (√q_j − √p_j)²)                           [0, 1]
``"kl"``          KL(μ_F ‖ q̃), q̃ = q floored at ε/n and renormalised  [0, ∞)
``"chi2"``        Σ (q_j − p_j)² / p_j                               [0, ∞)
``"wasserstein"`` W1 between q and p on the cell centres (1-D: exact  [0, diam]
                  W1 between the agents and μ_F)
================  ===============================================  ==========

The **sampling floor** of a metric is the expected distance of N i.i.d. samples of μ_F
from μ_F: a swarm at the floor is as close as sampling noise allows. It is analytic
for TV (de Moivre's binomial mean absolute deviation) and Monte Carlo otherwise
(multinomial cell counts, or inverse-CDF samples for the 1-D W1), with a fixed seed and
cached per (metric, grid, N).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import gammaln

from swarm_envs.core.domain import CellGrid
from swarm_envs.core.fields import ScalarField
from swarm_envs.core.free_grid import FreeCellGrid

__all__ = [
    "METRICS",
    "CoverageMetric",
    "cell_distance",
    "free_cell_masses",
    "tv_floor",
    "w1_exact_1d",
]

METRICS = ("tv", "l2", "hellinger", "kl", "chi2", "wasserstein")
CELL_METRICS = ("tv", "l2", "hellinger", "kl", "chi2")


def cell_distance(
    q: NDArray,
    p: NDArray,
    metric: str,
    cell_volume: float = 1.0,
    kl_floor: float = 1e-3,
) -> NDArray:
    """A cell metric between fractions ``q`` (..., n) and target masses ``p`` (n,).

    Args:
        q: Empirical cell fractions, last axis the cells (rows sum to 1).
        p: Target masses μ_F(cell), all > 0, summing to 1.
        metric: One of ``"tv"``, ``"l2"``, ``"hellinger"``, ``"kl"``, ``"chi2"``.
        cell_volume: Volume of a cell (``"l2"`` only).
        kl_floor: ε of the KL floor: q is floored at ε / n before renormalising.

    Returns:
        Distances of shape ``q.shape[:-1]``.
    """
    if metric == "tv":
        return 0.5 * np.abs(q - p).sum(-1)
    if metric == "l2":
        return np.sqrt(((q - p) ** 2).sum(-1) / cell_volume)
    if metric == "hellinger":
        return np.sqrt(0.5 * ((np.sqrt(q) - np.sqrt(p)) ** 2).sum(-1))
    if metric == "chi2":
        return ((q - p) ** 2 / p).sum(-1)
    if metric == "kl":
        n = p.shape[-1]
        qf = np.maximum(q, kl_floor / n)
        qf = qf / qf.sum(-1, keepdims=True)
        return (p * np.log(p / qf)).sum(-1)
    raise ValueError(f"unknown cell metric {metric!r}; known: {CELL_METRICS}")


def tv_floor(p: NDArray, n: int) -> float:
    """Exact E[TV] between N i.i.d. samples of ``p`` and ``p`` (cell masses).

    Uses de Moivre's formula E|X − Np| = 2 ν C(N, ν) p^ν (1 − p)^(N−ν+1) with
    ν = ⌊Np⌋ + 1 for each binomial cell count X, and linearity of expectation.
    """
    p = np.asarray(p, dtype=np.float64)
    nu = np.floor(n * p) + 1
    # A cell holding all the mass (p = 1, e.g. metric_grid=1) gives 0 · log 0 = NaN
    # in a term that np.where drops (ν = N + 1 > N).
    with np.errstate(divide="ignore", invalid="ignore"):
        logc = gammaln(n + 1) - gammaln(nu + 1) - gammaln(n - nu + 1)
        logmad = np.log(2 * nu) + logc + nu * np.log(p) + (n - nu + 1) * np.log1p(-p)
    mad = np.where(nu <= n, np.exp(logmad), 0.0)
    return float(0.5 * mad.sum() / n)


def free_cell_masses(field: ScalarField, grid: CellGrid) -> NDArray[np.float64]:
    """μ_F of each cell of a grid over a domain with obstacles (flat, sums to 1).

    μ_F = F / ∫F with both integrals over the free space only: a partly blocked cell
    counts its free part, a blocked cell gets 0. Each cell is integrated by the
    midpoint rule on sub-cells (about a million in all), each weighted by its free
    fraction (exact for occupancy domains, from the raster for polygons).

    Args:
        field: The field F, defined on the domain's bounding box.
        grid: A grid with free volumes (``domain.grid(shape)``).
    """
    domain = getattr(grid, "domain", None)
    if domain is None or getattr(grid, "volume_fraction", None) is None:
        raise TypeError("free_cell_masses needs a grid from domain.grid(shape)")
    if grid.box != field.domain:
        raise ValueError(f"grid is on {grid.box}, field on {field.domain}")
    cache = getattr(grid, "mass_cache", None)
    if cache is not None and field in cache:
        return cache[field]
    sub = max(2, int((1_000_000 / grid.n_cells) ** (1 / grid.dim)))
    fine = domain.grid(tuple(s * sub for s in grid.shape))
    vals = fine.to_array(field.value(fine.centers()) * fine.volume_fraction)
    shp: list[int] = []
    for n in grid.shape:
        shp += [n, sub]
    m = vals.reshape(shp).sum(axis=tuple(range(1, 2 * grid.dim, 2))).ravel()
    m = m / m.sum()
    m.setflags(write=False)
    if cache is not None:
        cache[field] = m
    return m


class _Quantile1D:
    """Quantile function of μ_F in 1-D, piecewise linear (μ_F piecewise constant)."""

    def __init__(self, field: ScalarField, cells: int = 4096) -> None:
        g = field.domain.grid(cells)
        self.x = g.edges(0)
        m = field.cell_masses(g)
        self.t = np.concatenate([[0.0], np.cumsum(m)])
        self.t[-1] = 1.0
        dx = np.diff(self.x)
        # Φ(t) = ∫_0^t Q(s) ds at the knots.
        self.phi = np.concatenate([[0.0], np.cumsum(m * (self.x[:-1] + 0.5 * dx))])

    def cdf(self, c: NDArray) -> NDArray:
        return np.interp(c, self.x, self.t)

    def quantile(self, u: NDArray) -> NDArray:
        return np.interp(u, self.t, self.x)

    def integral(self, t: NDArray) -> NDArray:
        """Φ(t) = ∫_0^t Q(s) ds."""
        m = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        t0, t1 = self.t[m], self.t[m + 1]
        x0, x1 = self.x[m], self.x[m + 1]
        s = t - t0
        return self.phi[m] + s * x0 + 0.5 * s**2 * (x1 - x0) / (t1 - t0)


def w1_exact_1d(positions: NDArray, quantile: _Quantile1D) -> NDArray:
    """W1 between the empirical measure of ``positions`` (..., N, 1) and μ_F.

    W1 = ∫_0^1 |G⁻¹(t) − Q(t)| dt with G⁻¹ the sorted samples (a step function) and Q
    μ_F's quantile; each of the N pieces is integrated in closed form, exactly for
    μ_F piecewise constant on 4096 cells.
    """
    xs = np.sort(positions[..., 0], axis=-1)
    n = xs.shape[-1]
    a = np.arange(n) / n
    b = (np.arange(n) + 1) / n
    ts = np.clip(quantile.cdf(xs), a, b)
    phi_a = quantile.integral(np.broadcast_to(a, xs.shape))
    phi_b = quantile.integral(np.broadcast_to(b, xs.shape))
    phi_t = quantile.integral(ts)
    below = xs * (ts - a) - (phi_t - phi_a)  # where Q < x
    above = (phi_b - phi_t) - xs * (b - ts)  # where Q > x
    return (below + above).sum(-1)


def _emd(q: NDArray, p: NDArray, cost: NDArray, centers: NDArray) -> float:
    """Earth mover's distance between two histograms on the same cell centres."""
    try:
        import ot  # POT, the optional extra "ot": a network-simplex solver in C++
    except ImportError:  # pragma: no cover - depends on the environment
        from scipy.stats import wasserstein_distance_nd

        if not _WARNED[0]:
            warnings.warn(
                "POT is not installed (pip install swarm-envs[ot]); using scipy's "
                "slower wasserstein_distance_nd",
                stacklevel=3,
            )
            _WARNED[0] = True
        return float(wasserstein_distance_nd(centers, centers, q, p))
    return float(ot.emd2(q, p, cost))


_WARNED = [False]


class CoverageMetric:
    """Distance from a swarm's empirical distribution to μ_F on a cell grid.

    Args:
        field: The target field F.
        grid: A ``CellGrid`` or cells per axis (int or tuple).
        metric: One of :data:`METRICS`.
        kl_floor: ε for ``"kl"``.

    Example:
        >>> from swarm_envs.core import Box, as_field
        >>> m = CoverageMetric(as_field("case1"), grid=8, metric="tv")
        >>> x = np.random.default_rng(0).random((3000, 2))
        >>> float(m(x)) > m.floor(3000)
        True
    """

    def __init__(
        self,
        field: ScalarField,
        grid: CellGrid | int | Sequence[int] = 16,
        metric: str = "tv",
        kl_floor: float = 1e-3,
    ) -> None:
        if metric not in METRICS:
            raise ValueError(f"unknown metric {metric!r}; known: {list(METRICS)}")
        if not isinstance(grid, CellGrid):
            grid = CellGrid(field.domain, grid)
        if grid.box != field.domain:
            raise ValueError(f"grid is on {grid.box}, field on {field.domain}")
        if not 0 < kl_floor < 1:
            raise ValueError(f"kl_floor must be in (0, 1), got {kl_floor}")
        self.field = field
        self.grid = grid
        self._cell_volume = grid.cell_volume  # (read every step: computed once)
        self.metric = metric
        self.kl_floor = kl_floor
        # On a grid over a domain with obstacles the metric compares the cells with
        # free volume only (agents are never elsewhere), against μ_F on free space.
        self._cells: NDArray | None = None
        self._free_volume: NDArray | None = None
        if isinstance(grid, FreeCellGrid):
            masses = free_cell_masses(field, grid)
            cells = np.flatnonzero(masses > 0)
            if metric == "wasserstein" and grid.dim == 1:
                raise ValueError("the 1-D Wasserstein metric needs a box domain")
            if cells.size < grid.n_cells:
                self._cells = cells
            self.target = masses[cells]
            self._free_volume = grid.free_volume[cells]
        else:
            self.target = field.cell_masses(grid)
        self._floors: dict[tuple[int, int], float] = {}
        self._quantile: _Quantile1D | None = None
        self._cost: NDArray | None = None
        if metric == "wasserstein":
            if grid.dim == 1:
                self._quantile = _Quantile1D(field)
            else:
                c = grid.centers()
                if self._cells is not None:
                    c = c[self._cells]
                self._centers = c
                self._cost = np.sqrt(((c[:, None, :] - c[None, :, :]) ** 2).sum(-1))

    @property
    def is_cell_metric(self) -> bool:
        """Whether the metric is a function of the cell fractions alone."""
        return self.metric in CELL_METRICS or (
            self.metric == "wasserstein" and self.grid.dim > 1
        )

    def fractions(self, positions: NDArray) -> NDArray:
        """Empirical cell fractions of positions (..., N, d) -> (..., n_cells)."""
        return self.grid.fractions(positions)

    def from_fractions(self, q: NDArray) -> NDArray:
        """The metric from cell fractions (..., n_cells) (cell metrics only)."""
        q = np.asarray(q, dtype=np.float64)
        if self._cells is not None and q.shape[-1] == self.grid.n_cells:
            q = np.ascontiguousarray(q[..., self._cells])
        if self.metric == "l2" and self._free_volume is not None:
            w = 1.0 / np.sqrt(self._free_volume)  # cells of unequal free volume
            return cell_distance(q * w, self.target * w, "l2", 1.0)
        if self.metric in CELL_METRICS:
            return cell_distance(
                q, self.target, self.metric, self._cell_volume, self.kl_floor
            )
        if self.metric == "wasserstein" and self._cost is not None:
            flat = q.reshape(-1, q.shape[-1])
            out = np.array(
                [_emd(r, self.target, self._cost, self._centers) for r in flat]
            )
            return out.reshape(q.shape[:-1])
        raise ValueError("the 1-D Wasserstein metric needs positions, not fractions")

    def __call__(self, positions: NDArray) -> NDArray:
        """Distances for positions (..., N, d); returns shape (...).

        Raises:
            ValueError: If the positions are not (..., N, d) with N ≥ 1 and d the
                field's dimension, are not finite, or lie outside the box.
        """
        positions = self._check_positions(positions)
        if self._quantile is not None:
            return w1_exact_1d(np.asarray(positions, dtype=np.float64), self._quantile)
        return self.from_fractions(self.fractions(positions))

    def _check_positions(self, positions: Any) -> NDArray:
        x = np.asarray(positions)
        d = self.field.dim
        if x.dtype.kind not in "fiu" or x.ndim < 2 or x.shape[-1] != d:
            raise ValueError(
                f"positions must be a numeric array (..., N, {d}), got "
                f"{x.dtype} {x.shape}"
            )
        if x.shape[-2] < 1:
            raise ValueError(
                "positions hold no agent (N = 0): the distance is undefined"
            )
        if not np.isfinite(x).all():
            raise ValueError("positions contain NaN or inf")
        inside = self.field.domain.contains(x)
        if not inside.all():
            i = np.unravel_index(int(np.argmin(inside)), inside.shape)
            raise ValueError(
                f"positions must lie in {self.field.domain}; {x[i].tolist()} does not"
            )
        return x

    def floor(
        self, n_agents: int, n_draws: int | None = None, seed: int = 12345
    ) -> float:
        """Expected distance of ``n_agents`` i.i.d. samples of μ_F (cached).

        Args:
            n_agents: Swarm size N.
            n_draws: Monte Carlo draws (ignored for TV, which is exact); 400 by
                default, 40 for the 2-D/3-D Wasserstein metric.
            seed: Seed of the Monte Carlo draws (fixed, so floors are reproducible).
        """
        n_agents = int(n_agents)
        if n_agents < 1:
            raise ValueError(f"n_agents must be ≥ 1, got {n_agents}")
        if self.metric == "tv":
            key = (n_agents, 0)
            if key not in self._floors:
                self._floors[key] = tv_floor(self.target, n_agents)
            return self._floors[key]
        if n_draws is None:
            n_draws = 40 if self._cost is not None else 400
        key = (n_agents, n_draws)
        if key not in self._floors:
            rng = np.random.default_rng(seed)
            if self._quantile is not None:
                chunks = []
                per = max(1, 2_000_000 // n_agents)
                for s in range(0, n_draws, per):
                    u = rng.random((min(per, n_draws - s), n_agents, 1))
                    chunks.append(self(self._quantile.quantile(u)))
                vals = np.concatenate(chunks)
            else:
                counts = rng.multinomial(n_agents, self.target, size=n_draws)
                vals = self.from_fractions(counts / n_agents)
            self._floors[key] = float(np.mean(vals))
        return self._floors[key]
