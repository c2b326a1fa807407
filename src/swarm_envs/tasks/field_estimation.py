"""The field-estimation task: a two-phase swarm seen only through counts in O ⊂ Ω.

The simulation behind :class:`~swarm_envs.envs.field_estimation.FieldEstimationEnv`
(the paper's Problem 2): phase 1 runs the diffusion law D = c/√F for t ∈ [0, T1]
(at :meth:`FieldEstimationTask.reset`), phase 2 lets the swarm disperse with a
constant diffusivity d, one exact reflected-Brownian step per observation interval
(:meth:`FieldEstimationTask.advance`); the observer sees the fractions of agents in
the cells of O at each snapshot and is scored by :meth:`FieldEstimationTask.score`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.domain_presets import Domain, domain_for_field
from swarm_envs.core.fields import ScalarField, as_field, check_float32_range
from swarm_envs.core.metrics import free_cell_masses
from swarm_envs.core.swarm import Swarm
from swarm_envs.core.validate import ArgumentTypeError
from swarm_envs.estimation.data import (
    CountRecord,
    LawTable,
    ObservedCells,
    check_observed_free,
    converge,
    estimation_error,
    snapshot_times,
)
from swarm_envs.tasks.base import check_options, not_numeric, reset_needed
from swarm_envs.tasks.config import FieldEstimationConfig

__all__ = ["FieldEstimationTask", "check_estimate"]


def check_estimate(action: Any, n_cells: int) -> NDArray[np.float64]:
    """An observer's estimate: real numbers, one per reconstruction cell, finite.

    The estimation envs' action door (the faces' rules for actions: booleans,
    complex numbers, strings and objects are refused, not converted).

    Raises:
        ArgumentTypeError: On a non-numeric value or dtype.
        ValueError: On a wrong shape or NaN/inf.
    """
    try:
        a = np.asarray(action)
    except (ValueError, TypeError):  # ragged sequences
        a = np.asarray(action, dtype=object)
    if a.dtype.kind not in "fiu":
        raise ArgumentTypeError(
            "the estimate must be numeric (real integers or floats), got "
            + not_numeric(action, a.dtype)
        )
    if a.shape != (n_cells,):
        raise ValueError(
            f"the estimate must have one probability per reconstruction cell, "
            f"shape ({n_cells},), got {a.shape}"
        )
    a = a.astype(np.float64)
    if not np.isfinite(a).all():
        raise ValueError("the estimate contains NaN or inf")
    return a


# Default reconstruction cells per axis and observed cells per side of O.
_DEFAULT_GRID = {1: 50, 2: 16, 3: 8}
_DEFAULT_OBS_CELLS = {1: 30, 2: 6, 3: 3}
#: Most observed cells an env accepts (their counts are stored per snapshot).
MAX_OBSERVED_CELLS = 10**6


class FieldEstimationTask:
    """One field-estimation trial: phase-1 convergence, phase-2 snapshots, the score.

    Args:
        config: A :class:`~swarm_envs.tasks.FieldEstimationConfig`; keywords
            override it.
        **kw: Fields of :class:`~swarm_envs.tasks.FieldEstimationConfig`.

    Raises:
        ValueError: On a bad parameter, naming it (O outside Ω, cells that do not
            tile O, too many cells …).
    """

    name: ClassVar[str] = "field_estimation"
    reset_options: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        config: FieldEstimationConfig | Mapping[str, Any] | None = None,
        **kw: Any,
    ) -> None:
        cfg = FieldEstimationConfig.make(config, **kw)
        self.config = cfg
        field, observed, dim = cfg.field, cfg.observed, cfg.dim
        if dim is None and not isinstance(field, ScalarField):
            if observed is not None and not isinstance(observed, Box):
                dim = int(np.size(np.asarray(observed, dtype=object)[0]))
            elif isinstance(observed, Box):
                dim = observed.dim
            else:
                dim = 1
            if dim not in (1, 2, 3):
                raise ValueError(
                    f"observed {observed!r} gives dimension {dim}; it must be 1, 2 or 3"
                )
        self.field: ScalarField = as_field(field, dim=dim)
        f = self.field  # (the law and the histograms are float32, as on every task)
        check_float32_range(f.min, f.max, f.normalizer)
        self.box: Box = self.field.domain
        #: The free space: the field's box, or a domain with walls inside it.
        self.domain: Domain = domain_for_field(
            cfg.domain, self.field, cfg.domain_options
        )
        d = self.domain.dim
        self.dim = d
        if observed is None:
            observed = Box(self.box.low + 0.7 * self.box.lengths, self.box.high.copy())
        region = observed if isinstance(observed, Box) else Box(*observed)
        cell_width = cfg.cell_width
        if cell_width is None:
            cell_width = region.lengths / _DEFAULT_OBS_CELLS[d]
        if np.size(cell_width) not in (1, d):
            raise ValueError(
                f"cell_width must be one number or one per axis of the {d}-D domain, "
                f"got {cell_width!r}"
            )
        widths = np.broadcast_to(np.asarray(cell_width, dtype=np.float64), (d,))
        if not np.isfinite(widths).all() or widths.min() <= 0:
            raise ValueError(f"cell_width must be > 0 and finite, got {cell_width!r}")
        n_cells = float(np.prod(np.round(region.lengths / widths)))
        if n_cells > MAX_OBSERVED_CELLS:
            raise ValueError(
                f"cell_width {cell_width!r} makes {n_cells:.3g} observed cells in O "
                f"(at most {MAX_OBSERVED_CELLS:.0e}): use wider cells"
            )
        self.cells = ObservedCells(self.box, observed, cell_width)
        check_observed_free(self.domain, self.cells)
        self.n_agents = cfg.n_agents
        self.t1 = cfg.t1
        self.t2 = cfg.t2
        self.diffusivity = cfg.diffusivity
        self.dt = cfg.dt
        self.n_snapshots = cfg.n_snapshots
        self.times = snapshot_times(self.t1, self.t2, self.n_snapshots)
        self.init = cfg.init
        self.init_std = cfg.init_std
        self.law_gain = cfg.law_gain
        grid = _DEFAULT_GRID[d] if cfg.grid is None else cfg.grid
        if isinstance(grid, tuple) and len(grid) != d:
            raise ValueError(f"grid {grid} must have {d} entries or be one integer")
        if isinstance(self.domain, Box):
            self.grid: CellGrid = CellGrid(self.domain, grid)
            self.target = self.field.cell_masses(self.grid).copy()
        else:  # μ_F of the free space, on cells that know their free volume
            self.grid = self.domain.grid(grid)
            self.target = free_cell_masses(self.field, self.grid).copy()
        self.target.setflags(write=False)
        self._law: LawTable | None = None  # built at the first reset that needs it
        self.swarm: Swarm | None = None
        self.counts = np.zeros((self.times.size, self.cells.n_cells), dtype=np.int64)
        self.snapshot = 0
        self.done = True
        self.estimate: NDArray | None = None

    # ----------------------------------------------------------- accessors
    def _require_swarm(self) -> Swarm:
        if self.swarm is None:
            raise reset_needed()
        return self.swarm

    @property
    def positions(self) -> NDArray:
        """Positions (N, d) of the current swarm."""
        return self._require_swarm().positions[0]

    @property
    def time(self) -> float:
        """Current time (T1 after reset)."""
        return float(self.times[min(self.snapshot, self.times.size - 1)])

    @property
    def n_observed_cells(self) -> int:
        """n_obs."""
        return self.cells.n_cells

    def count_record(self) -> CountRecord:
        """The counts observed so far (snapshots t_0 … t_k) as a :class:`CountRecord`."""
        self._require_swarm()
        k = min(self.snapshot, self.times.size - 1) + 1
        return CountRecord(
            self.cells,
            self.times[:k],
            self.counts[:k].copy(),
            self.n_agents,
            self.t1,
            self.diffusivity,
        )

    def observe(self) -> NDArray[np.float32]:
        """The observer's view: fractions in the observed cells, then the time."""
        k = min(self.snapshot, self.times.size - 1)
        out = np.empty(self.cells.n_cells + 1, dtype=np.float32)
        out[:-1] = self.counts[k] / self.n_agents
        out[-1] = np.clip(self.times[k], self.t1, self.t2)
        return out

    # ------------------------------------------------------------- episode
    def reset(
        self, rng: np.random.Generator, options: Mapping[str, Any] | None = None
    ) -> None:
        """Run phase 1 and observe the swarm at T1."""
        check_options(options, self.reset_options)
        if self._law is None and self.init != "stationary" and self.t1 > 0:
            self._law = LawTable(self.field, self.law_gain)
        self.swarm = converge(
            self.field,
            self.n_agents,
            self.t1,
            self.dt,
            rng,
            1,
            self.init,
            self.init_std,
            self.law_gain,
            self._law,
            domain=None if isinstance(self.domain, Box) else self.domain,
        )
        self.counts[:] = 0
        self.counts[0] = self.cells.counts(self.swarm.positions)[0]
        self.snapshot = 0
        self.done = False
        self.estimate = None

    @property
    def last_snapshot(self) -> bool:
        """Whether every snapshot has been observed (the next step scores)."""
        return self.snapshot >= self.times.size - 1

    def advance(self, rng: np.random.Generator) -> None:
        """Phase 2: disperse to the next snapshot and count the agents in O."""
        swarm = self._require_swarm()
        h = float(self.times[self.snapshot + 1] - self.times[self.snapshot])
        if isinstance(self.domain, Box):
            swarm.step(rng, h, np.sqrt(self.diffusivity), check=False)
        else:  # one long reflected step is not reflected Brownian motion there
            n_sub = max(1, int(np.ceil(h / self.dt - 1e-9)))
            for _ in range(n_sub):  # time steps, each over all agents
                swarm.step(rng, h / n_sub, np.sqrt(self.diffusivity), check=False)
        self.snapshot += 1
        self.counts[self.snapshot] = self.cells.counts(swarm.positions)[0]

    def check_estimate(self, action: ArrayLike) -> NDArray[np.float64]:
        """The estimate as float64 (one probability per reconstruction cell).

        Raises:
            ValueError: On a wrong dtype (``ArgumentTypeError``), length or NaN/inf.
        """
        return check_estimate(action, self.grid.n_cells)

    def score(self, estimate: NDArray[np.float64]) -> tuple[float, float]:
        """Take the final estimate: (L² error, relative L² error); ends the trial."""
        p = np.clip(estimate, 0.0, 1.0)
        free = getattr(self.grid, "free", None)  # a grid over a domain with walls
        if free is not None:
            p = np.where(free, p, 0.0)  # cells without free space hold none
        total = p.sum()
        p = p / total if total > 0 else np.full(p.size, 1.0 / p.size)
        self.estimate = p
        self.done = True
        err = estimation_error(p, self.target, self.grid)
        rel = estimation_error(p, self.target, self.grid, relative=True)
        return err, rel
