"""Observations of the others: local density, its gradient and the nearest neighbours.

Each agent i senses the agents of its swarm within the sensing radius r
(:func:`swarm_envs.core.engine.neighbours.search`, through walls) and computes

* ``"density"``: q̂_i = ρ̂(x_i) / μ_F(x_i), the kernel density estimate of the
  swarm's law relative to the target, so that a swarm distributed as μ_F reads 1:

      ρ̂(x) = Σ_{j≠i} K(x_j − x) / ((N − 1) M(x)),   K(s) = 1 − |s|²/r² (|s| < r),
      M(x) = ∫_Ω K(y − x) dy  (the kernel's mass inside the free space Ω);

  M corrects for the part of the disk outside Ω, so E ρ̂ = ρ exactly for a
  uniform swarm, walls included (the mean-field check of ``tests/test_sensing.py``),
  and up to O(r² ∇²ρ) for a smooth one; its relative noise is ≈ 1/√(n_eff) with
  n_eff = ¾ N π r² ρ in 2-D (the quadratic kernel's effective count, docs/sensing.md);
* ``"density_gradient"``: ∇q̂ = ∇ρ̂/μ_F − q̂ ∇log F (d numbers), with
  ∇ρ̂ = Σ ∇K/((N − 1) M) − ρ̂ ∇M / M: zero at the target, whatever F is;
* ``"neighbours"``: the k nearest within r, nearest first, as k blocks of
  (x_j − x_i, 1) — d relative coordinates and a mask — zero blocks where fewer
  than k are within r (``obs[..., sl].reshape(..., k, d + 1)``).

That is ``method="exact"`` (the pairs within r from the neighbour search). The
default, ``method="binned"``, computes the same estimator for the kernel K
smoothed by a grid's hats, with no pair list (:mod:`swarm_envs.core.binned`):
O(N + grid nodes), unbiased in the mean field in the same way.

For the exact method, M and ∇M come from a table over the domain's box (the free space's indicator on a
grid of spacing ≤ r/8 convolved with K by FFT, ``scipy.signal.fftconvolve``),
multilinear in between. Box walls lie on the table's cell faces (exact up to the
kernel's quadrature); walls of occupancy arrays and polygons are resolved to the
table's spacing.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.binned import BinnedKDE
from swarm_envs.core.engine.neighbours import FIXED_POINT, Neighbours, search

__all__ = [
    "DEFAULT_NEIGHBOURS",
    "KERNEL_MASS",
    "SENSING_METHODS",
    "SENSING_NAMES",
    "Sensing",
    "default_radius",
    "neighbour_blocks",
]

#: The observation names computed here.
SENSING_NAMES = ("density", "density_gradient", "neighbours")
#: How the density features are computed (:class:`Sensing`'s ``method``).
SENSING_METHODS = ("binned", "exact")
#: ∫ (1 − |s|²) ds over the unit ball: ω_d · 2/(d + 2).
KERNEL_MASS = {1: 4.0 / 3.0, 2: math.pi / 2.0, 3: 8.0 * math.pi / 15.0}
#: Agents of a uniform swarm in the default sensing disk.
DEFAULT_NEIGHBOURS = 32
#: Most cells per axis of the correction table.
_TABLE_CELLS = {1: 1 << 16, 2: 1024, 3: 96}
#: Correction-table cells per sensing radius (when the caps above allow).
_PER_RADIUS = 16
_BALL = {1: 2.0, 2: math.pi, 3: 4.0 * math.pi / 3.0}


def default_radius(volume: float, n_agents: int, dim: int) -> float:
    """The radius whose disk holds :data:`DEFAULT_NEIGHBOURS` agents of a uniform swarm."""
    return float(
        (DEFAULT_NEIGHBOURS * volume / (max(n_agents, 1) * _BALL[dim])) ** (1 / dim)
    )


def neighbour_blocks(
    obs: NDArray, layout: Any, dim: int
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """The ``"neighbours"`` columns of observations as (offsets, mask).

    For set or graph networks (and TorchRL: ``torch.as_tensor`` of both gives the
    neighbour tensor and its mask).

    Args:
        obs: Observations (..., size) of ``layout``.
        layout: The observation :class:`~swarm_envs.core.layout.Layout` (holding
            ``"neighbours"``).
        dim: d.

    Returns:
        Offsets (..., k, d) float32 (x_j − x_i, zero where none) and the mask
        (..., k) bool.

    Raises:
        ValueError: If the layout has no ``"neighbours"`` or ``obs`` the wrong width.
    """
    if "neighbours" not in layout.columns:
        raise ValueError(f"observations {list(layout.names)} hold no 'neighbours'")
    part = np.asarray(layout.split(obs)["neighbours"], dtype=np.float32)
    blocks = part.reshape(*part.shape[:-1], -1, dim + 1)
    return blocks[..., :dim], blocks[..., dim] > 0.5


class Sensing:
    """The sensing features of a coverage task's agents.

    Args:
        domain: The free space (``low``, ``high``, ``contains``, ``volume``, ``dim``).
        radius: The sensing radius r > 0, smaller than the domain's shortest side.
        n_agents: N (≥ 2 for the density features).
        k: Neighbours of the ``"neighbours"`` feature.
        field: The target field (``value``), for μ_F's normaliser over Ω.
        threads: Threads of the neighbour search (and the binned estimate's FFTs).
        method: How the density features are computed: ``"binned"`` (the default:
            the particle-mesh estimate of :mod:`swarm_envs.core.binned`, O(N +
            grid nodes), the kernel smoothed by the grid's hats) or ``"exact"``
            (the sums over the pairs within r from the neighbour search).

    Raises:
        ValueError: On a radius ≤ 0 or not smaller than the domain, or an
            unknown method, naming it.
    """

    def __init__(
        self,
        domain: Any,
        radius: float,
        n_agents: int,
        k: int,
        field: Any,
        threads: int = 1,
        method: str = "binned",
    ) -> None:
        if method not in SENSING_METHODS:
            raise ValueError(
                f"sensing_method must be one of {SENSING_METHODS}, got {method!r}"
            )
        self.method = method
        self.dim = d = int(domain.dim)
        self.low = np.asarray(domain.low, dtype=np.float64).reshape(d)
        self.high = np.asarray(domain.high, dtype=np.float64).reshape(d)
        side = float(np.min(self.high - self.low))
        r = float(radius)
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"sensing_radius must be > 0, got {radius!r}")
        if r >= side:
            raise ValueError(
                f"sensing_radius {r:g} must be smaller than the domain (its shortest "
                f"side is {side:g})"
            )
        self.radius = r
        self.n_agents = int(n_agents)
        self.k = int(k)
        self.threads = int(threads)
        self._build_table(domain, field)
        self.binned: BinnedKDE | None = None
        if method == "binned":
            self.binned = BinnedKDE(domain, r, gradient=True, threads=self.threads)
            self.mass_floor = 0.5 * self.binned.mass_min
            self.mass_bulk = self.binned.mass_bulk
            self.grad_mass_max = self.binned.grad_mass_max

    # ------------------------------------------------------------ the table
    def _build_table(self, domain: Any, field: Any) -> None:
        from scipy.signal import fftconvolve

        d, r = self.dim, self.radius
        span = self.high - self.low
        cells = np.minimum(np.ceil(_PER_RADIUS * span / r), _TABLE_CELLS[d]).astype(int)
        cells = np.maximum(cells, 2)
        h = span / cells
        axes = [self.low[a] + (np.arange(cells[a]) + 0.5) * h[a] for a in range(d)]
        mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        pts = mesh.reshape(-1, d)
        free = np.asarray(domain.contains(pts), dtype=np.float64).reshape(cells)
        # The kernel and its gradient averaged over each table cell (4^d points
        # per cell): with box walls on cell faces, M at the cell centres is then
        # the integral over the free cells to second order.
        half = np.ceil(r / h + 0.5).astype(int)
        sub = (np.arange(4) + 0.5) / 4 - 0.5
        kax = [
            (np.arange(-half[a], half[a] + 1)[:, None] + sub[None, :]) * h[a]
            for a in range(d)
        ]
        shape = tuple(2 * half + 1)
        ker = np.zeros(shape)
        gker = np.zeros((d, *shape))
        for offs in np.ndindex(*(4,) * d):
            pts_s = np.meshgrid(*[kax[a][:, offs[a]] for a in range(d)], indexing="ij")
            s2 = sum(p**2 for p in pts_s)
            inside_disk = s2 < r * r
            ker += np.where(inside_disk, 1.0 - s2 / (r * r), 0.0)
            # ∇M(x) = ∫_Ω ∇_x K(y − x) dy: the kernel −2 s/r² with s = x − y.
            for a in range(d):
                gker[a] += np.where(inside_disk, -2.0 * pts_s[a] / (r * r), 0.0)
        # (scaled so that the interior mass is the exact one: a 10⁻⁵ correction)
        cell = KERNEL_MASS[d] * r**d / ker.sum()
        ker *= cell
        gker *= cell
        mass = np.clip(fftconvolve(free, ker, mode="same"), 0.0, None)
        grads = [fftconvolve(free, gker[a], mode="same") for a in range(d)]
        self._h = h
        self._cells = cells
        self._mass = mass
        self._mass_grad = np.stack(grads, axis=-1)
        self._strides = np.array([int(np.prod(cells[a + 1 :])) for a in range(d)])
        # Cells whose interpolation corners all see the whole disk free.
        bulk_mass = KERNEL_MASS[d] * r**d
        full = np.abs(mass - bulk_mass) <= 1e-9 * bulk_mass
        corners = full.copy()
        for a in range(d):  # (the corner +1 along each axis too)
            shifted = np.ones_like(full)
            sl = [slice(None)] * d
            sl[a] = slice(0, -1)
            src = [slice(None)] * d
            src[a] = slice(1, None)
            shifted[tuple(sl)] = corners[tuple(src)]
            corners = corners & shifted
        self._bulk = corners.reshape(-1)
        #: (cells, 1 + d): M and ∇M per table cell, gathered together.
        self._table = np.concatenate(
            [mass.reshape(-1, 1), self._mass_grad.reshape(-1, d)], axis=1
        )
        inside = free > 0
        self.mass_floor = 0.5 * float(mass[inside].min())
        self.mass_bulk = KERNEL_MASS[d] * r**d
        # μ_F = F / ∫_Ω F, the normaliser on the same grid over the free cells.
        f = np.asarray(field.value(pts), dtype=np.float64).reshape(cells)
        self.normalizer = float((f * free).sum() * np.prod(h))
        self.grad_mass_max = float(np.abs(self._mass_grad).max())

    def _interp(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """M and ∇M at points (..., d) as (..., 1 + d), from the table.

        Multilinear between cell centres (linear beyond the outer centres);
        exactly (bulk mass, 0) where the whole disk is free, which only the agents
        near walls are not.
        """
        d = self.dim
        shape = x.shape[:-1]
        u = (x.reshape(-1, d) - self.low) / self._h - 0.5
        i0 = np.clip(np.floor(u).astype(np.int64), 0, self._cells - 2)
        base = i0 @ self._strides
        out = np.zeros((base.size, 1 + d))
        out[:, 0] = self.mass_bulk
        near = np.flatnonzero(~self._bulk[base])
        if near.size:
            t = u[near] - i0[near]
            acc = np.zeros((near.size, 1 + d))
            for corner in range(1 << d):
                off = 0
                w = np.ones(near.size)
                for a in range(d):
                    bit = (corner >> a) & 1
                    off += bit * int(self._strides[a])
                    w *= t[:, a] if bit else 1.0 - t[:, a]
                acc += w[:, None] * np.take(self._table, base[near] + off, axis=0)
            out[near] = acc
        return out.reshape(*shape, 1 + d)

    def mass(self, x: NDArray) -> NDArray[np.float64]:
        """M(x), the kernel's mass inside the free space, at points (..., d)."""
        m = self._interp(np.asarray(x, dtype=np.float64))[..., 0]
        return np.maximum(m, self.mass_floor)

    # ------------------------------------------------------------ features
    def search(self, x: NDArray[np.float32], names: tuple[str, ...]) -> Neighbours:
        """The neighbour search the features ``names`` need."""
        sums = self.method == "exact" and (
            "density" in names or "density_gradient" in names
        )
        k = self.k if "neighbours" in names else 0
        return search(x, self.low, self.high, self.radius, k, sums, self.threads)

    def features(
        self,
        x: NDArray[np.float32],
        f: NDArray[np.float64],
        grad_log_f: NDArray[np.float64] | None,
        names: tuple[str, ...],
    ) -> dict[str, NDArray[np.float32]]:
        """The features ``names`` of every agent.

        Args:
            x: Positions (B, N, d) float32.
            f: F at the agents (B, N) (the task's table values).
            grad_log_f: ∇F/F at the agents (B, N, d) (for ``"density_gradient"``).
            names: Which of :data:`SENSING_NAMES`.

        Returns:
            ``{name: (B, N) or (B, N, width) float32}``.
        """
        out: dict[str, NDArray[np.float32]] = {}
        dens = "density" in names or "density_gradient" in names
        nb = None
        if "neighbours" in names or (dens and self.method == "exact"):
            nb = self.search(x, names)
        if dens:
            grad = "density_gradient" in names
            ksum: NDArray[np.float64]
            grad_s: NDArray[np.float64] | None
            if self.binned is not None:
                ksum, grad_s, mg = self.binned.sums(x, grad)
            else:
                assert nb is not None and nb.ksum is not None and nb.gsum is not None
                mg = self._interp(x.astype(np.float64))
                ksum = nb.ksum.astype(np.float64) * (1.0 / FIXED_POINT)
                grad_s = nb.gsum.astype(np.float64) * (
                    2.0 / (self.radius * FIXED_POINT)
                )
            m = np.maximum(mg[..., 0], self.mass_floor)
            scale = 1.0 / ((self.n_agents - 1) * m)
            rho = ksum * scale
            mu = f / self.normalizer
            q = rho / mu
            if "density" in names:
                out["density"] = q.astype(np.float32)
            if grad:
                assert grad_log_f is not None and grad_s is not None
                gm = mg[..., 1:]
                grad_rho = (
                    grad_s * scale[..., None] - rho[..., None] * gm / m[..., None]
                )
                gq = grad_rho / mu[..., None] - q[..., None] * grad_log_f
                out["density_gradient"] = gq.astype(np.float32)
        if "neighbours" in names:
            assert nb is not None and nb.nearest is not None and nb.offsets is not None
            b, n, k, d = nb.offsets.shape
            block = np.zeros((b, n, k, d + 1), dtype=np.float32)
            block[..., :d] = nb.offsets
            block[..., d] = nb.nearest >= 0
            out["neighbours"] = block.reshape(b, n, k * (d + 1))
        return out

    def bounds(self, f_min: float, grad_log_f_max: float) -> dict[str, tuple[Any, Any]]:
        """Bounds that hold every value of the features (observations are clipped)."""
        d, r = self.dim, self.radius
        mu_min = f_min / self.normalizer
        q_max = 1.0 / (self.mass_floor * mu_min)
        g_rho = 2.0 / (r * self.mass_floor) + self.grad_mass_max / self.mass_floor**2
        g_max = g_rho / mu_min + q_max * grad_log_f_max
        per = np.tile(np.r_[np.full(d, -r), 0.0], self.k)
        hi = np.tile(np.r_[np.full(d, r), 1.0], self.k)
        return {
            "density": (0.0, float(np.float32(q_max) * (1 + 1e-6))),
            "density_gradient": (-float(g_max), float(g_max)),
            "neighbours": (per, hi),
        }
