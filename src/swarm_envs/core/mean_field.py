"""Finite-volume mean field of the swarm: the PDE of ``docs/science.md`` on a cell grid.

With active density y1 and passive density y2,

    ∂t y1 = Δ(D² y1) − ∇·(a y1) − H y1 + k y2,     ∂t y2 = H y1 − k y2,
    n·(∇(D² y1) − a y1) = 0 on ∂Ω.

The unknowns are cell masses m_i = y_i |cell| (probabilities), so the discrete
generator Q is a rate matrix whose columns sum to zero: mass is conserved exactly. The
flux across the face between neighbouring cells i → j (spacing h) is

    J = −(D²_j y_j − D²_i y_i) / h + a_f (y_i + y_j) / 2,

with D² at cell centres and the drift a_f at the face. Walls have no faces (zero flux).

On a grid over a domain with obstacles (a ``FreeCellGrid``) the same scheme runs on
cut cells: cell i holds the free volume V_i = φ_i |cell| and the face between i and j
is open over a fraction ω_ij of its area, so the rate i → j is
ω_ij/φ_i · (D²_i/h² + a_f/(2h)); obstacle faces are closed (zero flux) and cells with
no free volume carry no mass. The stationary masses of both exact laws are then
m_i ∝ F(x_i) V_i, still to round-off (the face flux vanishes whatever ω and φ).
Controls are evaluated by a *law* from local observations, exactly as agents would:
at a centre the observation is (F_i, ∇F(x_i)); at a face it is the face reconstruction
(F_f = (F_i + F_j)/2, ∂_αF = (F_j − F_i)/h along the face normal α). With this choice
the discrete μ_π ∝ F(x_i) is stationary to round-off for both the diffusion law and
the corrected advection–diffusion law (the flux telescopes to zero on every face).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import CellGrid
from swarm_envs.core.fields import ScalarField
from swarm_envs.core.free_grid import FreeCellGrid

__all__ = ["ControlFn", "MeanField"]

#: A law as a function of local observations: (F (n,), ∇F (n, d)) -> (D, a, H),
#: with D (n,), a (n, d) or None, H (n,) or None.
ControlFn = Callable[[NDArray, NDArray], tuple[NDArray, NDArray | None, NDArray | None]]


@dataclass
class MeanField:
    """The discrete generator of the swarm's mean field on a grid.

    Build it with :meth:`from_controls` (a law evaluated from the field) or directly
    from control arrays.

    Args:
        grid: Cell grid over the domain.
        diffusion: D at the cell centres, shape (n_cells,).
        drift: Drift normal to each face: a list with one array per axis, of shape
            ``grid.shape`` with that axis one shorter (face between cells j, j+1).
            None for no drift.
        switching: H at the cell centres (n_cells,), or None (then there is no
            passive species and the state is the active mass alone).
        k: Passive→active rate (used only with ``switching``).
    """

    grid: CellGrid
    generator: sp.csc_matrix
    two_species: bool

    def __init__(
        self,
        grid: CellGrid,
        diffusion: ArrayLike,
        drift: list[NDArray] | None = None,
        switching: ArrayLike | None = None,
        k: float = 0.0,
    ) -> None:
        n = grid.n_cells
        d2 = np.asarray(diffusion, dtype=np.float64) ** 2
        if d2.shape != (n,) or not np.isfinite(d2).all():
            raise ValueError(
                f"diffusion must be finite with shape ({n},), got {d2.shape}"
            )
        if switching is not None:
            h_arr = np.asarray(switching, dtype=np.float64)
            if h_arr.shape != (n,) or not np.isfinite(h_arr).all() or h_arr.min() < 0:
                raise ValueError(f"switching must be finite, ≥ 0, shape ({n},)")
            if not (np.isfinite(k) and k > 0):
                raise ValueError(f"k must be > 0 with switching, got {k!r}")
        self.grid = grid
        self.k = float(k)
        # A grid over a domain with obstacles (a FreeCellGrid) knows the free space.
        free_grid = grid if isinstance(grid, FreeCellGrid) else None
        if free_grid is not None:
            free_grid.check_connected()
            self._free: NDArray | None = free_grid.free_cells
        else:
            self._free = None
        idx = np.arange(n).reshape(grid.shape)
        rows, cols, vals = [], [], []
        for ax in range(grid.dim):
            h = grid.spacing[ax]
            lo = np.take(idx, np.arange(grid.shape[ax] - 1), axis=ax).ravel()
            hi = np.take(idx, np.arange(1, grid.shape[ax]), axis=ax).ravel()
            if drift is not None:
                a = np.asarray(drift[ax], dtype=np.float64).ravel()
                if a.shape != lo.shape or not np.isfinite(a).all():
                    raise ValueError(
                        f"drift on axis {ax} must be finite, {lo.size} faces"
                    )
            else:
                a = np.zeros(lo.size)
            r_up = d2[lo] / h**2 + a / (2 * h)  # rate lo -> hi
            r_dn = d2[hi] / h**2 - a / (2 * h)  # rate hi -> lo
            if free_grid is not None:
                # Cut cells: open face share over free volume share.
                vol = free_grid.volume_fraction
                face = free_grid.face_fraction[ax].ravel()
                keep = face > 0
                lo, hi, face = lo[keep], hi[keep], face[keep]
                r_up = r_up[keep] * face / vol[lo]
                r_dn = r_dn[keep] * face / vol[hi]
            rows += [hi, lo, lo, hi]
            cols += [lo, lo, hi, hi]
            vals += [r_up, -r_up, r_dn, -r_dn]
        q = sp.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(n, n),
        ).tocsc()
        self.two_species = switching is not None
        if self.two_species:
            hh = sp.diags(np.asarray(switching, dtype=np.float64))
            kk = self.k * sp.identity(n)
            q = sp.bmat([[q - hh, kk], [hh, -kk]], format="csc")
        self.generator = q
        self._lu_cache: dict[float, Callable[[NDArray], NDArray]] = {}

    # ------------------------------------------------------------- builders
    @classmethod
    def from_controls(
        cls,
        field: ScalarField,
        grid: CellGrid | int,
        controls: ControlFn,
        k: float = 0.0,
    ) -> MeanField:
        """Evaluate a law from local observations on the grid and build the generator.

        Args:
            field: The field F the agents sense.
            grid: Cell grid (or cells per axis).
            controls: The law as a function (F, ∇F) -> (D, a, H); see :data:`ControlFn`.
            k: Passive→active rate.
        """
        if not isinstance(grid, CellGrid):
            grid = CellGrid(field.domain, grid)
        c = grid.centers()
        f_c = field.value(c)
        g_c = field.gradient(c)
        d_c, _, h_c = controls(f_c, g_c)
        d_c = np.broadcast_to(np.asarray(d_c, dtype=np.float64), f_c.shape)
        drift: list[NDArray] | None = None
        f_arr = grid.to_array(f_c)
        g_arr = g_c.reshape(*grid.shape, grid.dim)
        faces: list[NDArray] = []
        any_drift = False
        for ax in range(grid.dim):
            n_ax = grid.shape[ax]
            f_lo = np.take(f_arr, np.arange(n_ax - 1), axis=ax)
            f_hi = np.take(f_arr, np.arange(1, n_ax), axis=ax)
            g_lo = np.take(g_arr, np.arange(n_ax - 1), axis=ax)
            g_hi = np.take(g_arr, np.arange(1, n_ax), axis=ax)
            f_face = 0.5 * (f_lo + f_hi)
            g_face = 0.5 * (g_lo + g_hi)
            g_face[..., ax] = (f_hi - f_lo) / grid.spacing[ax]
            _, a_face, _ = controls(f_face.ravel(), g_face.reshape(-1, grid.dim))
            if a_face is None:
                faces.append(np.zeros(f_face.size))
            else:
                any_drift = True
                faces.append(np.asarray(a_face, dtype=np.float64)[:, ax])
        if any_drift:
            drift = faces
        sw = None
        if h_c is not None:
            sw = np.broadcast_to(np.asarray(h_c, dtype=np.float64), f_c.shape)
            if not np.any(sw > 0):
                sw = None
        return cls(grid, d_c, drift, sw, k)

    # -------------------------------------------------------------- queries
    @property
    def size(self) -> int:
        """Number of unknowns (n_cells, or 2 n_cells with a passive species)."""
        return self.generator.shape[0]

    def initial(self, masses: ArrayLike) -> NDArray:
        """Full state from active cell masses (passive mass zero), normalised to 1."""
        m = np.asarray(masses, dtype=np.float64).ravel()
        if m.shape != (self.grid.n_cells,) or m.min() < 0 or not m.sum() > 0:
            raise ValueError(
                f"initial masses must be ≥ 0 with shape ({self.grid.n_cells},) and "
                "positive total"
            )
        if self._free is not None:
            blocked = np.ones(m.size, dtype=bool)
            blocked[self._free] = False
            if m[blocked].any():
                j = int(np.flatnonzero(blocked & (m > 0))[0])
                raise ValueError(
                    f"initial masses put mass in cell {j}, which has no free volume"
                )
        m = m / m.sum()
        if self.two_species:
            m = np.concatenate([m, np.zeros_like(m)])
        return m

    def total(self, state: NDArray) -> NDArray:
        """Active + passive cell masses (..., n_cells) of a state (..., size)."""
        if self.two_species:
            n = self.grid.n_cells
            return state[..., :n] + state[..., n:]
        return state

    def residual(self, state: ArrayLike) -> float:
        """Max |Q m| relative to the largest rate times max m: 0 for a stationary m."""
        m = np.asarray(state, dtype=np.float64)
        scale = np.abs(self.generator.diagonal()).max() * np.abs(m).max()
        return float(np.abs(self.generator @ m).max() / scale)

    def _unknowns(self) -> NDArray | None:
        """Indices of the state entries that can hold mass (None: all of them)."""
        if self._free is None:
            return None
        if self.two_species:
            return np.concatenate([self._free, self._free + self.grid.n_cells])
        return self._free

    def stationary(self) -> NDArray:
        """The stationary state (sums to 1): the null vector of Q."""
        keep = self._unknowns()
        q = self.generator if keep is None else self.generator[keep][:, keep]
        q = q.tolil(copy=True)
        q[0, :] = 1.0
        rhs = np.zeros(q.shape[0])
        rhs[0] = 1.0
        sol = spla.spsolve(q.tocsc(), rhs)
        if keep is None:
            return sol
        out = np.zeros(self.size)
        out[keep] = sol
        return out

    def evolve(
        self,
        state: ArrayLike,
        times: ArrayLike,
        method: str = "expm",
        dt: float | None = None,
    ) -> NDArray:
        """The state at each of ``times`` (ascending, ≥ 0) from ``state`` at time 0.

        Args:
            state: Initial state (size,), e.g. from :meth:`initial`.
            times: Output times.
            method: ``"expm"`` (exact in time, scipy's ``expm_multiply``; its cost
                grows with ‖Q‖·t, i.e. with fine grids and long times) or
                ``"implicit"`` (backward Euler with steps of at most ``dt``:
                L-stable, first order, one sparse LU factorisation per interval).
            dt: Step for ``"implicit"`` (default: 1/200 of the last time).

        Returns:
            Array (len(times), size).
        """
        y = np.asarray(state, dtype=np.float64).copy()
        ts = np.asarray(times, dtype=np.float64)
        if ts.ndim != 1 or np.any(np.diff(ts) < 0) or (ts.size and ts[0] < 0):
            raise ValueError("times must be a 1-D ascending array of values ≥ 0")
        out = np.empty((ts.size, self.size))
        t = 0.0
        if method == "expm":
            for i, ti in enumerate(ts):
                if ti > t:
                    y = spla.expm_multiply(self.generator * (ti - t), y)
                    t = ti
                out[i] = y
            return out
        if method != "implicit":
            raise ValueError(f"method must be 'expm' or 'implicit', got {method!r}")
        step = (
            dt if dt is not None else (ts[-1] / 200 if ts.size and ts[-1] > 0 else 1.0)
        )
        if not step > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        for i, ti in enumerate(ts):
            if ti > t:
                # Equal substeps no longer than `step` that land exactly on ti.
                n_sub = int(np.ceil((ti - t) / step - 1e-9))
                solve = self._solver((ti - t) / n_sub)
                for _ in range(n_sub):
                    y = solve(y)
                t = ti
            out[i] = y
        return out

    def _solver(self, dt: float) -> Callable[[NDArray], NDArray]:
        """LU solver of (I − dt Q); the last few factorisations are kept."""
        key = round(dt, 15)
        if key not in self._lu_cache:
            if len(self._lu_cache) >= 4:
                self._lu_cache.pop(next(iter(self._lu_cache)))
            a = (sp.identity(self.size, format="csc") - dt * self.generator).tocsc()
            self._lu_cache[key] = spla.splu(a).solve
        return self._lu_cache[key]

    def spectral_gap(self, n_eigs: int = 6) -> float:
        """The slowest decay rate: min over λ ≠ 0 of −Re λ for the eigenvalues λ of Q.

        Computed by shift-invert Arnoldi (``scipy.sparse.linalg.eigs``) near 0, so
        ‖m(t) − m_∞‖ ~ exp(−gap · t) for generic initial states.
        """
        keep = self._unknowns()
        q = self.generator if keep is None else self.generator[keep][:, keep].tocsc()
        size = q.shape[0]
        scale = float(np.abs(q.diagonal()).max())
        sigma = 1e-7 * scale
        kk = min(n_eigs, size - 2)
        # A fixed start vector makes the result reproducible to the last digit.
        v0 = np.random.default_rng(0).random(size) + 0.5
        vals = spla.eigs(
            q, k=kk, sigma=sigma, which="LM", return_eigenvectors=False, v0=v0
        )
        vals = vals[np.argsort(np.abs(vals))]
        nonzero = vals[np.abs(vals) > 1e-9 * scale]
        return float(np.min(-nonzero.real))
