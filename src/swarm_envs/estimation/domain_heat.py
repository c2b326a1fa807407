"""The Neumann heat semigroup on a domain with walls, from finite volumes on its free cells.

On a box the dispersion phase's semigroup e^{τ d Δ} is diagonal in the cosine basis
(:mod:`~swarm_envs.estimation.heat`). On a domain with walls and obstacles (an
occupancy array, polygons) there is no closed form; here it comes from the
finite-volume Neumann Laplacian of the free cells of a regular grid over the domain's
bounding box (a :class:`~swarm_envs.core.free_grid.FreeCellGrid`): cell c holds the
free volume V_c, the face between neighbours c and c' on axis a is open over a fraction
ω_cc' of its area, and

    V_c dρ_c/dt = Σ_c' g_cc' (ρ_c' − ρ_c),   g_cc' = d ω_cc' |cell| / h_a²,

zero flux across blocked faces and the box walls. Mass Σ V_c ρ_c is conserved and the
uniform density is fixed (to round-off). In y = V^{1/2} ρ the generator is the
symmetric matrix −S = −V^{−1/2} L V^{−1/2} (L the weighted graph Laplacian), so one
``scipy.linalg.eigh`` gives e^{−τS} = Φ e^{−τΛ} Φᵀ for every τ. Grids of up to a few
thousand free cells take well under a second.

On a plain box the same construction is the cell-centred finite-volume scheme, whose
eigenvectors are the discrete cosines: it converges to the cosine series as the grid
is refined (``tests/test_estimation_domains.py`` checks the agreement).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.free_grid import FreeCellGrid, overlap_matrix

__all__ = ["DomainHeat", "box_overlaps", "default_fv_shape"]

#: Largest number of free finite-volume cells (a dense eigendecomposition).
MAX_FV_CELLS = 6000
#: Cells of the default finite-volume grid at most (eigh of ~1000 cells: ~0.3 s).
DEFAULT_FV_CELLS = 1300


def default_fv_shape(domain: Any, grid_shape: Sequence[int]) -> tuple[int, ...]:
    """Finite-volume cells per axis for a reconstruction grid on a domain.

    A multiple of the reconstruction grid (so its cells are unions of finite
    volumes): the largest multiple up to the occupancy array's resolution (where
    it has one) with at most :data:`DEFAULT_FV_CELLS` cells in all, and never
    coarser than the reconstruction grid.
    """
    shape = np.asarray(grid_shape, dtype=int)
    want = np.asarray(getattr(domain, "shape", 4 * shape), dtype=int)
    k = max(1, int(np.ceil(float(np.max(want / shape)))))
    while k > 1 and int(np.prod(shape * k)) > DEFAULT_FV_CELLS:
        k -= 1
    return tuple(int(s) for s in shape * k)


def box_overlaps(
    edges: Sequence[NDArray[np.float64]], grid: CellGrid
) -> NDArray[np.float64]:
    """W[i, c] = |ω_i ∩ c| / |ω_i| for target boxes ω (a product of edges) and cells c.

    Both sides in C order; separable, so the product of per-axis overlaps.
    """
    out: NDArray[np.float64] = np.ones((1, 1))
    for a, e in enumerate(edges):
        w = overlap_matrix(np.asarray(e, dtype=np.float64), grid.edges(a))
        out = np.asarray(np.kron(out, w), dtype=np.float64)
    return out


class DomainHeat:
    """e^{τ d Δ} with Neumann walls on the free cells of a grid over a domain.

    Args:
        domain: A domain with walls (``OccupancyDomain``, ``PolygonDomain``) or a
            :class:`~swarm_envs.core.Box`.
        shape: Finite-volume cells per axis over the bounding box.
        diffusivity: d > 0.

    Raises:
        ValueError: On d ≤ 0, more than :data:`MAX_FV_CELLS` free cells, or free
            cells that fall apart into pieces on this grid (listed).

    Attributes:
        grid: The finite-volume grid.
        active: Flat indices of its cells with free volume.
        volume: Their free volumes V_c.
        eigenvalues: Λ, ascending (Λ_0 = 0 within round-off).
        modes: Φ, orthonormal columns in y = V^{1/2} ρ (Φ_0 ∝ V^{1/2}).
    """

    def __init__(
        self, domain: Any, shape: int | Sequence[int], diffusivity: float
    ) -> None:
        if not (np.isfinite(diffusivity) and diffusivity > 0):
            raise ValueError(f"diffusivity must be > 0, got {diffusivity!r}")
        self.domain = domain
        self.diffusivity = float(diffusivity)
        if getattr(domain, "is_box", True):
            box = domain if isinstance(domain, Box) else domain.bounding_box
            grid: CellGrid = CellGrid(box, shape)
            frac = np.ones(grid.n_cells)
            faces = [
                np.ones(tuple(n - (b == a) for b, n in enumerate(grid.shape)))
                for a in range(grid.dim)
            ]
        else:
            fgrid = FreeCellGrid(domain, shape)
            fgrid.check_connected()
            grid = fgrid
            frac = np.asarray(fgrid.volume_fraction)
            faces = [np.asarray(f) for f in fgrid.face_fraction]
        self.grid = grid
        active = np.flatnonzero(frac > 0)
        if active.size > MAX_FV_CELLS:
            raise ValueError(
                f"{active.size} free finite-volume cells on {grid.shape}: at most "
                f"{MAX_FV_CELLS} (a dense eigendecomposition); use a coarser grid"
            )
        self.active = active
        self.volume = frac[active] * grid.cell_volume
        pos = np.full(grid.n_cells, -1, dtype=np.intp)
        pos[active] = np.arange(active.size)
        n = active.size
        lap = np.zeros((n, n))
        idx = np.arange(grid.n_cells).reshape(grid.shape)
        h = grid.spacing
        for a, f in enumerate(faces):  # axes, not cells
            lo = np.take(idx, np.arange(grid.shape[a] - 1), axis=a).ravel()
            hi = np.take(idx, np.arange(1, grid.shape[a]), axis=a).ravel()
            g = self.diffusivity * f.ravel() * grid.cell_volume / h[a] ** 2
            keep = (g > 0) & (pos[lo] >= 0) & (pos[hi] >= 0)
            i, j, g = pos[lo[keep]], pos[hi[keep]], g[keep]
            np.add.at(lap, (i, j), -g)
            np.add.at(lap, (j, i), -g)
            np.add.at(lap, (i, i), g)
            np.add.at(lap, (j, j), g)
        self._root = np.sqrt(self.volume)
        sym = lap / self._root[:, None] / self._root[None, :]
        lam, phi = scipy.linalg.eigh(sym)
        lam[0] = 0.0  # the constant mode (round-off ~1e-13 otherwise)
        np.maximum(lam, 0.0, out=lam)
        if phi[:, 0].sum() < 0:
            phi[:, 0] *= -1.0
        self.eigenvalues = lam
        self.modes = phi
        #: The gap of −dΔ on this grid (the slowest decay rate of the dispersion).
        self.spectral_gap = float(lam[1]) if lam.size > 1 else 0.0

    # ------------------------------------------------------------ operators
    def propagate(self, density: ArrayLike, taus: ArrayLike) -> NDArray[np.float64]:
        """Densities (K, n_active) at times τ from densities (n_active,) on the cells."""
        rho = np.asarray(density, dtype=np.float64)
        ts = np.atleast_1d(np.asarray(taus, dtype=np.float64))
        coef = self.modes.T @ (self._root * rho)
        y = np.exp(-np.outer(ts, self.eigenvalues)) * coef[None, :]
        return (y @ self.modes.T) / self._root[None, :]

    def transfer(
        self, source: NDArray[np.float64], target: NDArray[np.float64], taus: ArrayLike
    ) -> NDArray[np.float64]:
        """The matrices target · e^{τ d Δ} · source for each τ: (K, n_target, n_source).

        Args:
            source: (n_active, n_source): densities on the cells of unit sources.
            target: (n_target, n_active): linear functionals of the density (e.g.
                averages over observed cells, :func:`box_overlaps` restricted to
                ``active``).
            taus: Times τ ≥ 0 (K,).
        """
        ts = np.atleast_1d(np.asarray(taus, dtype=np.float64))
        if ts.ndim != 1 or not np.isfinite(ts).all() or (ts.size and ts.min() < 0):
            raise ValueError("taus must be a 1-D array of finite times ≥ 0")
        left = (target / self._root[None, :]) @ self.modes  # (n_t, n_modes)
        right = self.modes.T @ (self._root[:, None] * source)  # (n_modes, n_s)
        decay = np.exp(-np.outer(ts, self.eigenvalues))  # (K, n_modes)
        return np.einsum("im,km,mj->kij", left, decay, right, optimize=True)

    def averages(self, edges: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
        """Rows that average a density over boxes (a product of edges), (n_box, n_active).

        Exact when the boxes lie in the free space (their overlap with a cell is then
        inside its free part).
        """
        return box_overlaps(edges, self.grid)[:, self.active]

    def uniform_sources(
        self, edges: Sequence[NDArray[np.float64]]
    ) -> NDArray[np.float64]:
        """Densities (n_active, n_box) of an agent uniform in each box (free boxes)."""
        w = box_overlaps(edges, self.grid)[:, self.active]  # |ω ∩ c| / |ω|
        return (w / self.volume[None, :]).T
