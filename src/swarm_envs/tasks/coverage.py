"""The coverage task: B swarms drive their distribution toward μ_F = F / ∫F.

:class:`CoverageTask` is the one simulator behind every coverage face (see
:mod:`swarm_envs.tasks.base` for the protocol). It holds B independent swarms of N
agents in a core :class:`~swarm_envs.core.Swarm`, the field, the actuation bounds,
the observation/action :class:`~swarm_envs.core.layout.Layout` and a
:class:`~swarm_envs.core.CoverageMetric`. Observations of all agents of all swarms
are one (B, N, k) float32 array and actions come in as one (B, N, m) array.

How the default settings were chosen (measured by
``python benchmarks/bench_envs.py --defaults``; see ``docs/science.md``):

* ``d_max = 1``: the diffusion law D = c/√F with c = d_max·√min F has a mean-field
  spectral gap of 1.152·d_max².
* ``dt = 0.002``: the RMS step per axis at the fastest point is √(2 dt)·d_max =
  0.063 of the box side; 16 swarms × 3000 agents put the stationary TV on 8×8 cells
  at 1.055× the floor (+ 0.0027, the Euler–Maruyama wall bias).
* ``max_steps = 600`` (T = 1.2): from the Gaussian start the diffusion law reaches
  1.2× the floor after 436 steps and ends the episode at 1.09× the floor.
* ``metric = "tv"`` on 64 cells (64 in 1-D, 8×8 in 2-D, 4×4×4 in 3-D): at N = 3000
  the floor is 0.049, a tenth of the starting distance.
* ``n_agents = 3000`` (the paper's swarm), ``v_max = 30``, ``h_max = 100``,
  ``k = 10``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.domain_presets import Domain, domain_for_field
from swarm_envs.core.dynamics import dynamics_class
from swarm_envs.core.engine import (
    ActionBounds,
    Engine,
    NonFiniteActions,
    grid_lookup,
)
from swarm_envs.core.engine.collisions import Collisions
from swarm_envs.core.layout import (
    CONTROL_NAMES,
    KINEMATIC_CONTROL_NAMES,
    KINEMATIC_OBSERVATION_NAMES,
    OBSERVATION_NAMES,
    Layout,
)
from swarm_envs.core.metrics import CELL_METRICS, CoverageMetric, free_cell_masses
from swarm_envs.core.parallel import PASS_MIN_CHUNKS, default_threads, run_chunks
from swarm_envs.core.sensing import SENSING_NAMES, Sensing, default_radius
from swarm_envs.core.swarm import DEFAULT_CHUNK, Swarm, stationary_dt
from swarm_envs.core.validate import check_int
from swarm_envs.tasks.base import Describe, Task, check_options
from swarm_envs.tasks.config import CoverageConfig
from swarm_envs.tasks.coverage_field import (
    build_field,
    check_float32_range,
    check_step_resolution,
    preset_field,
)
from swarm_envs.tasks.coverage_kinematics import (
    check_turn_step,
    control_bounds,
    feature_bounds,
)
from swarm_envs.tasks.coverage_lookup import CellLookup

__all__ = [
    "DEFAULT_METRIC_CELLS",
    "TABLE_RESOLUTION",
    "CoverageTask",
    "build_field",
]

#: Default metric grid: about 64 cells in every dimension.
DEFAULT_METRIC_CELLS = {1: 64, 2: 8, 3: 4}
#: Cells per axis of the nearest-cell field table used for observations.
TABLE_RESOLUTION = {1: 1 << 16, 2: 1024, 3: 96}
#: Episode length in time units when ``max_steps`` is None (1.4 e-foldings of the
#: diffusion law's slowest mode at d_max = 1 on the case-1 field).
EPISODE_TIME = 1.2


class _ClipJob:
    """Clipping (and the affine map of normalised actions) of a run of agents."""

    def __init__(self, src: NDArray, out: NDArray, normalized: bool, task: Any):
        self.src, self.out, self.normalized = src, out, normalized
        # (m, 1, 1) bounds of the task as (m, 1), for (m, agents) runs.
        self.low, self.high = task._act_low[:, :, 0], task._act_high[:, :, 0]
        self.scale, self.offset = task._act_scale[:, :, 0], task._act_offset[:, :, 0]

    def __call__(self, j: int) -> None:
        sl = slice(j * DEFAULT_CHUNK, (j + 1) * DEFAULT_CHUNK)
        src, out = self.src[:, sl], self.out[:, sl]
        if self.normalized:
            np.clip(src, np.float32(-1.0), np.float32(1.0), out=out)
            out *= self.scale
            out += self.offset
        else:
            np.clip(src, self.low, self.high, out=out)


class CoverageTask(Task):
    """B coverage swarms stepped as one batch: the simulator behind every face.

    Args:
        n_swarms: B, the number of independent swarms.
        config: A :class:`~swarm_envs.tasks.CoverageConfig`; keywords override it
            (``CoverageTask(4, n_agents=500)`` works too).
        version: The env id version whose defaults apply when ``config`` is None
            (``Coverage-v1``: the faithful dt rule and chunked streams).
        **kw: Fields of :class:`~swarm_envs.tasks.CoverageConfig`.

    Raises:
        ValueError: On any bad parameter, naming it.
        TypeError: On a misspelt keyword or a value of the wrong kind.
    """

    name: ClassVar[str] = "coverage"
    config_class: ClassVar[type] = CoverageConfig
    config: CoverageConfig
    reset_options: ClassVar[tuple[str, ...]] = ("positions",)
    #: Attributes every face forwards (``env.field``, ``env.d_max`` …).
    face_attributes: ClassVar[frozenset[str]] = frozenset(
        {
            "n_agents",
            "field",
            "domain",
            "dim",
            "controls",
            "observations",
            "d_max",
            "v_max",
            "h_max",
            "k",
            "dt",
            "max_steps",
            "metric",
            "metric_grid",
            "reward",
            "floor",
            "target",
            "obs_layout",
            "act_layout",
            "coverage_metric",
            "version",
            "sensing_radius",
            "k_neighbours",
            "agent_radius",
        }
    )

    def __init__(
        self,
        n_swarms: int = 1,
        *,
        config: CoverageConfig | Mapping[str, Any] | None = None,
        version: int = 0,
        **kw: Any,
    ) -> None:
        cfg = CoverageConfig.make(config, version, **kw)
        self.version = version
        self.n_swarms = check_int("n_swarms", n_swarms, 1, 10**6)
        self.n_agents = cfg.n_agents
        self.field, self._field_spec = build_field(cfg.field, cfg.dim)
        self.domain: Domain = domain_for_field(
            cfg.domain, self.field, cfg.domain_options
        )
        self.dim = self.field.dim
        self.controls = cfg.controls
        self.observations = cfg.observations
        self.d_max = cfg.d_max
        self.v_max = cfg.v_max
        self.h_max = cfg.h_max
        self.k = cfg.k
        self.metric = cfg.metric
        self.reward = cfg.reward
        self.init = cfg.init
        self.init_std = cfg.init_std
        metric_grid = cfg.metric_grid
        if metric_grid is None:
            metric_grid = DEFAULT_METRIC_CELLS[self.dim]
        if isinstance(metric_grid, tuple) and len(metric_grid) != self.dim:
            raise ValueError(
                f"metric_grid {metric_grid} must have {self.dim} entries (one per "
                "axis) or be one integer"
            )
        grid = (
            CellGrid(self.domain, metric_grid)
            if isinstance(self.domain, Box)  # (only a Box has is_box True)
            else self.domain.grid(metric_grid)
        )
        if grid.n_cells > 10**7:
            raise ValueError(f"metric_grid {grid.shape} has too many cells (≤ 1e7)")
        self.metric_grid = grid.shape
        self._grid = grid
        check_float32_range(self.field, "gradient" in self.observations)
        self.record_history = False
        self._build_metric()
        # dt and max_steps of None follow the faithful rule (docs/defaults.md): the
        # longest control period whose hold bias stays below the sampling floor.
        side = float(np.min(self.domain.lengths))
        self.dt = (
            cfg.dt
            if cfg.dt is not None
            else stationary_dt(self.floor, self.d_max, side)
        )
        self.max_steps = (
            cfg.max_steps
            if cfg.max_steps is not None
            else max(1, round(EPISODE_TIME / self.dt))
        )
        self.config = cfg
        check_step_resolution(self.domain, cfg, self.dt)
        check_turn_step(cfg, self.dt)
        self._build_sensing()
        self._build_layout()
        self._build_state()

    # ----------------------------------------------------------- construction
    def _build_metric(self) -> None:
        if self.domain.is_box:
            self.coverage_metric = CoverageMetric(
                self.field, self.metric_grid, self.metric
            )
            self.target = self.coverage_metric.target
            self._free_cells: NDArray[np.bool_] | None = None
            self._inv_target = (1.0 / self.target).astype(np.float32)
        else:
            # Cells count their free part; blocked cells have μ_F = 0 (no agent is
            # ever there), so the per-cell arrays stay on the whole grid.
            self.coverage_metric = CoverageMetric(self.field, self._grid, self.metric)
            self.target = free_cell_masses(self.field, self._grid)
            self._free_cells = self.target > 0
            inv = np.zeros_like(self.target)
            inv[self._free_cells] = 1.0 / self.target[self._free_cells]
            self._inv_target = inv.astype(np.float32)
        self.floor = float(self.coverage_metric.floor(self.n_agents))
        self._cell_metric = self.metric in CELL_METRICS or self.dim > 1

    def _build_sensing(self) -> None:
        """The sensing radius (exposed: the renderer draws its disks) and sensors."""
        cfg = self.config
        self.k_neighbours = cfg.k_neighbours
        self.agent_radius = cfg.agent_radius
        self.render_sensing = cfg.render_sensing
        side = float(np.min(self.domain.lengths))
        r = cfg.sensing_radius
        if r is None:
            vol = float(self.domain.volume)
            r = min(default_radius(vol, self.n_agents, self.dim), 0.5 * side)
        self.sensing_radius = float(r)
        names = tuple(n for n in self.observations if n in SENSING_NAMES)
        self._sensing_names = names
        self.sensing: Sensing | None = None
        if not names:
            if r >= side:
                raise ValueError(
                    f"sensing_radius {r:g} must be smaller than the domain (its "
                    f"shortest side is {side:g})"
                )
            return
        if self.n_agents < 2:
            raise ValueError(
                f"observations {list(names)} need n_agents ≥ 2 (agents sense the "
                f"others), got {self.n_agents}"
            )
        threads = cfg.threads if cfg.threads is not None else default_threads()
        self.sensing = Sensing(
            self.domain,
            r,
            self.n_agents,
            cfg.k_neighbours,
            self.field,
            threads,
            cfg.sensing_method,
        )

    def _build_layout(self) -> None:
        d = self.dim
        table = self.table
        # Observation bounds hold every value the table can return, so observations
        # lie in their Box by construction (float32 rounding is monotone).
        f_lo = min(self.field.min, float(table.values.min()))
        f_hi = max(self.field.max, float(table.values.max()))
        if f_hi <= f_lo:  # a constant field: keep low < high for the checkers
            f_hi = f_lo + max(1e-3 * abs(f_lo), 1e-6)
        g = float(np.abs(table.gradients).max())
        g = g if g > 0 else 1.0
        bounds: dict[str, Any] = {
            "field": (f_lo, f_hi),
            "gradient": (-g, g),
            "state": (0.0, 1.0),
            "time": (0.0, 1.0),
        }
        if self.sensing is not None:
            glog = float(np.max(np.abs(table.gradients) / table.values[:, None]))
            bounds.update(self.sensing.bounds(f_lo, glog))
        self.obs_layout = Layout(
            self.observations,
            d,
            OBSERVATION_NAMES + KINEMATIC_OBSERVATION_NAMES,
            {**bounds, **feature_bounds(self.config)},
            "observations",
            widths={"neighbours": self.k_neighbours * (d + 1)},
        )
        self.act_layout = Layout(
            self.controls,
            d,
            CONTROL_NAMES + KINEMATIC_CONTROL_NAMES,
            {
                "diffusion": (0.0, self.d_max),
                "drift": (-self.v_max, self.v_max),
                "switching": (0.0, self.h_max),
                **control_bounds(self.config),
            },
            "controls",
        )
        self.action_names = list(self.act_layout.labels)
        self._obs_cols = self.obs_layout.columns
        self._act_cols = self.act_layout.columns

    def _build_state(self) -> None:
        b, n, m = self.n_swarms, self.n_agents, self.action_size
        start = np.broadcast_to(self.domain.center, (b, n, self.dim))
        cfg = self.config
        self.engine: Engine | None = None
        self.swarm: Any
        if cfg.streams == "engine":  # (v2: the stepping engine and its streams)
            self.engine = self._build_engine()
            self.swarm = self.engine
        else:  # (v0/v1: numpy's generators, their trajectories bit for bit)
            self.swarm = Swarm(
                self.domain,
                start,
                dtype=np.float32,
                streams=cfg.streams,
                threads=cfg.threads,
            )
        self.steps = np.zeros(b, dtype=np.int64)
        self.distance = np.zeros(b)
        self._prev_distance = np.zeros(b)
        # (v0/v1's lookup; the engine has its own)
        self._lookup = (
            None
            if self.engine is not None
            else CellLookup(
                self.table.grid, self.coverage_metric.grid, self.domain.is_box, b, n
            )
        )
        # (the agents' table cells, flat metric cells and counts: _locate's)
        self._tidx = np.zeros((b, n), dtype=np.intp)
        self._flat_cells: NDArray = np.zeros((b, n), dtype=np.intp)
        self._counts = np.zeros(b * self.target.size, dtype=np.intp)
        self._fractions = np.zeros((b, self.target.size))
        self._act = np.zeros((m, b, n), dtype=np.float32)
        self._act_low = self.act_low[:, None, None]
        self._act_high = self.act_high[:, None, None]
        self._act_scale = (0.5 * (self.act_high - self.act_low))[:, None, None]
        self._act_offset = (0.5 * (self.act_high + self.act_low))[:, None, None]
        self.history: list[list[float]] = [[] for _ in range(b)]

    def _build_engine(self) -> Engine:
        """The engine of ``streams="engine"``: the config's dynamics model, its lookup."""
        cfg = self.config
        model = dynamics_class(cfg.dynamics).from_config(cfg)
        unknown = [c for c in self.controls if c not in model.controls]
        if unknown:
            raise ValueError(
                f"controls {unknown} are not controls of dynamics={cfg.dynamics!r} "
                f"(its controls: {list(model.controls)})"
            )
        engine = Engine(
            model, self.domain, self.n_swarms, self.n_agents, threads=cfg.threads
        )
        gather = self.table.values32 if "field" in self.observations else None
        engine.set_lookup(grid_lookup(self.table.grid, self._grid, gather))
        center = np.broadcast_to(self.domain.center, (self.n_agents, self.dim))
        engine.place(np.arange(self.n_swarms), center)
        if cfg.collisions != "none":  # (from the first reset's placement on)
            engine.collisions = Collisions(
                cfg.collisions, cfg.agent_radius, self.domain, self.n_agents
            )
        cols = self._act_cols
        self._engine_columns = {name: int(sl.start) for name, sl in cols.items()}
        self._engine_bounds = {
            normalized: ActionBounds.from_limits(
                self.act_low, self.act_high, normalized
            )
            for normalized in (False, True)
        }
        return engine

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if self._field_spec is not None:
            # Preset fields hold closures that do not pickle: rebuild them by name.
            state["field"] = None
            state["coverage_metric"] = None
            if self.domain.is_box:
                state["domain"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.field is None:
            self.field = preset_field(self._field_spec, self.dim)
            if self.domain is None:
                self.domain = self.field.domain
            grid = self.metric_grid if self.domain.is_box else self._grid
            self.coverage_metric = CoverageMetric(self.field, grid, self.metric)

    # ------------------------------------------------------------- accessors
    @property
    def table(self) -> Any:
        """The field's nearest-cell lookup table used for observations."""
        return self.field.table(TABLE_RESOLUTION[self.dim])

    @property
    def positions(self) -> NDArray[np.float32]:
        """Positions (B, N, d), a copy."""
        return self.swarm.positions.copy()

    @property
    def active(self) -> NDArray[np.bool_]:
        """Active flags (B, N), a copy."""
        return self.swarm.active.copy()

    def headings(self, swarm: int = 0) -> NDArray[np.float32] | None:
        """The agents' unit headings (N, d) float32 of one swarm, a copy; or None.

        None for dynamics models without a heading (diffusive, second order).
        """
        if self.engine is None or "heading" not in self.engine.state_columns:
            return None
        return np.array(self.engine.state("heading")[swarm], dtype=np.float32)

    def velocities(self, swarm: int = 0) -> NDArray[np.float32] | None:
        """The agents' velocities (N, d) float32 of one swarm (second order), or None."""
        if self.engine is None or "velocity" not in self.engine.state_columns:
            return None
        return np.array(self.engine.state("velocity")[swarm], dtype=np.float32)

    @property
    def fractions(self) -> NDArray[np.float64]:
        """Each swarm's fraction of agents per metric cell (B, cells), a copy."""
        return self._fractions.copy()

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        rng: np.random.Generator,
        swarms: ArrayLike | None = None,
        options: Mapping[str, Any] | None = None,
        *,
        positions: ArrayLike | None = None,
    ) -> None:
        """Put swarms back at the start (all of them by default).

        Args:
            rng: The face's generator.
            swarms: Indices of the swarms to reset; all if None.
            options: ``reset(options=...)`` of the faces: ``{"positions": X}``.
            positions: Initial positions instead of ``init``: (n, N, d) for the n
                swarms reset, or (N, d) for all of them alike; converted to the
                state's float32 before they are checked.

        Raises:
            ValueError: If ``positions`` has the wrong shape, or is not finite or
                lies outside the domain once in float32.
            TypeError: If ``options`` is not a dict or has an unknown key.
        """
        opts = check_options(options, self.reset_options)
        if positions is None:
            positions = opts.get("positions")
        idx = np.arange(self.n_swarms) if swarms is None else np.asarray(swarms)
        n, d = self.n_agents, self.dim
        if positions is not None:
            # In the state's dtype first: the checks then see the points the state
            # will hold (a float64 point just inside the free space may round onto
            # a wall).
            with np.errstate(over="ignore", invalid="ignore"):  # (checked below)
                x = np.asarray(positions, dtype=self.swarm.positions.dtype)
            if x.shape == (n, d):
                x = np.broadcast_to(x, (idx.size, n, d))
            if x.shape != (idx.size, n, d):
                raise ValueError(
                    f"positions must have shape ({n}, {d}) or ({idx.size}, {n}, {d}), "
                    f"got {x.shape}"
                )
            if not np.isfinite(x).all():
                raise ValueError(
                    f"positions contain NaN or inf in {x.dtype} (the state's dtype)"
                )
            if not self.domain.contains(x).all():
                raise ValueError(f"positions must lie in {self.domain}")
            coll = None if self.engine is None else self.engine.collisions
            if coll is not None and coll.overlaps(
                np.ascontiguousarray(x, dtype=np.float32).reshape(-1, d)
            ):
                raise ValueError(
                    f"positions overlap: agents of agent_radius {coll.agent_radius:g} "
                    "(collisions) must be ≥ 2·agent_radius apart"
                )
        else:
            x = self._sample_start(rng, (idx.size, n))
        if self.engine is not None:
            if swarms is None:  # (a new episode of every swarm: new streams)
                self.engine.seed(rng)
            # (the model's extra state, after the positions: none drawn for the
            # diffusive model, whose trajectories stay as they were)
            extra = self.engine.model.initial_state(rng, idx.size * n, d)
            self.engine.place(idx, x, state=extra)
        else:
            self.swarm.positions[idx] = x
            self.swarm.active[idx] = True
        self.steps[idx] = 0
        self._locate()
        self._measure()
        self._prev_distance[idx] = self.distance[idx]
        if self.record_history:
            for b in idx.tolist():
                self.history[b] = [float(self.distance[b])]

    def _sample_start(self, rng: np.random.Generator, shape: tuple) -> NDArray:
        """Start positions by ``init``; on the engine, free in float32 as well.

        A float64 sample a few ulp from a wall can round (to the engine's
        float32 state) into a blocked cell; those few agents are drawn again.
        """

        def draw(size: tuple) -> NDArray:
            if self.init == "gaussian":
                std = self.init_std * self.domain.lengths
                return self.domain.sample_gaussian(rng, size, std=std)
            return self.domain.sample_uniform(rng, size)

        x = draw(shape)
        if self.engine is not None and self.engine.collisions is not None:
            return self.engine.collisions.separate(rng, self._free32(x, draw), draw)
        if self.engine is None or self.domain.is_box:
            return x  # (v0/v1 as before; a box holds its float32 roundings)
        return self._free32(x, draw)

    def _free32(self, x: NDArray, draw: Any) -> NDArray:
        """Points whose float32 rounding falls in a blocked cell drawn again."""
        if self.domain.is_box:
            return x
        for _ in range(100):
            bad = ~np.asarray(self.domain.contains(x.astype(np.float32)))
            if not bad.any():
                break
            x[bad] = draw((int(bad.sum()),))
        return x

    # ------------------------------------------------------------------- step
    def check_actions(
        self,
        actions: ArrayLike,
        *,
        batched: bool = True,
        normalized: bool = False,
        describe: Describe | None = None,
    ) -> NDArray[np.float32]:
        """Validate actions and return them clipped to the physical bounds.

        Finite out-of-range actions are clipped to the action space; NaN or inf
        anywhere raises. The result is an internal buffer, valid until the next
        call.

        Args:
            actions: (B, N, m) if ``batched`` else (N, m) (then B must be 1); a
                trailing axis of 1 may be left out when m = 1.
            batched: Whether actions carry the swarm axis.
            normalized: Actions in [−1, 1] per component, mapped affinely to
                [low, high] (the RL adapters' convention).
            describe: Names an agent in error messages, (swarm, agent) -> text.

        Returns:
            Physical actions, float32, axis-major (m, B, N): an internal buffer
            for :meth:`step`; ``np.moveaxis(result, 0, -1)`` is the (B, N, m) view.

        Raises:
            ValueError: On a wrong shape, a non-numeric dtype or NaN/inf, naming
                the agent and the control.
        """
        out = self._act
        m, total = out.shape[0], out[0].size
        arr = self.check_actions_array(actions, batched=batched, describe=describe)
        # Axis-major buffer (m, B, N): each control is one contiguous (B, N) block,
        # which the core step reads several times faster than strided columns.
        src = arr.transpose(2, 0, 1)
        if total > DEFAULT_CHUNK and arr.flags.c_contiguous:
            # Runs of agents (in cache, on the step's threads; the same arithmetic).
            job = _ClipJob(
                src.reshape(m, total), out.reshape(m, total), normalized, self
            )
            run_chunks(
                job, -(-total // DEFAULT_CHUNK), self.swarm.threads, PASS_MIN_CHUNKS
            )
            return out
        if normalized:
            np.clip(src, np.float32(-1.0), np.float32(1.0), out=out)
            out *= self._act_scale
            out += self._act_offset
        else:
            np.clip(src, self._act_low, self._act_high, out=out)
        return out

    def step(self, rng: np.random.Generator, actions: NDArray[np.float32]) -> None:
        """Advance every swarm by one step of ``dt`` under physical actions.

        Args:
            rng: The face's generator.
            actions: Physical actions from :meth:`check_actions`, axis-major
                (m, B, N).
        """
        if self.engine is not None:
            m = actions.shape[0]
            rows = np.ascontiguousarray(actions.reshape(m, -1).T)
            self._engine_step(rows, normalized=False)
            return
        cols = self._act_cols
        diffusion: Any = 0.0
        drift = switching = None
        if "diffusion" in cols:
            diffusion = actions[cols["diffusion"].start]
        if "drift" in cols:
            drift = actions[cols["drift"]].transpose(1, 2, 0)
        if "switching" in cols:
            switching = actions[cols["switching"].start]
        self.swarm.step(rng, self.dt, diffusion, drift, switching, self.k, check=False)
        self._stepped()

    def _stepped(self) -> None:
        """The bookkeeping after a move: steps, lookup, distances, history."""
        self._prev_distance[:] = self.distance  # (after the step: it may refuse)
        self.steps += 1
        self._locate()
        self._measure()
        if self.record_history:
            for b, dist in enumerate(self.distance.tolist()):
                self.history[b].append(dist)

    def act(
        self,
        rng: np.random.Generator,
        actions: ArrayLike,
        *,
        batched: bool = True,
        normalized: bool = False,
        describe: Describe | None = None,
    ) -> None:
        """:meth:`check_actions` then :meth:`step`, the clip inside the engine's step.

        On the engine (v2), float32 C-ordered actions of the exact shape go to the
        engine as they are: it clips them and checks them for NaN/inf while it
        steps (a bad value: nothing moved, and the door's error naming the agent);
        anything else goes through the door's conversion first. The same result.
        """
        if self.engine is None:
            super().act(
                rng, actions, batched=batched, normalized=normalized, describe=describe
            )
            return
        b, n, m = self.n_swarms, self.n_rows, self.action_size
        if not (
            isinstance(actions, np.ndarray)
            and actions.dtype == np.float32
            and actions.flags.c_contiguous
            and actions.shape == ((b, n, m) if batched else (n, m))
        ):
            actions = self.check_actions_array(
                actions, batched=batched, describe=describe
            )
        rows = np.ascontiguousarray(actions, dtype=np.float32).reshape(b * n, m)
        try:
            self._engine_step(rows, normalized)
        except NonFiniteActions:  # (nothing moved) the door names the agent
            self.check_actions_array(actions, batched=batched, describe=describe)
            raise

    def _engine_step(self, rows: NDArray[np.float32], normalized: bool) -> None:
        assert self.engine is not None
        self.engine.step(
            rows, self._engine_columns, self._engine_bounds[normalized], self.dt
        )
        self._stepped()

    def _locate(self) -> None:
        """Table cell, metric cell and cell counts of every agent (after any move)."""
        if self.engine is not None:  # (the engine's lookup of the move)
            cells = self.engine.cells
            self._tidx = cells[0]
            self._flat_cells = cells[1]  # (the swarms' offsets included)
            self._counts = self.engine.counts.reshape(-1)
            return
        assert self._lookup is not None
        self._tidx, self._flat_cells, self._counts = self._lookup(self.swarm.positions)

    def _measure(self) -> None:
        """Cell fractions and distances of the current positions (after :meth:`_locate`)."""
        x = self.swarm.positions
        nc = self.target.size
        self._fractions = self._counts.reshape(-1, nc) / float(self.n_agents)
        if self._cell_metric:
            self.distance = np.asarray(
                self.coverage_metric.from_fractions(self._fractions), dtype=np.float64
            )
        else:
            self.distance = np.asarray(self.coverage_metric(x), dtype=np.float64)

    # ---------------------------------------------------------- observations
    def observe(self) -> NDArray[np.float32]:
        """Observations of every agent (B, N, k), float32, a new array."""
        table = self.table
        tidx = self._tidx
        if self.engine is not None and self.obs_size == 1 and "field" in self._obs_cols:
            gathered = self.engine.gathered  # (read by the engine's lookup)
            assert gathered is not None
            return gathered.reshape(self.n_swarms, self.n_agents, 1).copy()
        obs = np.empty((self.n_swarms, self.n_agents, self.obs_size), dtype=np.float32)
        cols = self._obs_cols
        gathered = self.engine.gathered if self.engine is not None else None
        for name, sl in cols.items():
            if name == "field":
                if gathered is not None:  # (the engine read them: no second gather)
                    obs[..., sl.start] = gathered
                elif self.obs_size == 1:  # (the indices are in range: no checks)
                    table.values32.take(tidx, out=obs.reshape(tidx.shape), mode="wrap")
                else:
                    obs[..., sl.start] = table.values32[tidx]
            elif name == "gradient":
                obs[..., sl] = table.gradients[tidx]
            elif name == "state":
                obs[..., sl.start] = self.swarm.active
            elif name in KINEMATIC_OBSERVATION_NAMES:
                assert self.engine is not None
                part = self.engine.state(name)
                lo, hi = self.obs_layout.low[sl], self.obs_layout.high[sl]
                np.clip(part, lo, hi, out=obs[..., sl])  # (velocity: its bound)
            elif name == "time":
                obs[..., sl.start] = self.clock[:, None]
        if self.sensing is not None:
            self._observe_sensing(obs, tidx, gathered)
        return obs

    def _observe_sensing(
        self, obs: NDArray[np.float32], tidx: NDArray, gathered: NDArray | None
    ) -> None:
        """The sensing features into ``obs``, clipped to their bounds."""
        assert self.sensing is not None
        table = self.table
        names = self._sensing_names
        # F at the agents as the field observation reads it (float32 table values,
        # those the engine gathered when it did)
        f32 = gathered if gathered is not None else table.values32[tidx]
        f = f32.astype(np.float64)
        glog = None
        if "density_gradient" in names:
            glog = table.gradients[tidx] / f[..., None]
        x = np.ascontiguousarray(self.swarm.positions, dtype=np.float32)
        feats = self.sensing.features(x, f, glog, names)
        lo, hi = self.obs_layout.low, self.obs_layout.high
        for name, v in feats.items():
            sl = self._obs_cols[name]
            if v.ndim == 2:
                np.clip(v, lo[sl.start], hi[sl.start], out=obs[..., sl.start])
            else:
                np.clip(v, lo[sl], hi[sl], out=obs[..., sl])

    # ---------------------------------------------------------------- rewards
    def agent_rewards(self) -> NDArray[np.float32]:
        """The difference reward of every agent (B, N), float32.

        r_i = −(c_j / P_j − 1) with c_j the swarm's fraction in agent i's metric
        cell j and P_j = μ_F(cell j): −½ ∂χ²/∂c_j, the marginal effect of agent i
        on the χ² distance between the cell fractions and μ_F. Its mean over the
        agents is −χ². With a shared ``reward`` every agent gets its swarm's
        :meth:`team_rewards` instead.
        """
        if self.reward != "difference":
            team = self.team_rewards().astype(np.float32)
            return np.repeat(team[:, None], self.n_agents, axis=1)
        per_cell = (1.0 - self._fractions * self._inv_target).astype(np.float32)
        return np.take(per_cell.ravel(), self._flat_cells)

    def team_rewards(self) -> NDArray[np.float64]:
        """The shared reward of each swarm (B,).

        ``"distance"``: −distance; ``"improvement"``: distance before the last step
        − distance after it (0 right after a reset); ``"difference"``: the mean of
        the agents' difference rewards, −χ² on the metric grid.
        """
        if self.reward == "distance":
            return -self.distance
        if self.reward == "improvement":
            return self._prev_distance - self.distance
        p = self.target
        if self._free_cells is not None:
            m = self._free_cells
            return -(((self._fractions[:, m] - p[m]) ** 2) / p[m]).sum(-1)
        return -(((self._fractions - p) ** 2) / p).sum(-1)

    # ------------------------------------------------------------------ misc
    def info(self, swarm: int = 0, agent_rewards: bool = True) -> dict[str, Any]:
        """The info of one swarm: distance, floor, step, time (and agent rewards)."""
        info: dict[str, Any] = {
            "distance": float(self.distance[swarm]),
            "floor": self.floor,
            "step": int(self.steps[swarm]),
            "time": float(self.steps[swarm]) * float(self.dt),  # (self.time[swarm])
        }
        if agent_rewards and self.agent_reward_mode:
            info["agent_rewards"] = self.agent_rewards()[swarm]
        return info

    def state(self, swarm: int = 0) -> NDArray[np.float32]:
        """Global state of one swarm: positions, active flags and t/T, flat."""
        return np.concatenate(
            [
                self.swarm.positions[swarm].ravel(),
                self.swarm.active[swarm].astype(np.float32),
                self.clock[swarm : swarm + 1].astype(np.float32),
            ]
        ).astype(np.float32, copy=False)

    def state_bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Low and high of :meth:`state`."""
        n = self.n_agents
        lo = np.concatenate([np.tile(self.domain.low, n), np.zeros(n + 1)])
        hi = np.concatenate([np.tile(self.domain.high, n), np.ones(n + 1)])
        return lo.astype(np.float32), hi.astype(np.float32)

    def caption(self, swarm: int = 0) -> str:
        """A one-line status for rendered frames."""
        passive = int(self.n_agents - self.swarm.active[swarm].sum())
        return (
            f"step {int(self.steps[swarm])}/{self.max_steps}  "
            f"{self.metric} {self.distance[swarm]:.3f} (floor {self.floor:.3f})  "
            f"passive {passive}"
        )

    def render_frame(self, renderer: Any, swarm: int = 0) -> NDArray[np.uint8] | None:
        """Draw one swarm with the renderer of :meth:`make_renderer`."""
        return renderer.draw_task(self, swarm)

    #: The renderers :meth:`make_renderer` can build (docs/rendering.md).
    render_backends: ClassVar[tuple[str, ...]] = ("raster", "matplotlib")

    def make_renderer(
        self, render_mode: str, fps: float, backend: str | None = None
    ) -> Any:
        """A renderer: numpy raster frames for ``rgb_array``, matplotlib for ``human``.

        ``backend="matplotlib"`` gives matplotlib ``rgb_array`` frames (imported
        lazily); see :func:`swarm_envs.render.coverage_renderer`.
        """
        from swarm_envs.render import coverage_renderer

        self.record_history = True
        if not any(self.history):
            self.history = [[float(d)] for d in self.distance]
        return coverage_renderer(self, render_mode, fps, backend)

    def describe(self) -> str:  # noqa: D102 - documented on the base class
        return (
            f"field={self.field.name!r}, dim={self.dim}, n_agents={self.n_agents}, "
            f"controls={list(self.controls)}, observations={list(self.observations)}"
        )
