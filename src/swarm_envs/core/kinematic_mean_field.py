"""The mean field of unicycle and run-and-tumble swarms in phase space (x, θ).

The density P(x, θ, t) of agents with heading θ obeys

    ∂t P = −∇·(v(x) e(θ) P) + D_r ∂²θ P − λ(x) P + (λ(x) / 2π) ∫ P dθ'

(v the speed, D_r the rotational diffusion, λ the tumble rate), with walls that
either reflect (an agent hitting a wall leaves it with the mirrored heading) or
block (the flux into the wall is zero: the slide rule). :class:`HeadingMeanField`
discretises it by finite volumes on a box: n × n cells times ``n_headings``
directions θ_k = 2π (k + ½) / n_θ (n_θ a multiple of 4, so that the mirror images
of directions are directions), upwind fluxes in x (the face flux of direction k is
v e_k P of the cell it leaves), second differences in θ and uniform redistribution
for tumbles. The result is the generator Q of a continuous-time Markov chain on
(cell, direction): dm/dt = Q m for the masses m.

With v = c / F at the cell centres the masses m ∝ F (the same in every direction)
are stationary *exactly*: every face flux of direction k is c e_k times the same
constant, the reflected flux at a wall enters the mirrored direction of the same
cell at the rate it left, and the angular terms vanish on a uniform heading law
(the residual is rounding, ~1e-16; ``tests/test_kinematics_mean_field.py``). The
spectral gap (the slowest decay rate) compares with the diffusive laws'
(:meth:`swarm_envs.core.MeanField.spectral_gap`) under equal actuation bounds
(docs/kinematics.md).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.fields import ScalarField

__all__ = ["HeadingMeanField"]


class HeadingMeanField:
    """The finite-volume generator of the (x, θ) mean field on a 2-D box.

    Args:
        box: The box.
        speed: v at the cell centres, (n, n) (first axis x), ≥ 0.
        n_headings: Directions, a multiple of 4.
        d_rot: Rotational diffusion D_r ≥ 0.
        tumble: λ at the cell centres (n, n), or None (no tumbles).
        walls: ``"specular"`` or ``"slide"``.

    Raises:
        ValueError: On a bad shape or value, naming it.
    """

    def __init__(
        self,
        box: Box,
        speed: ArrayLike,
        n_headings: int = 16,
        d_rot: float = 0.0,
        tumble: ArrayLike | None = None,
        walls: str = "specular",
    ) -> None:
        v = np.asarray(speed, dtype=np.float64)
        if v.ndim != 2 or box.dim != 2:
            raise ValueError(f"speed must be (n, n) on a 2-D box, got {v.shape}")
        if not (np.isfinite(v).all() and (v >= 0).all()):
            raise ValueError("speed must be finite and ≥ 0")
        if n_headings < 4 or n_headings % 4:
            raise ValueError(f"n_headings must be a multiple of 4, got {n_headings}")
        if walls not in ("specular", "slide"):
            raise ValueError(f"walls must be 'specular' or 'slide', got {walls!r}")
        if not (np.isfinite(d_rot) and d_rot >= 0):
            raise ValueError(f"d_rot must be ≥ 0, got {d_rot!r}")
        self.box = box
        self.shape = v.shape
        self.grid = CellGrid(box, v.shape)
        self.n_headings = int(n_headings)
        self.walls = walls
        nx, ny = v.shape
        nk = self.n_headings
        h = np.asarray(box.lengths, dtype=np.float64) / np.array([nx, ny])
        theta = 2.0 * np.pi * (np.arange(nk) + 0.5) / nk
        ex, ey = np.cos(theta), np.sin(theta)
        gx, gy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        ix, iy = gx.ravel(), gy.ravel()
        vflat = v.ravel()
        cells = nx * ny
        rows: list[NDArray] = []
        cols: list[NDArray] = []
        rates: list[NDArray] = []

        def add(src: NDArray, dst: NDArray, rate: NDArray) -> None:
            rows.append(dst)
            cols.append(src)
            rates.append(rate)

        mirror_x = (nk // 2 - 1 - np.arange(nk)) % nk  # θ → π − θ
        mirror_y = nk - 1 - np.arange(nk)  # θ → −θ
        for k in range(nk):  # directions (a few dozen), not agents
            base = k * cells
            for comp, axis, n_ax, mirror in (
                (ex[k], 0, nx, mirror_x),
                (ey[k], 1, ny, mirror_y),
            ):
                if abs(comp) < 1e-15:
                    continue
                rate = vflat * abs(comp) / h[axis]
                pos = ix if axis == 0 else iy
                step = 1 if comp > 0 else -1
                inside = (pos + step >= 0) & (pos + step < n_ax)
                src = np.flatnonzero(inside)
                dst_cell = src + (step * ny if axis == 0 else step)
                add(base + src, base + dst_cell, rate[src])
                if walls == "specular":
                    at = np.flatnonzero(~inside)
                    add(base + at, int(mirror[k]) * cells + at, rate[at])
        idx = np.arange(cells)
        if d_rot > 0:
            r = np.full(cells, d_rot / (2.0 * np.pi / nk) ** 2)
            for k in range(nk):
                for kk in ((k + 1) % nk, (k - 1) % nk):
                    add(k * cells + idx, kk * cells + idx, r)
        if tumble is not None:
            lam = np.asarray(tumble, dtype=np.float64).ravel()
            if lam.shape != (cells,) or not (
                np.isfinite(lam).all() and (lam >= 0).all()
            ):
                raise ValueError(
                    f"tumble must be (n, n), finite and ≥ 0, got {np.shape(tumble)}"
                )
            for k in range(nk):
                for kk in range(nk):
                    if kk != k:
                        add(k * cells + idx, kk * cells + idx, lam / nk)
        src = np.concatenate(cols)
        dst = np.concatenate(rows)
        val = np.concatenate(rates)
        size = cells * nk
        out = np.bincount(src, weights=val, minlength=size)
        self.generator = sp.csc_matrix(
            (
                np.concatenate([val, -out]),
                (
                    np.concatenate([dst, np.arange(size)]),
                    np.concatenate([src, np.arange(size)]),
                ),
            ),
            shape=(size, size),
        )

    @classmethod
    def for_law(
        cls,
        field: ScalarField,
        c: float,
        n: int = 32,
        n_headings: int = 16,
        d_rot: float = 0.0,
        tumble_rate: float | None = None,
        v_top: float | None = None,
        walls: str = "specular",
    ) -> HeadingMeanField:
        """The mean field of v = c / F (and λ = rate · v / v_top) on ``field``'s box."""
        box = field.domain
        grid = CellGrid(box, (n, n))
        f = field.value(grid.centers()).reshape(n, n)
        v = c / f
        lam = None
        if tumble_rate is not None:
            lam = tumble_rate * v / (v_top if v_top else float(v.max()))
        return cls(box, v, n_headings, d_rot, lam, walls)

    @property
    def size(self) -> int:
        """Unknowns: cells × directions."""
        return int(self.generator.shape[0])

    def uniform_in_heading(self, masses: ArrayLike) -> NDArray[np.float64]:
        """The state with cell masses ``masses`` (n, n) spread evenly over directions."""
        m = np.asarray(masses, dtype=np.float64).ravel()
        return np.tile(m / m.sum(), self.n_headings) / self.n_headings

    def marginal(self, state: ArrayLike) -> NDArray[np.float64]:
        """Cell masses (n, n) of a state (summed over directions)."""
        s = np.asarray(state, dtype=np.float64).reshape(self.n_headings, -1)
        return s.sum(axis=0).reshape(self.shape)

    def residual(self, state: ArrayLike) -> float:
        """Max |Q m| relative to the largest rate times max m: 0 when stationary."""
        m = np.asarray(state, dtype=np.float64)
        scale = np.abs(self.generator.diagonal()).max() * np.abs(m).max()
        return float(np.abs(self.generator @ m).max() / scale)

    def stationary(self) -> NDArray[np.float64]:
        """The stationary state (sums to 1): Q's null vector."""
        q = self.generator.tolil(copy=True)
        q[0, :] = 1.0
        rhs = np.zeros(self.size)
        rhs[0] = 1.0
        return np.asarray(spla.spsolve(q.tocsc(), rhs))

    def spectral_gap(self, n_eigs: int = 8) -> float:
        """The slowest decay rate, min over λ ≠ 0 of −Re λ (shift-invert Arnoldi near 0)."""
        q = self.generator
        scale = float(np.abs(q.diagonal()).max())
        v0 = np.random.default_rng(0).random(self.size) + 0.5
        vals = spla.eigs(
            q,
            k=n_eigs,
            sigma=1e-7 * scale,
            which="LM",
            return_eigenvectors=False,
            v0=v0,
        )
        nonzero = vals[np.abs(vals) > 1e-9 * scale]
        return float(np.min(-nonzero.real))
