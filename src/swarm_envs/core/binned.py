"""The binned (particle-mesh) kernel density estimate of :mod:`swarm_envs.core.sensing`.

The standard binned KDE: the agents' linear-binning weights on a grid of nodes
of spacing h ≤ r/m (:data:`PER_RADIUS` m = 4), a discrete convolution of the
node counts with the kernel K(s) = 1 − |s|²/r² (and with ∇K) by FFT
(:func:`scipy.fft.rfftn`, the kernels' spectra computed once), and multilinear
interpolation back to the agents with the same weights. Its cost is O(N + nodes)
per step, with no pair list.

It is an exact kernel estimate for the effective kernel

    K_h(x, y) = Σ_g Σ_g' φ_g(x) K(g − g') φ_g'(y)

(φ_g the multilinear hat of node g), K smoothed by the two hats (a variance of
h²/3 per axis added to K's r²/6 in 2-D: m = 4 adds 12 %). So everything the exact
estimator guarantees carries over with K_h in place of K:

* the agent's own weight is taken back exactly (Σ_ab φ_a φ_b K(g_a − g_b) over
  its cell's corners); its gradient term is zero by symmetry;
* the mass is M_h(x) = ∫_Ω K_h(x, y) dy = Σ_g φ_g(x) (K ∗ w)_g with the free
  space's node weights w_g = ∫_Ω φ_g (exact for a box, whose walls are grid lines:
  h^d times ½ per wall; otherwise a midpoint quadrature on 4^d points per cell,
  fewer on grids past 2²⁴ points), so a uniform swarm reads exactly 1 in the
  mean field on a box, walls and corners included (to the quadrature elsewhere),
  and its gradient exactly 0.

Bits do not depend on threads or backends: the weights are rounded to multiples
of 2⁻²⁶ and summed as integer-valued float64 (exact, so in any order), and the
FFT and gathers are numpy/scipy's own, the same on every backend.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sfft

import swarm_envs.core.engine.backend as backend

__all__ = ["PER_RADIUS", "BinnedKDE"]

#: Grid nodes per sensing radius (h = r/m; the smoothing adds (h²/3)/(r²/6) = 2/m²).
PER_RADIUS = 4
#: Most cells per axis.
_MAX_CELLS = {1: 1 << 20, 2: 4096, 3: 256}
#: Units of the binning weights.
_UNIT = float(1 << 26)
#: 1.5·2⁵²: (v + M) − M rounds |v| < 2⁵¹ to the nearest integer (ties to even).
_ROUND = 6755399441055744.0


class BinnedKDE:
    """Σ_j K_h(x_i, x_j) and its x-gradient for every agent, on a grid.

    Args:
        domain: The free space (``low``, ``high``, ``contains``, ``dim``).
        radius: r.
        gradient: Whether :meth:`sums` will be asked for gradients.
        threads: FFT workers (results do not depend on them).
    """

    def __init__(
        self, domain: Any, radius: float, gradient: bool = True, threads: int = 1
    ) -> None:
        self.dim = d = int(domain.dim)
        self.low = np.asarray(domain.low, dtype=np.float64).reshape(d)
        self.high = np.asarray(domain.high, dtype=np.float64).reshape(d)
        self.radius = r = float(radius)
        self.threads = max(1, int(threads))
        span = self.high - self.low
        cells = np.minimum(np.ceil(PER_RADIUS * span / r), _MAX_CELLS[d]).astype(int)
        self.cells = cells = np.maximum(cells, 1)
        self.h = h = span / cells
        self.nodes = nodes = cells + 1
        half = np.floor(r / h).astype(int)
        # Linear (not circular) convolution: pad by the kernel's reach.
        self.shape = tuple(
            sfft.next_fast_len(int(nodes[a] + half[a]), real=(a == d - 1))
            for a in range(d)
        )
        self.strides = np.array(
            [int(np.prod(self.shape[a + 1 :])) for a in range(d)], dtype=np.int64
        )
        self.size = int(np.prod(self.shape))
        # The kernels on the node offsets, wrapped (offset o at index o mod L).
        offs = np.meshgrid(
            *[np.arange(-half[a], half[a] + 1) * h[a] for a in range(d)],
            indexing="ij",
        )
        s2 = sum(o * o for o in offs)
        inside = s2 < r * r
        ker = np.where(inside, 1.0 - s2 / (r * r), 0.0)
        # output_g = Σ_g' k(g − g') C_g': ∇_x K(y − x) = 2 (y − x)/r², y − x = −(g − g')
        kers = [ker] + [np.where(inside, -2.0 * o / (r * r), 0.0) for o in offs]
        wrap = np.ix_(
            *[np.arange(-half[a], half[a] + 1) % self.shape[a] for a in range(d)]
        )
        spectra = []
        for kk in kers:
            full = np.zeros(self.shape)
            full[wrap] = kk
            spectra.append(sfft.rfftn(full, workers=1))
        # (single precision for the per-step FFTs: the sums are read to ~10⁻⁶)
        self._spectra = np.stack(spectra if gradient else spectra[:1])[:, None].astype(
            np.complex64
        )
        # Corner offsets and the kernel between two corners of one cell.
        self.corner_bits = np.array(
            [[(c >> (d - 1 - a)) & 1 for a in range(d)] for c in range(1 << d)]
        )
        self.corner_offsets = self.corner_bits @ self.strides
        diff = self.corner_bits[:, None, :] ^ self.corner_bits[None, :, :]
        cs2 = ((diff * h) ** 2).sum(-1)
        self._self_kernel = np.where(cs2 < r * r, 1.0 - cs2 / (r * r), 0.0)
        # The free space's node weights and the mass tables (1 + d channels).
        w = self._free_weights(domain)
        pad = np.zeros(self.shape)
        pad[tuple(slice(0, n) for n in nodes)] = w
        fw = sfft.rfftn(pad, workers=1)
        tables = []
        for a, spec in enumerate(spectra):
            t = sfft.irfftn(fw * spec, s=self.shape, workers=1)
            tables.append(np.clip(t, 0.0, None) if a == 0 else t)
        #: (size, 1 + d): M_h and ∇M_h at the nodes (padded layout).
        self.mass_table = np.stack([t.reshape(-1) for t in tables], axis=-1)
        self._mass_flat = np.ascontiguousarray(self.mass_table).reshape(-1)
        self._inv_h = 1.0 / h
        self._buf_shape: tuple[int, int] = (-1, -1)
        self._buf: dict[str, NDArray] = {}
        # Cells (by their first corner) whose corners all hold the bulk mass and
        # no gradient: their agents read (M_bulk, 0) without the table.
        bulk_nodes = np.zeros(self.size, dtype=bool)
        mnode = self.mass_table[:, 0]
        ref = float(mnode.max())
        bulk_nodes[:] = (np.abs(mnode - ref) <= 1e-9 * ref) & (
            np.abs(self.mass_table[:, 1:]).max(-1) <= 1e-9 * ref / r
        )
        cells_ok = np.ones(self.size, dtype=bool)
        for off in self.corner_offsets:
            cells_ok[: self.size - off] &= bulk_nodes[off:]
            if off:
                cells_ok[self.size - off :] = False
        self.bulk = cells_ok
        m_nodes = tables[0][tuple(slice(0, n) for n in nodes)]
        self.mass_min = float(m_nodes[w > 0].min())
        self.mass_bulk = ref
        self.grad_mass_max = float(np.abs(self.mass_table[:, 1:]).max())

    # ------------------------------------------------------------ the grid
    def _free_weights(self, domain: Any) -> NDArray[np.float64]:
        """w_g = ∫_Ω φ_g: trapezoidal h^d weights for a box, else a quadrature."""
        d, h, cells = self.dim, self.h, self.cells
        from swarm_envs.core.domain import Box

        if type(domain) is Box:
            w = np.ones(tuple(self.nodes)) * float(np.prod(h))
            for a in range(d):
                sl = [slice(None)] * d
                for end in (0, -1):
                    sl[a] = end  # type: ignore[call-overload]
                    w[tuple(sl)] *= 0.5
            return w
        # Midpoints of 4^d sub-cells per cell (2^d or 1 on grids past 2²⁴ points),
        # each spreading its volume to the cell's corners by the hats (exact for
        # multilinear φ on free sub-cells).
        per = 4  # (fewer on large grids: construction stays within ~2²⁴ points)
        while per > 1 and float(np.prod(cells)) * per**d > 2.0**24:
            per //= 2
        sub = (np.arange(per) + 0.5) / per
        w = np.zeros(tuple(self.nodes))
        vol = float(np.prod(h)) / per**d
        for i0 in range(cells[0]):  # one slab of cells at a time (memory)
            axes = [(i0 + sub) * h[0] + self.low[0]] + [
                (np.arange(cells[a])[:, None] + sub[None, :]).reshape(-1) * h[a]
                + self.low[a]
                for a in range(1, d)
            ]
            mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)
            free = np.asarray(domain.contains(mesh), dtype=np.float64) * vol
            u = (mesh - self.low) / h
            base = np.minimum(np.floor(u).astype(np.int64), cells - 1)
            t = u - base
            for bits in self.corner_bits:
                phi = np.prod(np.where(bits, t, 1.0 - t), axis=-1)
                idx = base + bits
                np.add.at(w, tuple(idx.T), phi * free)
        return w

    def _bin(self, x: NDArray[np.float32], mcols: int) -> tuple[NDArray, ...]:
        """Bin the agents.

        Returns:
            Corner indices (B, N, 2^d) (padded, with the swarm's offset), their
            weights (multiples of 2⁻²⁶ summing to 1), the node counts (B·size,),
            the agents' own weights Σ_ab φ_a φ_b K(g_a − g_b) (B, N) and the mass
            table's first ``mcols`` columns at the agents (B, N, 1 + d).
        """
        b, n, d = x.shape
        nc = 1 << d
        buf = self._buffers(b, n)
        idx, phi, own, mass = buf["idx"], buf["phi"], buf["own"], buf["mass"]
        kern = self._self_kernel
        if backend.fast_enabled():
            from swarm_envs.core import _binned_numba as fast

            counts = buf["counts"]
            counts[:] = 0.0
            tail = (kern, self._mass_flat, mcols, own, mass, self.bulk, self.mass_bulk)
            if d == 2:
                fast.bin_agents_2d(
                    x, self.low, self._inv_h, self.cells, self.strides, self.size,
                    _UNIT, counts, *tail,
                )  # fmt: skip
            else:
                fast.bin_agents(
                    x, self.low, self._inv_h, self.cells, self.strides, self.size,
                    self.corner_bits, self.corner_offsets, _UNIT, idx, phi, counts,
                    *tail,
                )  # fmt: skip
            return idx, phi, counts, own, mass
        u = (x.astype(np.float64) - self.low) * self._inv_h
        i0 = np.clip(np.floor(u), 0, self.cells - 1)
        t = np.clip(u - i0, 0.0, 1.0)
        base_swarm = (np.arange(b, dtype=np.int64) * self.size)[:, None]
        base = base_swarm
        for a in range(d):
            base = base + i0[..., a].astype(np.int64) * self.strides[a]
        idx[:] = base[..., None] + self.corner_offsets
        rest = np.full((b, n), _UNIT)
        for c in range(1, nc):
            bits = self.corner_bits[c]
            p = t[..., 0] if bits[0] else 1.0 - t[..., 0]
            for a in range(1, d):
                p = p * (t[..., a] if bits[a] else 1.0 - t[..., a])
            q = (p * _UNIT + _ROUND) - _ROUND
            phi[..., c] = q * (1.0 / _UNIT)
            rest -= q
        phi[..., 0] = rest * (1.0 / _UNIT)
        counts = np.bincount(
            idx.reshape(-1), weights=phi.reshape(-1), minlength=b * self.size
        )
        own[:] = 0.0
        for a in range(nc):
            inner = phi[..., 0] * kern[a, 0]
            for c in range(1, nc):
                inner += phi[..., c] * kern[a, c]
            own += phi[..., a] * inner
        mass[..., mcols:] = 0.0
        mass[..., :mcols] = self._gather(
            self._mass_flat, 1 + d, 1, mcols, idx, phi, self.size, numpy=True
        )
        inbulk = self.bulk[idx[..., 0] - base_swarm]
        mass[inbulk] = 0.0
        mass[inbulk, 0] = self.mass_bulk
        return idx, phi, counts, own, mass

    def _buffers(self, b: int, n: int) -> dict[str, NDArray]:
        """Arrays reused from step to step (fresh large arrays fault in pages)."""
        if self._buf_shape != (b, n):
            d, nc = self.dim, 1 << self.dim
            self._buf = {
                "idx": np.empty((b, n, nc), dtype=np.int64),
                "phi": np.empty((b, n, nc)),
                "own": np.empty((b, n)),
                "mass": np.zeros((b, n, 1 + d)),
                "counts": np.zeros(b * self.size),
                "out1": np.empty((b, n, 1)),
                f"out{1 + d}": np.empty((b, n, 1 + d)),
            }
            self._buf_shape = (b, n)
        return self._buf

    def _gather(
        self,
        table: NDArray,
        stride: int,
        cstride: int,
        cols: int,
        idx: NDArray,
        phi: NDArray,
        shift: int,
        numpy: bool = False,
    ) -> NDArray[np.float64]:
        """out[..., m] = Σ_c φ_c · table[(idx_c − s·shift)·stride + m·cstride].

        (corners in order, from 0.0: the same sums on both backends)
        """
        b, n, nc = idx.shape
        if numpy:
            out = np.empty((b, n, cols))
        else:
            out = self._buffers(b, n)[f"out{cols}"]
        if backend.fast_enabled() and not numpy:
            from swarm_envs.core import _binned_numba as fast

            fast.gather(table, stride, cstride, idx, phi, shift, out)
            return out
        local = idx - (np.arange(b, dtype=np.int64) * shift)[:, None, None]
        pos = local * stride
        out[:] = 0.0
        for m in range(cols):
            for c in range(nc):
                out[..., m] += phi[..., c] * table[pos[..., c] + m * cstride]
        return out

    def sums(
        self, x: NDArray[np.float32], gradient: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.float64]]:
        """Σ_{j≠i} K_h(x_i, x_j), its x-gradient and the mass table at the agents.

        Args:
            x: Positions (B, N, d) float32.
            gradient: Whether to compute ∇S.

        Returns:
            S (B, N), ∇S (B, N, d) or None, and (M_h, ∇M_h) (B, N, 1 + d).
        """
        b, n, d = x.shape
        cols = 1 + d if gradient else 1
        xs = np.ascontiguousarray(x, dtype=np.float32)
        idx, phi, counts, own, mass = self._bin(xs, cols)
        axes = tuple(range(2, d + 2))
        fc = sfft.rfftn(
            counts.reshape(1, b, *self.shape).astype(np.float32),
            axes=axes,
            workers=self.threads,
        )
        conv = sfft.irfftn(
            fc * self._spectra[:cols], s=self.shape, axes=axes, workers=self.threads
        )
        flat = conv.reshape(-1)
        if backend.fast_enabled() and d == 2:
            from swarm_envs.core import _binned_numba as fast

            outs = self._buffers(b, n)[f"out{cols}"]
            fast.gather_2d(
                xs, self.low, self._inv_h, self.cells, self.strides, self.size,
                _UNIT, flat, b * self.size, outs,
            )  # fmt: skip
        else:
            outs = self._gather(flat, 1, b * self.size, cols, idx, phi, 0)
        s = outs[..., 0] - own
        g = outs[..., 1:] if gradient else None
        return s, g, mass
