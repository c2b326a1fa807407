"""The Neumann heat semigroup on a box: cosine basis, images, finite differences.

The dispersion phase of field estimation is the heat equation ∂t u = d Δu on a box
with zero-flux (Neumann) walls. On an interval (low, low + L) its eigenfunctions are
the cosines

    φ_0 = 1/sqrt(L),   φ_n(x) = sqrt(2/L) cos(nπ (x − low) / L),   −Δφ_n = (nπ/L)² φ_n,

so the semigroup is diagonal there: e^{τ d Δ} φ_n = exp(−d (nπ/L)² τ) φ_n. On a box the
eigenfunctions are products over the axes and the semigroup factorises, so everything
here is built per axis and combined with Kronecker products.

The central object is the **cell transfer matrix** T(τ): for a density that is
piecewise constant on source cells c_j (value u_j on c_j), the average over a target
cell ω_i of the heat solution at time τ is ``(T(τ) u)_i``. It is computed in closed
form, by the cosine series for large ``d τ`` (few modes are needed) and by the method
of images (a handful of reflected Gaussians, integrated exactly over both cells) for
small ``d τ``; both are exact up to round-off, and a test checks that they agree.

:class:`FiniteDifferenceHeat` is the paper-faithful discretisation used by the adjoint
estimator: cell-centred finite differences in space (the zero-flux finite-volume
Laplacian) and implicit (backward) Euler in time.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from swarm_envs.core.domain import CellGrid

__all__ = [
    "FiniteDifferenceHeat",
    "cosine_cell_integrals",
    "heat_apply",
    "heat_forward_matrix",
    "heat_transfer",
    "neumann_eigenvalues",
    "neumann_laplacian",
    "transfer_cosine",
    "transfer_images",
]

# Cosine series where d (π/L)² τ ≥ this (≤ 47 modes), images below it.
_COSINE_THRESHOLD = 0.02
_TINY = 1e-17


def neumann_eigenvalues(n_modes: int, length: float) -> NDArray[np.float64]:
    """Eigenvalues (nπ/L)², n = 0 … n_modes − 1, of −Δ with Neumann walls."""
    return np.asarray((np.arange(n_modes) * np.pi / length) ** 2, dtype=np.float64)


def cosine_cell_integrals(
    edges: ArrayLike, low: float, length: float, n_modes: int
) -> NDArray[np.float64]:
    """∫ over each cell of the orthonormal Neumann cosines.

    Args:
        edges: Cell edges (n_cells + 1,), ascending, inside [low, low + L].
        low: Left end of the interval.
        length: Its length L.
        n_modes: Number of modes (n = 0 … n_modes − 1).

    Returns:
        Array (n_modes, n_cells) of ∫_cell φ_n dx.
    """
    e = (np.asarray(edges, dtype=np.float64) - low) / length  # in [0, 1]
    n = np.arange(1, n_modes)[:, None]
    out = np.empty((n_modes, e.size - 1))
    out[0] = np.diff(e) * length / np.sqrt(length)
    s = np.sin(n * np.pi * e[None, :])
    out[1:] = np.sqrt(2.0 / length) * length / (n * np.pi) * np.diff(s, axis=1)
    return out


def _modes_needed(diffusivity: float, tau: float, length: float) -> int:
    """Modes after which exp(−d (nπ/L)² τ) < 1e-17."""
    rate = diffusivity * (np.pi / length) ** 2 * tau
    return int(np.ceil(np.sqrt(-np.log(_TINY) / rate))) + 2


def transfer_cosine(
    src_edges: ArrayLike,
    dst_edges: ArrayLike,
    low: float,
    length: float,
    taus: ArrayLike,
    diffusivity: float,
    n_modes: int | None = None,
) -> NDArray[np.float64]:
    """Cell transfer matrices T(τ) by the cosine series (exact for d τ not too small).

    T(τ)_ij = (1/|ω_i|) Σ_n exp(−d λ_n τ) ∫_{ω_i} φ_n ∫_{c_j} φ_n.

    Args:
        src_edges: Edges of the source cells c_j.
        dst_edges: Edges of the target cells ω_i.
        low: Left end of the interval.
        length: Its length L.
        taus: Times τ > 0 (K,).
        diffusivity: d > 0.
        n_modes: Modes to sum; by default enough for the smallest τ to round-off.

    Returns:
        Array (K, n_dst, n_src).
    """
    ts = np.atleast_1d(np.asarray(taus, dtype=np.float64))
    if ts.size and ts.min() <= 0:
        raise ValueError("transfer_cosine needs τ > 0; use heat_transfer for τ = 0")
    if n_modes is None:
        n_modes = _modes_needed(diffusivity, float(ts.min()), length) if ts.size else 1
    a_src = cosine_cell_integrals(src_edges, low, length, n_modes)
    a_dst = cosine_cell_integrals(dst_edges, low, length, n_modes)
    a_dst = a_dst / np.diff(np.asarray(dst_edges, dtype=np.float64))[None, :]
    decay = np.exp(
        -diffusivity * neumann_eigenvalues(n_modes, length)[None, :] * ts[:, None]
    )
    return np.einsum("mi,km,mj->kij", a_dst, decay, a_src, optimize=True)


def _psi(u: NDArray) -> NDArray:
    """Ψ(u) = u Φ(u) + φ(u), the second antiderivative of the Gaussian density."""
    return u * ndtr(u) + np.exp(-0.5 * u * u) / np.sqrt(2 * np.pi)


def _double_integral(
    a1: NDArray, b1: NDArray, a2: NDArray, b2: NDArray, sigma: NDArray
) -> NDArray:
    """∫_{a1}^{b1} ∫_{a2}^{b2} g_σ(x − y) dy dx for the centred Gaussian g_σ."""
    return sigma * (
        _psi((b1 - a2) / sigma)
        - _psi((a1 - a2) / sigma)
        - _psi((b1 - b2) / sigma)
        + _psi((a1 - b2) / sigma)
    )


def transfer_images(
    src_edges: ArrayLike,
    dst_edges: ArrayLike,
    low: float,
    length: float,
    taus: ArrayLike,
    diffusivity: float,
    n_images: int | None = None,
) -> NDArray[np.float64]:
    """Cell transfer matrices T(τ) by the method of images (exact for small d τ).

    The Neumann heat kernel on (0, L) is Σ_m g(x − y − 2mL) + g(x + y − 2mL) with g
    the Gaussian of variance 2dτ; each image is integrated exactly over both cells.

    Args:
        src_edges: Edges of the source cells c_j.
        dst_edges: Edges of the target cells ω_i.
        low: Left end of the interval.
        length: Its length L.
        taus: Times τ > 0 (K,).
        diffusivity: d > 0.
        n_images: Images m = −n_images … n_images; by default all images closer
            than 8 standard deviations to the target cells.

    Returns:
        Array (K, n_dst, n_src).
    """
    ts = np.atleast_1d(np.asarray(taus, dtype=np.float64))
    if ts.size and ts.min() <= 0:
        raise ValueError("transfer_images needs τ > 0; use heat_transfer for τ = 0")
    se = np.asarray(src_edges, dtype=np.float64) - low
    de = np.asarray(dst_edges, dtype=np.float64) - low
    sigma = np.sqrt(2.0 * diffusivity * ts)[:, None, None]
    if n_images is None:
        # Direct images sit ≥ (2|m| − 1) L from the target interval, mirrored ones
        # ≥ (2m − 2) L (m ≥ 1) or 2|m| L (m ≤ 0): keep all within 8 σ.
        r = float(sigma.max(initial=0.0)) / length
        n_images = int(max(1.0, np.floor((8 * r + 1) / 2), np.floor(1 + 4 * r)))
    a1, b1 = de[None, :-1, None], de[None, 1:, None]
    a2, b2 = se[None, None, :-1], se[None, None, 1:]
    acc = np.zeros((ts.size, de.size - 1, se.size - 1))
    for m in range(-n_images, n_images + 1):  # a few images, not agents
        shift = 2.0 * m * length
        acc += _double_integral(a1, b1, a2 + shift, b2 + shift, sigma)
        acc += _double_integral(a1, b1, -b2 + shift, -a2 + shift, sigma)
    return acc / (b1 - a1)


def _overlap(src_edges: NDArray, dst_edges: NDArray) -> NDArray[np.float64]:
    """T(0)_ij = |ω_i ∩ c_j| / |ω_i|."""
    lo = np.maximum(dst_edges[:-1, None], src_edges[None, :-1])
    hi = np.minimum(dst_edges[1:, None], src_edges[None, 1:])
    return np.clip(hi - lo, 0.0, None) / np.diff(dst_edges)[:, None]


def heat_transfer(
    src_edges: ArrayLike,
    dst_edges: ArrayLike,
    low: float,
    length: float,
    taus: ArrayLike,
    diffusivity: float,
) -> NDArray[np.float64]:
    """Exact cell transfer matrices T(τ) on an interval, for any τ ≥ 0.

    τ = 0 gives the overlap fractions; small d τ uses images, large d τ the cosine
    series (see the module docstring).

    Args:
        src_edges: Edges of the source cells (ascending, inside the interval).
        dst_edges: Edges of the target cells.
        low: Left end of the interval.
        length: Its length L.
        taus: Times τ ≥ 0 (K,).
        diffusivity: d > 0.

    Returns:
        Array (K, n_dst, n_src): (T u)_i is the mean over ω_i at time τ of the heat
        solution whose initial density is u_j on c_j.
    """
    se = np.asarray(src_edges, dtype=np.float64)
    de = np.asarray(dst_edges, dtype=np.float64)
    ts = np.atleast_1d(np.asarray(taus, dtype=np.float64))
    if ts.ndim != 1 or (ts.size and ts.min() < 0) or not np.isfinite(ts).all():
        raise ValueError("taus must be a 1-D array of finite times ≥ 0")
    if not (np.isfinite(diffusivity) and diffusivity > 0):
        raise ValueError(f"diffusivity must be > 0, got {diffusivity!r}")
    out = np.empty((ts.size, de.size - 1, se.size - 1))
    zero = ts == 0
    rate = diffusivity * (np.pi / length) ** 2 * ts
    cos = ~zero & (rate >= _COSINE_THRESHOLD)
    img = ~zero & ~cos
    if zero.any():
        out[zero] = _overlap(se, de)
    if cos.any():
        out[cos] = transfer_cosine(se, de, low, length, ts[cos], diffusivity)
    if img.any():
        out[img] = transfer_images(se, de, low, length, ts[img], diffusivity)
    # The kernel is positive; remove round-off negatives (~1e-14) of the image sums.
    np.maximum(out, 0.0, out=out)
    return out


def heat_forward_matrix(
    grid: CellGrid,
    dst_edges: Sequence[ArrayLike],
    taus: ArrayLike,
    diffusivity: float,
) -> NDArray[np.float64]:
    """Transfer matrices from the cells of a grid on a box to a product of target cells.

    The semigroup on a box is the product of the per-axis semigroups, so the matrix
    is the Kronecker product of the per-axis transfer matrices (cells in C order on
    both sides, as :class:`~swarm_envs.core.domain.CellGrid` numbers them).

    Args:
        grid: Source cells (the reconstruction grid over Ω).
        dst_edges: One array of target-cell edges per axis.
        taus: Times τ ≥ 0 (K,).
        diffusivity: d > 0.

    Returns:
        Array (K, n_dst, grid.n_cells).
    """
    box = grid.box
    if len(dst_edges) != box.dim:
        raise ValueError(f"need target edges for {box.dim} axes, got {len(dst_edges)}")
    per_axis = [
        heat_transfer(
            grid.edges(a), dst_edges[a], box.low[a], box.lengths[a], taus, diffusivity
        )
        for a in range(box.dim)
    ]
    out = per_axis[0]
    for t in per_axis[1:]:
        k = out.shape[0]
        out = np.einsum("kij,kab->kiajb", out, t).reshape(
            k, out.shape[1] * t.shape[1], out.shape[2] * t.shape[2]
        )
    return out


def heat_apply(
    grid: CellGrid,
    dst_edges: Sequence[ArrayLike],
    taus: ArrayLike,
    diffusivity: float,
    density: ArrayLike,
) -> NDArray[np.float64]:
    """Apply the transfer matrices to one density without forming their product.

    Equal to ``heat_forward_matrix(grid, dst_edges, taus, d) @ density`` but the
    per-axis matrices are contracted one axis at a time, so a fine source grid in
    2-D or 3-D costs memory K · n_dst · n_src per axis only.

    Args:
        grid: Source cells.
        dst_edges: One array of target-cell edges per axis.
        taus: Times τ ≥ 0 (K,).
        diffusivity: d > 0.
        density: Values on the source cells (grid.n_cells,), C order.

    Returns:
        Target-cell averages (K, n_dst).
    """
    box = grid.box
    if len(dst_edges) != box.dim:
        raise ValueError(f"need target edges for {box.dim} axes, got {len(dst_edges)}")
    u = np.asarray(density, dtype=np.float64)
    if u.shape != (grid.n_cells,):
        raise ValueError(f"density must have shape ({grid.n_cells},), got {u.shape}")
    ts = np.atleast_1d(np.asarray(taus, dtype=np.float64))
    v = np.broadcast_to(u.reshape(grid.shape), (ts.size, *grid.shape))
    for a in range(box.dim):  # contract one axis at a time
        t = heat_transfer(
            grid.edges(a), dst_edges[a], box.low[a], box.lengths[a], ts, diffusivity
        )
        v = np.moveaxis(
            np.einsum("kij,kj...->ki...", t, np.moveaxis(v, a + 1, 1)), 1, a + 1
        )
    return v.reshape(ts.size, -1)


def neumann_laplacian(n: int, h: float) -> NDArray[np.float64]:
    """The cell-centred finite-difference Laplacian with zero-flux walls (n × n).

    Interior rows are (1, −2, 1)/h²; the wall rows are (−1, 1)/h² (no flux through
    the wall). It is symmetric and its columns sum to zero (mass is conserved).
    """
    if n < 2:
        raise ValueError(f"need at least 2 cells, got {n}")
    lap = np.zeros((n, n))
    i = np.arange(n - 1)
    lap[i, i + 1] = lap[i + 1, i] = 1.0
    lap[np.arange(n), np.arange(n)] = -2.0
    lap[0, 0] = lap[-1, -1] = -1.0
    return lap / h**2


class FiniteDifferenceHeat:
    """Implicit-Euler finite differences for ∂t u = d Δu on an interval, Neumann walls.

    One step is u ← (I − δt d L)⁻¹ u with L the cell-centred zero-flux Laplacian of
    :func:`neumann_laplacian`. The inverse is formed once (dense; the grids here
    have at most a few hundred cells), so a step is one matrix–vector product. The
    step matrix is symmetric, so the same step also advances the backward (adjoint)
    heat equation.

    Args:
        n: Number of cells.
        length: Length of the interval.
        diffusivity: d > 0.
        dt: Time step δt > 0.
    """

    def __init__(self, n: int, length: float, diffusivity: float, dt: float) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if not (np.isfinite(diffusivity) and diffusivity > 0):
            raise ValueError(f"diffusivity must be > 0, got {diffusivity!r}")
        self.n = int(n)
        self.h = float(length) / self.n
        self.dt = float(dt)
        self.diffusivity = float(diffusivity)
        lap = neumann_laplacian(self.n, self.h)
        self.step_matrix = np.linalg.inv(
            np.eye(self.n) - self.dt * self.diffusivity * lap
        )

    def step(self, u: NDArray, n_steps: int = 1) -> NDArray:
        """Advance u (n,) or a batch (n, m) by ``n_steps`` implicit steps."""
        for _ in range(n_steps):
            u = self.step_matrix @ u
        return u
