"""Observer data for field estimation: the two-phase swarm simulation and count records.

The paper's estimation experiment (Section IV-B; see ``docs/science.md``) has two phases:

1. **Convergence**, t ∈ [0, T1]: agents run the diffusion law D = c / sqrt(F)
   (:class:`~swarm_envs.policies.DiffusionLaw`, stepped by
   :meth:`~swarm_envs.core.swarm.Swarm.step`), from the paper's Gaussian at the
   centre (or uniform), so that at T1 their distribution is close to μ_F.
2. **Dispersion**, t ∈ (T1, T2]: agents diffuse with a constant diffusivity d, i.e.
   D = sqrt(d) in dX = sqrt(2) D dW, so the density obeys ∂t u = d Δu with Neumann
   walls. Reflected Brownian motion in a box is the fold of free Brownian motion, so
   one :meth:`~swarm_envs.core.swarm.Swarm.step` per observation interval is exact
   in distribution, whatever its length.

An observer sees only the fractions y_ω(t) = #{i : X_i(t) ∈ ω} / N of the agents in
the cells ω of a partition of a sub-box O ⊂ Ω, at snapshot times
T1 = t_0 < t_1 < … < t_K = T2. :class:`ObservedCells` is that partition,
:class:`CountRecord` the record (times × cells), and :func:`simulate_counts` produces
one for offline estimators. :func:`expected_fractions` gives the exact noise-free
mean-field data for a given density at T1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.fields import ScalarField
from swarm_envs.core.swarm import Swarm
from swarm_envs.estimation.heat import heat_apply
from swarm_envs.policies.laws import DiffusionLaw

__all__ = [
    "INIT_CONDITIONS",
    "CountRecord",
    "LawTable",
    "ObservedCells",
    "as_region",
    "check_observed_free",
    "converge",
    "disperse",
    "estimation_error",
    "expected_fractions",
    "observed_free_fraction",
    "phase1_gain",
    "sample_density",
    "simulate_counts",
    "snapshot_times",
]

INIT_CONDITIONS = ("gaussian", "uniform", "stationary")

# Resolution of the lookup table of D = c / sqrt(F) used in phase 1, per dimension.
_TABLE_RES = {1: 1 << 16, 2: 1024, 3: 128}


def as_region(observed: Box | ArrayLike, domain: Box) -> Box:
    """The observed sub-box O from a Box or a ``(low, high)`` pair, checked against Ω.

    Args:
        observed: A :class:`Box`, or ``(low, high)`` with scalars (1-D) or one
            number per axis.
        domain: The domain Ω.

    Returns:
        O as a Box.

    Raises:
        ValueError: If O is malformed, of the wrong dimension, or not inside Ω.
    """
    if isinstance(observed, Box):
        region = observed
    else:
        try:
            # Not a Box: a (low, high) pair, or the except below reports it.
            lo, hi = cast("Sequence[ArrayLike]", observed)
        except (TypeError, ValueError):
            raise ValueError(
                f"observed must be a Box or a (low, high) pair, got {observed!r}"
            ) from None
        region = Box(lo, hi)
    if region.dim != domain.dim:
        raise ValueError(
            f"observed region {region} is {region.dim}-D but the domain {domain} is "
            f"{domain.dim}-D"
        )
    tol = 1e-12 * float(domain.lengths.max())
    if np.any(region.low < domain.low - tol) or np.any(region.high > domain.high + tol):
        raise ValueError(f"observed region {region} lies outside the domain {domain}")
    return region


@dataclass(frozen=True, eq=False)
class ObservedCells:
    """A regular partition of the observed sub-box O into cells of a given width.

    Cells are numbered in C order (last axis fastest), like
    :class:`~swarm_envs.core.domain.CellGrid`. Agents outside O are counted in no
    cell, so the fractions over O sum to the share of the swarm inside O.

    Args:
        domain: The domain Ω.
        observed: O, see :func:`as_region`.
        cell_width: Cell width, one number or one per axis; it must divide the
            side lengths of O (the paper's 1/10 and 1/100 divide O = (0.7, 1)).

    Raises:
        ValueError: If O is not inside Ω, or the widths do not partition O.
    """

    domain: Box
    region: Box
    widths: NDArray[np.float64]
    shape: tuple[int, ...] = field(default=())

    def __init__(
        self, domain: Box, observed: Box | ArrayLike, cell_width: float | ArrayLike
    ) -> None:
        region = as_region(observed, domain)
        w = np.broadcast_to(np.asarray(cell_width, dtype=np.float64), (domain.dim,))
        if np.ndim(cell_width) > 1 or np.size(cell_width) not in (1, domain.dim):
            raise ValueError(
                f"cell_width must be a number or {domain.dim} numbers, "
                f"got {cell_width!r}"
            )
        if not np.isfinite(w).all() or np.any(w <= 0):
            raise ValueError(f"cell_width must be > 0, got {cell_width!r}")
        ratio = region.lengths / w
        n = np.rint(ratio)
        if np.any(n < 1) or np.any(np.abs(ratio - n) > 1e-6 * np.maximum(1.0, n)):
            raise ValueError(
                f"cell_width {w.tolist()} does not partition the observed region "
                f"{region}: side/width = {np.round(ratio, 4).tolist()} is not a whole "
                "number of cells"
            )
        w = region.lengths / n  # exact widths
        w.setflags(write=False)
        object.__setattr__(self, "domain", domain)
        object.__setattr__(self, "region", region)
        object.__setattr__(self, "widths", w)
        object.__setattr__(self, "shape", tuple(int(v) for v in n))

    def __repr__(self) -> str:
        return (
            f"ObservedCells(region={self.region!r}, widths={self.widths.tolist()}, "
            f"shape={self.shape})"
        )

    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return self.domain.dim

    @property
    def n_cells(self) -> int:
        """Number of observed cells."""
        return int(np.prod(self.shape))

    @property
    def cell_volume(self) -> float:
        """|ω|, the same for every cell."""
        return float(np.prod(self.widths))

    def edges(self, axis: int) -> NDArray[np.float64]:
        """Cell edges along one axis."""
        return np.linspace(
            self.region.low[axis], self.region.high[axis], self.shape[axis] + 1
        )

    def all_edges(self) -> list[NDArray[np.float64]]:
        """Cell edges for every axis."""
        return [self.edges(a) for a in range(self.dim)]

    def centers(self) -> NDArray[np.float64]:
        """Cell centres (n_cells, d) in C order."""
        return CellGrid(self.region, self.shape).centers()

    def counts(self, x: NDArray) -> NDArray[np.int64]:
        """Agents per observed cell.

        Args:
            x: Positions (..., N, d); leading axes are independent swarms.

        Returns:
            Counts (..., n_cells); agents outside O are not counted.
        """
        x = np.asarray(x)
        inside = np.all((x >= self.region.low) & (x <= self.region.high), axis=-1)
        idx = CellGrid(self.region, self.shape).cell_index(x)
        idx = np.where(inside, idx, self.n_cells)  # overflow bin for the outside
        lead = idx.shape[:-1]
        n_sw = int(np.prod(lead)) if lead else 1
        flat = idx.reshape(n_sw, -1)
        flat = flat + (np.arange(n_sw, dtype=np.intp) * (self.n_cells + 1))[:, None]
        c = np.bincount(flat.ravel(), minlength=n_sw * (self.n_cells + 1))
        return c.reshape(*lead, self.n_cells + 1)[..., : self.n_cells]


def observed_free_fraction(domain: object, cells: ObservedCells) -> NDArray[np.float64]:
    """Share of each observed cell that lies in the free space of ``domain`` (C order).

    Exact for occupancy domains (overlap with the occupancy cells); for other domains
    with walls, the share of a lattice of 16 points per axis in each cell.
    """
    if getattr(domain, "is_box", True):
        return np.ones(cells.n_cells)
    free = getattr(domain, "free", None)
    if isinstance(free, np.ndarray) and free.ndim == cells.dim:
        from swarm_envs.core.free_grid import overlap_matrix

        out = free.astype(np.float64)
        box = cells.domain
        for a in range(cells.dim):  # axes, not cells
            occ = np.linspace(box.low[a], box.high[a], free.shape[a] + 1)
            w = overlap_matrix(cells.edges(a), occ)
            out = np.moveaxis(np.tensordot(w, out, axes=([1], [a])), 0, a)
        return np.clip(out.ravel(), 0.0, 1.0)
    k = 16
    offs = (np.arange(k) + 0.5) / k
    lattice = np.stack(np.meshgrid(*[offs] * cells.dim, indexing="ij"), -1)
    lattice = lattice.reshape(-1, cells.dim) * cells.widths
    corners = CellGrid(cells.region, cells.shape).centers() - 0.5 * cells.widths
    pts = corners[:, None, :] + lattice[None]
    inside = domain.contains(pts.reshape(-1, cells.dim))  # type: ignore[attr-defined]
    return inside.reshape(cells.n_cells, -1).mean(1)


def check_observed_free(domain: object, cells: ObservedCells) -> None:
    """Raise ``ValueError`` unless every observed cell lies in the free space.

    The observer counts agents in its cells; a cell that overlaps an obstacle or a
    wall would count a region the heat model of the free space does not average.
    """
    frac = observed_free_fraction(domain, cells)
    bad = np.flatnonzero(frac < 1.0 - 1e-9)
    if bad.size:
        i = int(bad[0])
        lo = CellGrid(cells.region, cells.shape).centers()[i] - 0.5 * cells.widths
        raise ValueError(
            f"observed cells must lie in the free space of {domain!r}, but "
            f"{bad.size} of {cells.n_cells} do not: e.g. cell {i} at "
            f"[{np.round(lo, 4).tolist()}, {np.round(lo + cells.widths, 4).tolist()}] "
            f"is {100 * frac[i]:.1f} % free; choose an observed region O "
            "(observed=...) away from walls and obstacles"
        )


@dataclass
class CountRecord:
    """What the observer saw: fractions of the swarm in each observed cell over time.

    Args:
        cells: The observed partition.
        times: Snapshot times (K,), ascending, with ``times[0] ≥ t1``.
        counts: Agent counts (..., K, n_cells); leading axes are independent trials.
        n_agents: Swarm size N.
        t1: Start of the dispersion phase (the time at which μ_F is estimated).
        diffusivity: d of the dispersion phase.

    Raises:
        ValueError: On empty data, mismatched shapes, negative counts, counts that
            exceed N, or times before T1.
    """

    cells: ObservedCells
    times: NDArray[np.float64]
    counts: NDArray[np.int64]
    n_agents: int
    t1: float
    diffusivity: float

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=np.float64)
        self.counts = np.asarray(self.counts)
        if self.times.ndim != 1 or self.times.size == 0:
            raise ValueError(
                f"times must be a non-empty 1-D array, got {self.times.shape}"
            )
        if np.any(np.diff(self.times) <= 0) or not np.isfinite(self.times).all():
            raise ValueError("times must be finite and strictly ascending")
        if self.times[0] < self.t1 - 1e-12 * max(1.0, abs(self.t1)):
            raise ValueError(f"times start at {self.times[0]}, before t1 = {self.t1}")
        shp = (self.times.size, self.cells.n_cells)
        if self.counts.ndim < 2 or self.counts.shape[-2:] != shp:
            raise ValueError(
                f"counts must have shape (..., {shp[0]}, {shp[1]}), got "
                f"{self.counts.shape}"
            )
        if self.counts.dtype.kind not in "iu":
            raise ValueError(f"counts must be integers, got dtype {self.counts.dtype}")
        if not (isinstance(self.n_agents, int | np.integer) and self.n_agents >= 1):
            raise ValueError(
                f"n_agents must be a positive integer, got {self.n_agents!r}"
            )
        if self.counts.size and (
            self.counts.min() < 0 or self.counts.sum(-1).max() > self.n_agents
        ):
            raise ValueError(
                "counts must be ≥ 0 and sum to at most n_agents per snapshot"
            )
        if not (np.isfinite(self.diffusivity) and self.diffusivity > 0):
            raise ValueError(f"diffusivity must be > 0, got {self.diffusivity!r}")

    @property
    def n_trials(self) -> int:
        """Number of independent trials (1 for a single record)."""
        return int(np.prod(self.counts.shape[:-2]))

    @property
    def taus(self) -> NDArray[np.float64]:
        """Snapshot times relative to T1."""
        return self.times - self.t1

    @property
    def fractions(self) -> NDArray[np.float64]:
        """y_ω(t): counts / N, shape (..., K, n_cells)."""
        return self.counts / float(self.n_agents)

    @property
    def densities(self) -> NDArray[np.float64]:
        """Observed densities y_ω(t) / |ω| (what u(t) averages to on each cell)."""
        return self.fractions / self.cells.cell_volume

    def coarsen(self, cell_width: float | ArrayLike) -> CountRecord:
        """The record a coarser observer would have seen: counts summed into wider cells.

        The new cells must be unions of the current ones (e.g. 1/10 from 1/100), so
        both observers saw the same agents: a paired comparison of resolutions.

        Raises:
            ValueError: If the new width is not a whole multiple of the current one.
        """
        new = ObservedCells(self.cells.domain, self.cells.region, cell_width)
        factors = np.asarray(self.cells.shape) / np.asarray(new.shape)
        f_int = np.rint(factors).astype(int)
        if np.any(np.abs(factors - f_int) > 1e-9) or np.any(f_int < 1):
            raise ValueError(
                f"cells of width {new.widths.tolist()} are not unions of the recorded "
                f"cells of width {self.cells.widths.tolist()}"
            )
        lead = self.counts.shape[:-1]
        c = self.counts.reshape(*lead, *self.cells.shape)
        shp: list[int] = list(lead)
        for n, fac in zip(new.shape, f_int):
            shp += [n, int(fac)]
        axes = tuple(len(lead) + 2 * a + 1 for a in range(self.cells.dim))
        c = c.reshape(shp).sum(axis=axes).reshape(*lead, new.n_cells)
        return CountRecord(new, self.times, c, self.n_agents, self.t1, self.diffusivity)

    def trial(self, i: int) -> CountRecord:
        """The i-th trial of a batched record (flat index over the leading axes)."""
        flat = self.counts.reshape(-1, *self.counts.shape[-2:])
        if not -flat.shape[0] <= i < flat.shape[0]:
            raise ValueError(f"trial {i} out of range for {flat.shape[0]} trials")
        return CountRecord(
            self.cells, self.times, flat[i], self.n_agents, self.t1, self.diffusivity
        )


# ============================================================ the two phases
def snapshot_times(t1: float, t2: float, n_snapshots: int) -> NDArray[np.float64]:
    """T1 = t_0 < … < t_K = T2, equally spaced (K + 1 times, K = ``n_snapshots``)."""
    if not (np.isfinite(t1) and t1 >= 0):
        raise ValueError(f"t1 must be ≥ 0 and finite, got {t1!r}")
    if not (np.isfinite(t2) and t2 > t1):
        raise ValueError(f"t2 must be finite and > t1 = {t1}, got {t2!r}")
    if not (isinstance(n_snapshots, int | np.integer) and n_snapshots >= 1):
        raise ValueError(f"n_snapshots must be a positive integer, got {n_snapshots!r}")
    k = np.arange(n_snapshots + 1)
    t = t1 + (t2 - t1) * k / n_snapshots
    t[-1] = t2
    return t


def phase1_gain(field: ScalarField) -> float:
    """Default gain c of the phase-1 law D = c / sqrt(F): c = sqrt(mean of F over Ω).

    Then D² = F̄ / F is dimensionless in F's scale (a field multiplied by a constant
    gives the same motion). For the paper's fields (∫F = 1 on (0, 1)) c = 1, and the
    finite-volume mean field has spectral gap 14.1 (sin) and 15.7 (quadratic). From
    the paper's Gaussian start (std 0.1) its relative L² distance to μ_F is 0.93 /
    1.31 at t = 0, 0.0057 / 0.25 at t = 0.1, 4e-5 / 0.051 at 0.2 and 7e-8 / 4.5e-4
    at the default T1 = 0.5 (sin / quadratic; 200 finite volumes, implicit steps of
    1e-4; the symmetric start does not excite the slowest mode of the symmetric sin
    field).
    """
    return float(np.sqrt(field.normalizer / field.domain.volume))


def sample_density(
    field: ScalarField,
    rng: np.random.Generator,
    shape: Sequence[int] | int,
    resolution: int | None = None,
    domain: object = None,
) -> NDArray[np.float64]:
    """I.i.d. samples of μ_F: a fine cell drawn by its mass, then a uniform point in it.

    Args:
        field: The field F.
        rng: Random generator.
        shape: Leading shape, e.g. (B, N).
        resolution: Cells per axis of the sampling grid (8192 in 1-D, 512 in 2-D,
            64 in 3-D by default); within a cell the density is taken as constant.
        domain: A domain with walls inside the field's box: μ_F on its free space
            (a cell by its free mass, then a uniform point of its free part, by
            rejection within the cell). None: the box.

    Returns:
        Positions of shape (*shape, d).
    """
    shape = (shape,) if isinstance(shape, int | np.integer) else tuple(shape)
    res = resolution or {1: 8192, 2: 512, 3: 64}[field.dim]
    walled = not getattr(domain, "is_box", True)
    if walled:
        from swarm_envs.core.metrics import free_cell_masses

        res = resolution or {1: 2048, 2: 256, 3: 32}[field.dim]
        grid = domain.grid(res)  # type: ignore[attr-defined]
        p = free_cell_masses(field, grid)
    else:
        grid = CellGrid(field.domain, res)
        p = field.cell_masses(grid)
    cdf = np.cumsum(p)
    cdf /= cdf[-1]
    n = int(np.prod(shape))
    cell = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), p.size - 1)
    multi = np.stack(np.unravel_index(cell, grid.shape), axis=-1)
    u = rng.random((n, field.dim))
    x = field.domain.low + (multi + u) * grid.spacing
    if walled:  # redraw points of partly blocked cells that fell outside the free part
        for _ in range(10_000):
            bad = np.flatnonzero(~domain.contains(x))  # type: ignore[attr-defined]
            if bad.size == 0:
                break
            x[bad] = (
                field.domain.low
                + (multi[bad] + rng.random((bad.size, field.dim))) * grid.spacing
            )
        else:
            raise RuntimeError("sampling μ_F on the free space did not finish")
    return x.reshape(*shape, field.dim)


class LawTable:
    """The phase-1 law D = c / sqrt(F) tabulated on a fine grid (nearest-cell lookup).

    The hot path of phase 1: a lookup is a few vectorised integer operations. Only
    F is evaluated (not its gradient), once, at the cell centres.

    Args:
        field: The field F.
        gain: c; :func:`phase1_gain` by default.
        resolution: Cells per axis (2^16 in 1-D, 1024 in 2-D, 128 in 3-D by
            default); the lookup error in D is at most |∇D| h / 2.
    """

    def __init__(
        self,
        field: ScalarField,
        gain: float | None = None,
        resolution: int | None = None,
    ) -> None:
        c = phase1_gain(field) if gain is None else float(gain)
        self.law = DiffusionLaw(c, dim=field.dim)
        self.gain = self.law.c
        self.grid = CellGrid(field.domain, resolution or _TABLE_RES[field.dim])
        self.values = self.law.evaluate(field.value(self.grid.centers()))[0]

    def __call__(self, x: NDArray) -> NDArray:
        """D at positions (..., d)."""
        return self.values[self.grid.cell_index(x)]


def converge(
    field: ScalarField,
    n_agents: int,
    t1: float,
    dt: float,
    rng: np.random.Generator,
    n_trials: int = 1,
    init: str = "gaussian",
    init_std: float = 0.1,
    gain: float | None = None,
    law: LawTable | None = None,
    domain: object = None,
) -> Swarm:
    """Phase 1: B swarms run the diffusion law D = c / sqrt(F) from t = 0 to T1.

    The phase is split into ceil(T1 / dt) equal Euler–Maruyama steps (so it ends
    exactly at T1). D is read from a fine lookup table of the law (2^16 cells in
    1-D, :class:`LawTable`).

    Args:
        field: The field F.
        n_agents: N per swarm.
        t1: Duration T1 ≥ 0.
        dt: Largest Euler–Maruyama step.
        rng: Random generator (the env's ``np_random``).
        n_trials: B, independent swarms simulated together.
        init: ``"gaussian"`` (the paper's: N(centre, std²) truncated to Ω),
            ``"uniform"``, or ``"stationary"`` (i.i.d. samples of μ_F: the T1 → ∞
            limit; phase 1 is then skipped).
        init_std: Standard deviation of the Gaussian start, as a fraction of the side.
        gain: c of the law; :func:`phase1_gain` by default.
        law: A prebuilt :class:`LawTable` (overrides ``gain``), to reuse across
            calls.
        domain: A domain with walls inside the field's box (agents start in and
            reflect at its free space); None: the box.

    Returns:
        The swarm at T1 (positions (B, N, d)).

    Raises:
        ValueError: On bad sizes, times or an unknown initial condition.
    """
    if not (isinstance(n_agents, int | np.integer) and n_agents >= 1):
        raise ValueError(f"n_agents must be a positive integer, got {n_agents!r}")
    if not (isinstance(n_trials, int | np.integer) and n_trials >= 1):
        raise ValueError(f"n_trials must be a positive integer, got {n_trials!r}")
    if not (np.isfinite(t1) and t1 >= 0):
        raise ValueError(f"t1 must be ≥ 0 and finite, got {t1!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 and finite, got {dt!r}")
    if init not in INIT_CONDITIONS:
        raise ValueError(f"init must be one of {INIT_CONDITIONS}, got {init!r}")
    box: Any = field.domain if domain is None else domain
    shape = (int(n_trials), int(n_agents))
    if init == "stationary":
        return Swarm(box, sample_density(field, rng, shape, domain=box))
    if init == "gaussian":
        x0 = box.sample_gaussian(rng, shape, std=init_std * box.lengths)
    else:
        x0 = box.sample_uniform(rng, shape)
    swarm = Swarm(box, x0)
    n_steps = math.ceil(t1 / dt - 1e-9)
    if n_steps == 0:
        return swarm
    if law is None:
        law = LawTable(field, gain)
    h = t1 / n_steps
    for _ in range(n_steps):  # time steps; each is vectorised over all agents
        swarm.step(rng, h, law(swarm.positions), check=False)
    return swarm


def disperse(
    swarm: Swarm,
    rng: np.random.Generator,
    taus: ArrayLike,
    diffusivity: float,
    cells: ObservedCells,
    max_step: float | None = None,
) -> NDArray[np.int64]:
    """Phase 2: constant diffusivity d, observing the cells at each τ (relative times).

    Each interval between snapshots is one exact step (reflected Brownian motion in
    a box is the fold of free Brownian motion). The swarm is advanced in place.
    On a domain with walls one long reflected step is exact only in the uniform
    law, not for reflected Brownian motion, so there each interval is cut into
    equal steps of at most ``max_step``.

    Args:
        swarm: The swarm at T1.
        rng: Random generator.
        taus: Snapshot times after T1, ascending, ≥ 0 (τ = 0 observes the swarm at T1).
        diffusivity: d > 0.
        cells: The observed partition.
        max_step: Longest step on a domain with walls (required there).

    Returns:
        Counts (B, K, n_cells).
    """
    ts = np.asarray(taus, dtype=np.float64)
    if ts.ndim != 1 or ts.size == 0 or ts[0] < 0 or np.any(np.diff(ts) <= 0):
        raise ValueError("taus must be a non-empty ascending 1-D array of times ≥ 0")
    if not (np.isfinite(diffusivity) and diffusivity > 0):
        raise ValueError(f"diffusivity must be > 0, got {diffusivity!r}")
    d_const = math.sqrt(diffusivity)
    walled = not getattr(swarm.domain, "is_box", True)
    if walled and not (max_step is not None and np.isfinite(max_step) and max_step > 0):
        raise ValueError(
            f"phase 2 on {swarm.domain!r} needs max_step > 0 (one long reflected "
            f"step is not reflected Brownian motion there), got {max_step!r}"
        )
    out = np.empty((swarm.n_swarms, ts.size, cells.n_cells), dtype=np.int64)
    t = 0.0
    for k, tau in enumerate(ts):  # snapshots, not agents
        if tau > t:
            n_sub = 1
            if walled:
                assert max_step is not None  # checked above
                n_sub = max(1, math.ceil((tau - t) / max_step - 1e-9))
            for _ in range(n_sub):  # time steps, each over all agents
                swarm.step(rng, (tau - t) / n_sub, d_const, check=False)
            t = tau
        out[:, k] = cells.counts(swarm.positions)
    return out


def simulate_counts(
    field: ScalarField,
    n_agents: int = 1000,
    observed: Box | ArrayLike = (0.7, 1.0),
    cell_width: float | ArrayLike = 0.01,
    t1: float = 0.5,
    t2: float = 1.5,
    diffusivity: float = 0.1,
    dt: float = 1e-4,
    n_snapshots: int = 100,
    n_trials: int | None = None,
    init: str = "gaussian",
    init_std: float = 0.1,
    gain: float | None = None,
    rng: np.random.Generator | int | None = None,
    return_swarm: bool = False,
    domain: object = None,
) -> CountRecord | tuple[CountRecord, NDArray]:
    """The whole count record (times × cells) of one or more estimation trials.

    This is the env's simulation without the env, for offline estimators: phase 1
    (:func:`converge`) then phase 2 (:func:`disperse`) observed at the K + 1 times
    of :func:`snapshot_times`.

    Args:
        field: The field F (a :class:`ScalarField`).
        n_agents: N.
        observed: O.
        cell_width: Width of the observed cells.
        t1: End of phase 1 (T1).
        t2: End of the experiment (T2).
        diffusivity: d of phase 2.
        dt: Euler–Maruyama step of phase 1.
        n_snapshots: K; the record has K + 1 rows (t_0 = T1 … t_K = T2).
        n_trials: B independent trials (then counts are (B, K + 1, n_cells));
            None for a single trial ((K + 1, n_cells)).
        init: Initial condition of phase 1, see :func:`converge`.
        init_std: Std of the Gaussian start (fraction of the side).
        gain: Gain c of the phase-1 law (:func:`phase1_gain` by default).
        rng: Generator or seed.
        return_swarm: Also return the positions at T1 ((B, N, d) or (N, d)), e.g.
            for an oracle histogram.
        domain: A domain with walls inside the field's box (the observed cells
            must lie in its free space; phase 2 then takes steps of at most
            ``dt``); None: the box.

    Returns:
        The :class:`CountRecord` (and the positions at T1 if asked).
    """
    if not isinstance(field, ScalarField):
        raise ValueError(f"field must be a ScalarField, got {type(field).__name__}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    cells = ObservedCells(field.domain, observed, cell_width)
    check_observed_free(domain, cells)
    times = snapshot_times(t1, t2, n_snapshots)
    b = 1 if n_trials is None else n_trials
    swarm = converge(
        field, n_agents, t1, dt, gen, b, init, init_std, gain, domain=domain
    )
    x1 = swarm.positions.copy() if return_swarm else None
    counts = disperse(swarm, gen, times - t1, diffusivity, cells, max_step=dt)
    if n_trials is None:
        counts = counts[0]
        x1 = None if x1 is None else x1[0]
    rec = CountRecord(
        cells, times, counts, int(n_agents), float(t1), float(diffusivity)
    )
    if return_swarm:
        assert x1 is not None  # copied above when return_swarm
        return rec, x1
    return rec


# ====================================================== exact data, errors
def expected_fractions(
    masses: ArrayLike,
    grid: CellGrid,
    cells: ObservedCells,
    taus: ArrayLike,
    diffusivity: float,
) -> NDArray[np.float64]:
    """Exact noise-free data: E y_ω(T1 + τ) for a density at T1 with given cell masses.

    The density at T1 is taken piecewise constant on ``grid`` (use a fine grid and
    ``field.cell_masses(grid)`` for μ_F); it is propagated by the exact Neumann heat
    semigroup (:func:`~swarm_envs.estimation.heat.heat_apply`).

    Returns:
        Fractions (K, n_cells).
    """
    m = np.asarray(masses, dtype=np.float64)
    if m.shape != (grid.n_cells,):
        raise ValueError(f"masses must have shape ({grid.n_cells},), got {m.shape}")
    avg = heat_apply(grid, cells.all_edges(), taus, diffusivity, m / grid.cell_volume)
    return avg * cells.cell_volume


def _check_estimate(estimate: ArrayLike, grid: CellGrid) -> NDArray[np.float64]:
    p = np.asarray(estimate, dtype=np.float64)
    if p.shape != (grid.n_cells,):
        raise ValueError(
            f"estimate must have one probability per reconstruction cell, shape "
            f"({grid.n_cells},), got {p.shape}"
        )
    if not np.isfinite(p).all():
        raise ValueError("estimate contains NaN or inf")
    return p


def estimation_error(
    estimate: ArrayLike,
    field: ScalarField | ArrayLike,
    grid: CellGrid,
    relative: bool = False,
) -> float:
    """L² distance on Ω between an estimated and the true μ_F, both as cell densities.

    ‖p̂/|c| − p/|c|‖_{L²(Ω)} = sqrt(Σ_j (p̂_j − p_j)² / |c|), with p_j = μ_F(c_j).
    On a grid over a domain with walls (a ``FreeCellGrid``) μ_F is that of the free
    space and |c| each cell's free volume: sqrt(Σ_j (p̂_j − p_j)² / V_j) over the cells
    with free volume.

    Args:
        estimate: Estimated cell probabilities (n_cells,).
        field: The field (its cell masses are the target) or the target masses.
        grid: The reconstruction grid.
        relative: Divide by ‖μ_F‖_{L²} (of the cell densities).

    Returns:
        The error.
    """
    p_hat = _check_estimate(estimate, grid)
    vol = getattr(grid, "free_volume", None)  # a grid over a domain with walls
    if isinstance(field, ScalarField):
        if vol is None:
            p = field.cell_masses(grid)
        else:
            from swarm_envs.core.metrics import free_cell_masses

            p = free_cell_masses(field, grid)
    else:
        p = _check_estimate(field, grid)
    if vol is None:
        err = float(np.sqrt(((p_hat - p) ** 2).sum() / grid.cell_volume))
        if relative:
            err /= float(np.sqrt((p**2).sum() / grid.cell_volume))
        return err
    # On the free space: densities p/V on the cells with free volume V.
    free = vol > 0
    if np.any(p_hat[~free] != 0):
        raise ValueError("the estimate puts mass on cells without free space")
    err = float(np.sqrt(((p_hat[free] - p[free]) ** 2 / vol[free]).sum()))
    if relative:
        err /= float(np.sqrt((p[free] ** 2 / vol[free]).sum()))
    return err
