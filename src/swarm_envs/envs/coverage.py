"""The coverage task: B swarms drive their distribution toward μ_F = F / ∫F.

:class:`CoverageTask` is the one simulator behind every coverage face. It holds B
independent swarms of N agents in a core :class:`~swarm_envs.core.Swarm`, the field,
the actuation bounds, the observation/action layout (DESIGN.md §4) and a
:class:`~swarm_envs.core.CoverageMetric`. Observations of all agents of all swarms are
computed as one (B, N, k) float32 array and actions come in as one (B, N, m) array;
the faces only pack and unpack:

* :class:`CoverageEnv` (``gymnasium.make``): B = 1, observation (N, k), action (N, m);
* :class:`CoverageVectorEnv` (``gymnasium.make_vec``): (B, N, k) and (B, N, m);
* ``coverage_v0.parallel_env`` (PettingZoo): B = 1, ``{agent: (k,)}``,
  ``{agent: (m,)}``; ``coverage_v0.env``: its AEC form;
* :class:`~swarm_envs.wrappers.AgentVecEnv` (SB3): B·N slots of (k,) and (m,), actions
  normalised to [−1, 1].

Default settings and how they were chosen (2-D, case-1 field; measured by
``python benchmarks/bench_envs.py --defaults``):

* ``d_max = 1``: the diffusion law D = c/√F with c = d_max·√min F has a mean-field
  spectral gap of 1.152·d_max² (``DiffusionLaw.from_bounds(field, d_max=1)
  .mean_field(field, 64).spectral_gap()``).
* ``dt = 0.002``: the RMS step per axis at the fastest point is √(2 dt)·d_max =
  0.063 of the box side. Particle runs (16 swarms × 3000 agents, 2000 steps) put the
  stationary TV on 8×8 cells at 1.055× the floor, + 0.0027 (the Euler–Maruyama wall
  bias; + 0.0006 at dt = 0.00125, + 0.0045 at dt = 0.00245).
* ``max_steps = 600`` (T = 1.2 time units, 1.4 e-foldings of the slowest mode): from
  the Gaussian start (TV 0.482, 10× the floor) the diffusion law reaches 1.2× the
  floor after 436 steps and ends the episode at 1.09× the floor (at dt = 0.00125 it
  would need 681 steps); the advection–diffusion law at v_max gets there in 107.
* ``metric = "tv"`` on 64 cells (64 in 1-D, 8×8 in 2-D, 4×4×4 in 3-D): at N = 3000
  the floor is 0.049, a tenth of the starting distance (16×16 cells: 0.097, a fifth).
* ``n_agents = 3000`` (the paper's swarm), ``v_max = 30`` (a drift step v_max·dt of
  0.06, like the diffusion step), ``h_max = 100`` and ``k = 10`` (a passive agent
  waits 50 steps on average; the reaction law gets c2/k = h_max/(k max F) = 26).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import CellGrid
from swarm_envs.core.fields import ScalarField, as_field
from swarm_envs.core.metrics import CELL_METRICS, METRICS, CoverageMetric
from swarm_envs.core.swarm import Swarm
from swarm_envs.policies.laws import (
    CONTROL_NAMES,
    OBSERVATION_NAMES,
    action_size,
    observation_size,
)

__all__ = [
    "INITS",
    "REWARDS",
    "CoverageEnv",
    "CoverageTask",
    "CoverageVectorEnv",
]

REWARDS = ("distance", "improvement", "difference")
INITS = ("gaussian", "uniform")
RENDER_MODES = ("human", "rgb_array")

DEFAULT_MAX_STEPS = 600

#: Default metric grid: about 64 cells in every dimension.
DEFAULT_METRIC_CELLS = {1: 64, 2: 8, 3: 4}
#: Cells per axis of the nearest-cell field table used for observations.
TABLE_RESOLUTION = {1: 1 << 16, 2: 1024, 3: 96}

#: Describes an agent in error messages: (swarm index, agent index) -> text.
Describe = Callable[[int, int], str]


@lru_cache(maxsize=32)
def _preset_field(name: str, dim: int) -> ScalarField:
    """A preset field, shared between envs (its lookup table is built only once)."""
    return as_field(name, dim=dim)


def _make_field(
    field: str | ScalarField | ArrayLike | Callable[[NDArray], NDArray],
    dim: int | None,
) -> tuple[ScalarField, str | None]:
    """The field and, for a preset, its name (so that the env pickles by name)."""
    if dim is not None and dim not in (1, 2, 3):
        raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")
    if isinstance(field, str):
        return _preset_field(field, 2 if dim is None else int(dim)), field
    if isinstance(field, ScalarField):
        if dim is not None and dim != field.dim:
            raise ValueError(
                f"dim={dim} disagrees with the field's dimension {field.dim}"
            )
        return field, None
    if callable(field):
        return as_field(field, dim=2 if dim is None else dim), None
    arr = np.asarray(field)
    if arr.dtype.kind not in "fiu":
        raise ValueError(
            "field must be a preset name, a ScalarField, a callable or a numeric "
            f"array of node values, got {type(field).__name__}"
        )
    if dim is not None and arr.ndim != dim:
        raise ValueError(
            f"dim={dim} disagrees with the field array's shape {arr.shape}"
        )
    return as_field(arr), None


def _power_of_two(v: float) -> bool:
    return v > 0 and math.frexp(v)[0] == 0.5


def _check_int(name: str, value: Any, low: int = 1) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or value < low
    ):
        raise ValueError(f"{name} must be an integer ≥ {low}, got {value!r}")
    return int(value)


def _check_float(name: str, value: Any, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(
            f"{name} must be {'≥' if allow_zero else '>'} 0, got {value!r}"
        )
    return v


def _check_layout(names: Any, known: Sequence[str], what: str) -> tuple[str, ...]:
    if isinstance(names, str):
        names = (names,)
    try:
        out = tuple(names)
    except TypeError:
        raise ValueError(f"{what} must be a sequence of names, got {names!r}") from None
    if not out:
        raise ValueError(f"{what} must name at least one of {list(known)}")
    for n in out:
        if n not in known:
            raise ValueError(f"unknown {what[:-1]} {n!r}; known: {list(known)}")
    if len(set(out)) != len(out):
        raise ValueError(f"{what} has duplicates: {list(out)}")
    return out


def _default_describe(n_swarms: int) -> Describe:
    if n_swarms == 1:
        return lambda b, i: f"agent {i}"
    return lambda b, i: f"agent {i} of swarm {b}"


class CoverageTask:
    """B coverage swarms stepped as one batch: the simulator behind every face.

    Args:
        n_swarms: B, the number of independent swarms.
        n_agents: N, agents per swarm.
        field: A preset name (see :func:`~swarm_envs.core.as_field`), a
            ``ScalarField``, an array of node values or a callable F(x).
        dim: Dimension for a preset or callable field (default 2); must agree
            with a given field.
        controls: Action layout, a subset/ordering of ``"diffusion"``,
            ``"drift"`` (d numbers), ``"switching"``.
        observations: Observation layout, a subset/ordering of ``"field"``,
            ``"gradient"`` (d numbers), ``"state"``, ``"time"``.
        d_max: Bound of the diffusion coefficient D ∈ [0, d_max].
        v_max: Bound of each drift component a ∈ [−v_max, v_max]^d.
        h_max: Bound of the active→passive switching rate H ∈ [0, h_max].
        k: Passive→active rate.
        dt: Time step.
        max_steps: Steps per episode (then every agent is truncated).
        metric: Distance to μ_F, one of :data:`~swarm_envs.core.METRICS`.
        metric_grid: Cells per axis of the metric grid (int or tuple); by default
            64 cells in all (64, 8×8 or 4×4×4).
        reward: ``"distance"`` (−distance after the step), ``"improvement"``
            (distance before − after) or ``"difference"`` (per agent
            −(c_j/P_j − 1), see :meth:`agent_rewards`).
        init: Initial positions, ``"gaussian"`` (the paper's Gaussian at the
            centre) or ``"uniform"``.
        init_std: Standard deviation of the Gaussian start, as a fraction of the
            box side.

    Raises:
        ValueError: On any bad parameter, naming it.
    """

    def __init__(
        self,
        n_swarms: int = 1,
        *,
        n_agents: int = 3000,
        field: str | ScalarField | ArrayLike = "case1",
        dim: int | None = None,
        controls: Sequence[str] = ("diffusion", "drift", "switching"),
        observations: Sequence[str] = ("field",),
        d_max: float = 1.0,
        v_max: float = 30.0,
        h_max: float = 100.0,
        k: float = 10.0,
        dt: float = 0.002,
        max_steps: int = 600,
        metric: str = "tv",
        metric_grid: int | Sequence[int] | None = None,
        reward: str = "distance",
        init: str = "gaussian",
        init_std: float = 0.1,
    ) -> None:
        self.n_swarms = _check_int("n_swarms", n_swarms)
        self.n_agents = _check_int("n_agents", n_agents)
        self.field, self._field_spec = _make_field(field, dim)
        self.domain = self.field.domain
        self.dim = self.field.dim
        self.controls = _check_layout(controls, CONTROL_NAMES, "controls")
        self.observations = _check_layout(
            observations, OBSERVATION_NAMES, "observations"
        )
        self.d_max = _check_float("d_max", d_max)
        self.v_max = _check_float("v_max", v_max)
        self.h_max = _check_float("h_max", h_max)
        self.k = _check_float("k", k, allow_zero=True)
        self.dt = _check_float("dt", dt)
        self.max_steps = _check_int("max_steps", max_steps)
        if metric not in METRICS:
            raise ValueError(f"unknown metric {metric!r}; known: {list(METRICS)}")
        self.metric = metric
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}; known: {list(REWARDS)}")
        self.reward = reward
        if init not in INITS:
            raise ValueError(f"unknown init {init!r}; known: {list(INITS)}")
        self.init = init
        self.init_std = _check_float("init_std", init_std)
        if metric_grid is None:
            metric_grid = DEFAULT_METRIC_CELLS[self.dim]
        try:
            grid = CellGrid(self.domain, metric_grid)
        except (TypeError, ValueError) as e:
            raise ValueError(f"bad metric_grid {metric_grid!r}: {e}") from None
        self.metric_grid = grid.shape
        self.obs_size = observation_size(self.observations, self.dim)
        self.action_size = action_size(self.controls, self.dim)
        self.record_history = False
        self._build_metric()
        self._build_layout()
        self._build_state()

    # ----------------------------------------------------------- construction
    def _build_metric(self) -> None:
        self.coverage_metric = CoverageMetric(self.field, self.metric_grid, self.metric)
        self.target = self.coverage_metric.target
        self.floor = float(self.coverage_metric.floor(self.n_agents))
        self._cell_metric = self.metric in CELL_METRICS or self.dim > 1
        self._inv_target = (1.0 / self.target).astype(np.float32)
        # Fast path of _locate: a cube at the origin whose table and metric grids
        # scale positions by powers of two (exact in floating point), metric cells
        # being unions of table cells: then one integer coordinate per axis gives
        # both cell indices, exactly as CellGrid.cell_index would.
        res = self.table.grid.shape
        length = float(self.domain.lengths[0])
        self._fast_locate = (
            len(set(res)) == 1
            and len(set(self.metric_grid)) == 1
            and bool(np.all(self.domain.lengths == length))
            and bool(np.all(self.domain.low == 0))
            and res[0] % self.metric_grid[0] == 0
            and _power_of_two(res[0] / length)
            and _power_of_two(self.metric_grid[0] / length)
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
        lows: list[float] = []
        highs: list[float] = []
        self._obs_cols: dict[str, slice] = {}
        for name in self.observations:
            j = len(lows)
            if name == "field":
                lows.append(f_lo)
                highs.append(f_hi)
            elif name == "gradient":
                lows += [-g] * d
                highs += [g] * d
            else:  # "state", "time"
                lows.append(0.0)
                highs.append(1.0)
            self._obs_cols[name] = slice(j, len(lows))
        self.obs_low = np.asarray(lows, dtype=np.float32)
        self.obs_high = np.asarray(highs, dtype=np.float32)
        lows, highs = [], []
        self._act_cols: dict[str, slice] = {}
        self.action_names: list[str] = []
        for name in self.controls:
            j = len(lows)
            if name == "diffusion":
                lows.append(0.0)
                highs.append(self.d_max)
                self.action_names.append("diffusion")
            elif name == "drift":
                lows += [-self.v_max] * d
                highs += [self.v_max] * d
                self.action_names += [f"drift[{a}]" for a in range(d)]
            else:
                lows.append(0.0)
                highs.append(self.h_max)
                self.action_names.append("switching")
            self._act_cols[name] = slice(j, len(lows))
        self.act_low = np.asarray(lows, dtype=np.float32)
        self.act_high = np.asarray(highs, dtype=np.float32)

    def _build_state(self) -> None:
        b, n, m = self.n_swarms, self.n_agents, self.action_size
        start = np.broadcast_to(self.domain.center, (b, n, self.dim))
        self.swarm = Swarm(self.domain, start, dtype=np.float32)
        self.steps = np.zeros(b, dtype=np.int64)
        self.distance = np.zeros(b)
        self._prev_distance = np.zeros(b)
        self._cells = np.zeros((b, n), dtype=np.intp)
        self._flat_cells = self._cells
        self._tidx = np.zeros((b, n), dtype=np.intp)
        self._fractions = np.zeros((b, self.target.size))
        self._act = np.zeros((m, b, n), dtype=np.float32)
        self._act_low = self.act_low[:, None, None]
        self._act_high = self.act_high[:, None, None]
        self._act_scale = (0.5 * (self.act_high - self.act_low))[:, None, None]
        self._act_offset = (0.5 * (self.act_high + self.act_low))[:, None, None]
        self._cell_offsets = (np.arange(b) * self.target.size)[:, None]
        self.history: list[list[float]] = [[] for _ in range(b)]

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if self._field_spec is not None:
            # Preset fields hold closures that do not pickle: rebuild them by name.
            state["field"] = None
            state["coverage_metric"] = None
            state["domain"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.field is None:
            self.field = _preset_field(self._field_spec, self.dim)
            self.domain = self.field.domain
            self.coverage_metric = CoverageMetric(
                self.field, self.metric_grid, self.metric
            )
            self.coverage_metric._floors[(self.n_agents, 0)] = self.floor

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

    @property
    def truncated(self) -> NDArray[np.bool_]:
        """Whether each swarm has reached ``max_steps`` (B,)."""
        return self.steps >= self.max_steps

    @property
    def time(self) -> NDArray[np.float64]:
        """Elapsed time of each swarm, steps · dt (B,)."""
        return self.steps * self.dt

    @property
    def clock(self) -> NDArray[np.float64]:
        """t/T of each swarm (B,), at most 1 (stepping past the end keeps it at 1)."""
        return np.minimum(self.steps / self.max_steps, 1.0)

    @property
    def agent_reward_mode(self) -> bool:
        """Whether rewards are per agent (``"difference"``) rather than shared."""
        return self.reward == "difference"

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        rng: np.random.Generator,
        swarms: NDArray[np.intp] | None = None,
        positions: ArrayLike | None = None,
    ) -> None:
        """Put swarms back at the start (all of them by default).

        Args:
            rng: The face's generator.
            swarms: Indices of the swarms to reset; all if None.
            positions: Initial positions instead of ``init``: (n, N, d) for the n
                swarms reset, or (N, d) for all of them alike.

        Raises:
            ValueError: If ``positions`` has the wrong shape, is not finite or lies
                outside the domain.
        """
        idx = np.arange(self.n_swarms) if swarms is None else np.asarray(swarms)
        n, d = self.n_agents, self.dim
        if positions is not None:
            x = np.asarray(positions, dtype=np.float64)
            if x.shape == (n, d):
                x = np.broadcast_to(x, (idx.size, n, d))
            if x.shape != (idx.size, n, d):
                raise ValueError(
                    f"positions must have shape ({n}, {d}) or ({idx.size}, {n}, {d}), "
                    f"got {x.shape}"
                )
            if not np.isfinite(x).all():
                raise ValueError("positions contain NaN or inf")
            if not self.domain.contains(x).all():
                raise ValueError(f"positions must lie in {self.domain}")
        elif self.init == "gaussian":
            std = self.init_std * self.domain.lengths
            x = self.domain.sample_gaussian(rng, (idx.size, n), std=std)
        else:
            x = self.domain.sample_uniform(rng, (idx.size, n))
        self.swarm.positions[idx] = x
        self.swarm.active[idx] = True
        self.steps[idx] = 0
        self._locate()
        self._measure()
        self._prev_distance[idx] = self.distance[idx]
        if self.record_history:
            for b in idx.tolist():
                self.history[b] = [float(self.distance[b])]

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
        b, n, m = self.n_swarms, self.n_agents, self.action_size
        arr = np.asarray(actions)
        expected = (b, n, m) if batched else (n, m)
        if arr.shape != expected:
            if m == 1 and arr.shape == expected[:-1]:
                arr = arr[..., None]
            else:
                raise ValueError(
                    f"actions must have shape {expected} (layout {list(self.controls)})"
                    f", got {arr.shape}"
                )
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"actions must be numeric, got dtype {arr.dtype}")
        if not batched:
            arr = arr[None]
        if not np.isfinite(arr).all():
            bad = ~np.isfinite(arr)
            sb, si, sc = np.unravel_index(int(np.argmax(bad)), arr.shape)
            who = (describe or _default_describe(b))(int(sb), int(si))
            raise ValueError(
                f"action of {who} contains {arr[sb, si, sc]} in "
                f"{self.action_names[sc]} (actions must be finite)"
            )
        # Axis-major buffer (m, B, N): each control is one contiguous (B, N) block,
        # which the core step reads several times faster than strided columns.
        out = self._act
        src = arr.transpose(2, 0, 1)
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
        cols = self._act_cols
        diffusion: Any = 0.0
        drift = switching = None
        if "diffusion" in cols:
            diffusion = actions[cols["diffusion"].start]
        if "drift" in cols:
            drift = actions[cols["drift"]].transpose(1, 2, 0)
        if "switching" in cols:
            switching = actions[cols["switching"].start]
        self._prev_distance[:] = self.distance
        self.swarm.step(rng, self.dt, diffusion, drift, switching, self.k, check=False)
        self.steps += 1
        self._locate()
        self._measure()
        if self.record_history:
            for b, dist in enumerate(self.distance.tolist()):
                self.history[b].append(dist)

    def _locate(self) -> None:
        """Table cell and metric cell of every agent (after any move)."""
        x = self.swarm.positions
        if not self._fast_locate:
            self._tidx = self.table.grid.cell_index(x)
            self._cells = self.coverage_metric.grid.cell_index(x)
            return
        # CellGrid.cell_index's arithmetic on the whole (B, N, d) array at once;
        # positions are inside the box, so only the upper wall needs clipping.
        res = self.table.grid.shape[0]
        t = np.multiply(x, np.float32(res / self.domain.lengths[0]))
        np.minimum(t, np.float32(res - 1), out=t)
        ij = t.astype(np.int32)
        c = ij // np.int32(res // self.metric_grid[0])
        if self.dim == 1:
            self._tidx, self._cells = ij[..., 0], c[..., 0]
            return
        m = np.int32(self.metric_grid[0])
        tidx, cells = ij[..., 0], c[..., 0]
        for a in range(1, self.dim):  # axes (≤ 3), not agents
            tidx = tidx * np.int32(res) + ij[..., a]
            cells = cells * m + c[..., a]
        self._tidx, self._cells = tidx, cells

    def _measure(self) -> None:
        """Cell fractions and distances of the current positions."""
        x = self.swarm.positions
        cells = self._cells
        nc = self.target.size
        # Cell index into the flattened (B, n_cells) fractions.
        flat = cells if self.n_swarms == 1 else cells + self._cell_offsets
        counts = np.bincount(flat.ravel(), minlength=self.n_swarms * nc).reshape(-1, nc)
        self._flat_cells = flat
        self._fractions = counts / float(self.n_agents)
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
        obs = np.empty((self.n_swarms, self.n_agents, self.obs_size), dtype=np.float32)
        cols = self._obs_cols
        for name, sl in cols.items():
            if name == "field":
                if self.obs_size == 1:
                    np.take(table.values32, tidx, out=obs.reshape(tidx.shape))
                else:
                    obs[..., sl.start] = table.values32[tidx]
            elif name == "gradient":
                obs[..., sl] = table.gradients[tidx]
            elif name == "state":
                obs[..., sl.start] = self.swarm.active
            else:
                obs[..., sl.start] = self.clock[:, None]
        return obs

    # ---------------------------------------------------------------- rewards
    def agent_rewards(self) -> NDArray[np.float32]:
        """The difference reward of every agent (B, N), float32.

        r_i = −(c_j / P_j − 1) with c_j the swarm's fraction in agent i's metric
        cell j and P_j = μ_F(cell j): −½ ∂χ²/∂c_j, the marginal effect of agent i
        on the χ² distance between the cell fractions and μ_F. Its mean over the
        agents is −χ².
        """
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
        return -(((self._fractions - p) ** 2) / p).sum(-1)

    # ------------------------------------------------------------------ misc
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
        """Draw one swarm with a :class:`~swarm_envs.render.SwarmRenderer`."""
        return renderer.draw(
            self.swarm.positions[swarm],
            self.swarm.active[swarm],
            distances=self.history[swarm],
            floor=self.floor,
            caption=self.caption(swarm),
            max_steps=self.max_steps,
        )

    def make_renderer(self, render_mode: str, fps: float) -> Any:
        """A renderer for this task's field (imports matplotlib lazily)."""
        from swarm_envs.render import SwarmRenderer

        self.record_history = True
        if not any(self.history):
            self.history = [[float(d)] for d in self.distance]
        return SwarmRenderer(
            self.field,
            render_mode,
            title=f"coverage: {self.field.name}, N = {self.n_agents}",
            fps=fps,
        )

    def describe(self) -> str:
        """Short summary for reprs."""
        return (
            f"field={self.field.name!r}, dim={self.dim}, n_agents={self.n_agents}, "
            f"controls={list(self.controls)}, observations={list(self.observations)}"
        )


def _check_render_mode(render_mode: str | None) -> str | None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"render_mode must be one of {list(RENDER_MODES)} or None, got {render_mode!r}"
        )
    return render_mode


class _TaskFace:
    """Attributes every coverage face forwards to its task (for laws and users)."""

    task: CoverageTask

    @property
    def n_agents(self) -> int:
        """N, agents per swarm."""
        return self.task.n_agents

    @property
    def field(self) -> ScalarField:
        """The target field F."""
        return self.task.field

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return self.task.dim

    @property
    def controls(self) -> tuple[str, ...]:
        """Action layout."""
        return self.task.controls

    @property
    def observations(self) -> tuple[str, ...]:
        """Observation layout."""
        return self.task.observations

    @property
    def d_max(self) -> float:
        """Bound of D."""
        return self.task.d_max

    @property
    def v_max(self) -> float:
        """Bound of each drift component."""
        return self.task.v_max

    @property
    def h_max(self) -> float:
        """Bound of the switching rate H."""
        return self.task.h_max

    @property
    def k(self) -> float:
        """Passive→active rate."""
        return self.task.k

    @property
    def dt(self) -> float:
        """Time step."""
        return self.task.dt

    @property
    def max_steps(self) -> int:
        """Steps per episode."""
        return self.task.max_steps

    @property
    def floor(self) -> float:
        """Sampling floor of the metric at N agents."""
        return self.task.floor

    _batched: ClassVar[bool] = False

    @property
    def distance(self) -> NDArray[np.float64] | float:
        """Current distance to μ_F: a float, or one per swarm (B,) on batched faces."""
        if self._batched:
            return self.task.distance.copy()
        return float(self.task.distance[0])


class CoverageEnv(_TaskFace, gym.Env):
    r"""The whole swarm as one Gymnasium env: N agents spread out to match μ_F.

    | | |
    |---|---|
    | Action Space | `Box(low, high, (N, m), float32)` |
    | Observation Space | `Box(low, high, (N, k), float32)` |
    | Import | `gymnasium.make("swarm_envs/Coverage-v0")` |
    | Vector form | `gymnasium.make_vec("swarm_envs/Coverage-v0", num_envs=B)` |

    ## Description
    N point robots in the box Ω = (0, 1)^d sense the local value of a positive
    field F and choose how to move; the team goal is that their distribution
    approach μ_F = F / ∫F (Elamvazhuthi, Adams & Berman, CDC 2016). The paper's
    analytic laws (`swarm_envs.policies`) solve it from local measurements alone;
    `DiffusionLaw.for_env(env)` builds the law for this env's bounds.

    ## Dynamics
    Each agent i with state Y_i ∈ {0 passive, 1 active} follows, per step of `dt`
    (Euler–Maruyama with exact specular reflection at the walls),

        X ← reflect(X + Y (a dt + √(2 dt) D Z)),  Z ~ N(0, I)
        P(active → passive) = 1 − exp(−H dt),  P(passive → active) = 1 − exp(−k dt)

    with D, a, H the agent's action. D² is the diffusivity (units: box side² per
    time unit); passive agents stand still. The mean field is
    ∂t y1 = Δ(D² y1) − ∇·(a y1) − H y1 + k y2, ∂t y2 = H y1 − k y2.

    ## Action Space
    Row i is agent i's action, its components in the order of `controls`:

    | Control | Num | Min | Max |
    |---|---|---|---|
    | `"diffusion"` D | 1 | 0 | `d_max` |
    | `"drift"` a | d | −`v_max` | `v_max` |
    | `"switching"` H | 1 | 0 | `h_max` |

    Finite out-of-range actions are clipped to these bounds; NaN/inf or a wrong
    shape raise `ValueError` naming the agent and the control.

    ## Observation Space
    Row i is agent i's local observation, features in the order of
    `observations`:

    | Feature | Num | Min | Max |
    |---|---|---|---|
    | `"field"` F(x_i) | 1 | min F | max F |
    | `"gradient"` ∇F(x_i) | d | −max‖∇F‖∞ | max‖∇F‖∞ |
    | `"state"` Y_i (1 active) | 1 | 0 | 1 |
    | `"time"` t / T | 1 | 0 | 1 |

    F and ∇F are read from a nearest-cell table of the field (1024² cells in
    2-D, 2¹⁶ in 1-D, 96³ in 3-D); the bounds contain every tabulated value, so
    observations always lie in the space.

    ## Rewards
    `reward="distance"` (default): −distance(empirical distribution of all
    agents, μ_F) after the step, with the `metric` on `metric_grid` cells;
    `"improvement"`: the decrease of the distance during the step;
    `"difference"`: the mean of the per-agent difference rewards
    r_i = −(c_j/P_j − 1) (c_j the swarm's fraction in agent i's cell, P_j =
    μ_F(cell)), which is −χ²; the per-agent values are in `info["agent_rewards"]`.

    ## Starting State
    `init="gaussian"`: positions from N(centre, (`init_std`·side)²) truncated to
    the box (the paper's start); `"uniform"`: uniform in the box. All agents are
    active. `reset(options={"positions": X})` starts from given positions (N, d).

    ## Episode End
    Never terminated. Truncated after `max_steps` steps (T = `max_steps`·`dt`).
    `info` holds `distance`, `floor` (the expected distance of N i.i.d. samples
    of μ_F: the best a swarm of N agents can do), `step` and `time`.

    The env's `positions` (N, d) and `active` (N,) are copies of the swarm's
    state (float32, bool). Gymnasium 1.x wrappers do not forward attributes: use
    `env.unwrapped.positions` or `env.get_wrapper_attr("positions")`;
    `DiffusionLaw.for_env(env)` unwraps by itself.

    ## Arguments
    ```python
    gymnasium.make(
        "swarm_envs/Coverage-v0",
        n_agents=3000, field="case1", dim=None,
        controls=("diffusion", "drift", "switching"), observations=("field",),
        d_max=1.0, v_max=30.0, h_max=100.0, k=10.0, dt=0.002, max_steps=600,
        metric="tv", metric_grid=None, reward="distance",
        init="gaussian", init_std=0.1, render_mode=None,
    )
    ```
    See :class:`CoverageTask` for each argument. `render_mode` is
    `"rgb_array"` (H×W×3 frames: agents over the field, active white, passive
    red, and the distance so far) or `"human"`.

    ## Version History
    * v0: Initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": list(RENDER_MODES),
        "render_fps": 30,
    }

    def __init__(
        self,
        *,
        n_agents: int = 3000,
        field: str | ScalarField | ArrayLike = "case1",
        dim: int | None = None,
        controls: Sequence[str] = ("diffusion", "drift", "switching"),
        observations: Sequence[str] = ("field",),
        d_max: float = 1.0,
        v_max: float = 30.0,
        h_max: float = 100.0,
        k: float = 10.0,
        dt: float = 0.002,
        max_steps: int = 600,
        metric: str = "tv",
        metric_grid: int | Sequence[int] | None = None,
        reward: str = "distance",
        init: str = "gaussian",
        init_std: float = 0.1,
        render_mode: str | None = None,
    ) -> None:
        self.render_mode = _check_render_mode(render_mode)
        self.task = CoverageTask(
            1,
            n_agents=n_agents,
            field=field,
            dim=dim,
            controls=controls,
            observations=observations,
            d_max=d_max,
            v_max=v_max,
            h_max=h_max,
            k=k,
            dt=dt,
            max_steps=max_steps,
            metric=metric,
            metric_grid=metric_grid,
            reward=reward,
            init=init,
            init_std=init_std,
        )
        t = self.task
        n = t.n_agents
        self.observation_space = spaces.Box(
            np.tile(t.obs_low, (n, 1)), np.tile(t.obs_high, (n, 1)), dtype=np.float32
        )
        self.action_space = spaces.Box(
            np.tile(t.act_low, (n, 1)), np.tile(t.act_high, (n, 1)), dtype=np.float32
        )
        self._renderer: Any = None
        # Frames show the distance so far: record it from the start when rendering.
        self.task.record_history = self.render_mode is not None

    @property
    def positions(self) -> NDArray[np.float32]:
        """Agent positions (N, d), a copy."""
        return self.task.swarm.positions[0].copy()

    @property
    def active(self) -> NDArray[np.bool_]:
        """Active flags (N,), a copy."""
        return self.task.swarm.active[0].copy()

    def _info(self) -> dict[str, Any]:
        t = self.task
        info: dict[str, Any] = {
            "distance": float(t.distance[0]),
            "floor": t.floor,
            "step": int(t.steps[0]),
            "time": float(t.time[0]),
        }
        if t.agent_reward_mode:
            info["agent_rewards"] = t.agent_rewards()[0]
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode; ``options={"positions": X}`` sets the start (N, d)."""
        super().reset(seed=seed)
        pos = None if options is None else options.get("positions")
        self.task.reset(self.np_random, positions=pos)
        if self.render_mode == "human":
            self.render()
        return self.task.observe()[0], self._info()

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One step of every agent; ``action`` has shape (N, m)."""
        t = self.task
        a = t.check_actions(action, batched=False)
        t.step(self.np_random, a)
        obs = t.observe()[0]
        reward = float(t.team_rewards()[0])
        if self.render_mode == "human":
            self.render()
        return obs, reward, False, bool(t.truncated[0]), self._info()

    def render(self) -> NDArray[np.uint8] | None:
        """An rgb frame (``"rgb_array"``), a window update (``"human"``) or None."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array'"
            )
            return None
        if self._renderer is None:
            self._renderer = self.task.make_renderer(
                self.render_mode, self.metadata["render_fps"]
            )
        return self.task.render_frame(self._renderer)

    def close(self) -> None:
        """Close the render window if any (safe to call twice)."""
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None

    def __repr__(self) -> str:
        return f"CoverageEnv({self.task.describe()})"


class CoverageVectorEnv(_TaskFace, VectorEnv):
    r"""B independent coverage swarms in one natively batched Gymnasium VectorEnv.

    | | |
    |---|---|
    | Action Space | `Box(low, high, (B, N, m), float32)` |
    | Observation Space | `Box(low, high, (B, N, k), float32)` |
    | Import | `gymnasium.make_vec("swarm_envs/Coverage-v0", num_envs=B)` |
    | Autoreset | `AutoresetMode.NEXT_STEP` |

    ## Description
    The dynamics, spaces (per swarm), rewards and starting state of
    :class:`CoverageEnv`, for B swarms stepped as one (B, N, d) batch by one core
    `Swarm`: one call to the noise generator, the reflection and the metric for
    all swarms, no loop over swarms or agents.

    ## Dynamics
    As :class:`CoverageEnv`.

    ## Action Space
    (B, N, m): swarm b, agent i, components in the order of `controls`, bounds
    as in :class:`CoverageEnv`; finite out-of-range actions are clipped.

    ## Observation Space
    (B, N, k): features in the order of `observations`, bounds as in
    :class:`CoverageEnv`.

    ## Rewards
    (B,) float64: each swarm's reward as in :class:`CoverageEnv`; with
    `reward="difference"`, `infos["agent_rewards"]` (B, N) holds the per-agent
    values.

    ## Starting State
    As :class:`CoverageEnv`; `reset(options={"positions": X})` takes (N, d) or
    (B, N, d). All swarms draw from one generator, seeded by `reset(seed=s)`;
    with `num_envs=1` the trajectory equals the single env's for the same seed.

    ## Episode End
    Never terminated; every swarm is truncated after `max_steps`. Next-step
    autoreset: the `step()` after a truncation resets those swarms, ignores
    their actions and returns reward 0. `infos` holds `distance` and `floor`
    arrays (B,) with the masks `_distance`, `_floor`.

    ## Arguments
    ```python
    gymnasium.make_vec("swarm_envs/Coverage-v0", num_envs=1, **kwargs)
    ```
    with the keyword arguments of :class:`CoverageEnv`.

    ## Version History
    * v0: Initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": list(RENDER_MODES),
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }
    _batched: ClassVar[bool] = True

    def __init__(
        self,
        num_envs: int = 1,
        *,
        n_agents: int = 3000,
        field: str | ScalarField | ArrayLike = "case1",
        dim: int | None = None,
        controls: Sequence[str] = ("diffusion", "drift", "switching"),
        observations: Sequence[str] = ("field",),
        d_max: float = 1.0,
        v_max: float = 30.0,
        h_max: float = 100.0,
        k: float = 10.0,
        dt: float = 0.002,
        max_steps: int = 600,
        metric: str = "tv",
        metric_grid: int | Sequence[int] | None = None,
        reward: str = "distance",
        init: str = "gaussian",
        init_std: float = 0.1,
        render_mode: str | None = None,
    ) -> None:
        self.render_mode = _check_render_mode(render_mode)
        self.task = CoverageTask(
            num_envs,
            n_agents=n_agents,
            field=field,
            dim=dim,
            controls=controls,
            observations=observations,
            d_max=d_max,
            v_max=v_max,
            h_max=h_max,
            k=k,
            dt=dt,
            max_steps=max_steps,
            metric=metric,
            metric_grid=metric_grid,
            reward=reward,
            init=init,
            init_std=init_std,
        )
        t = self.task
        n = t.n_agents
        self.num_envs = t.n_swarms
        self.single_observation_space = spaces.Box(
            np.tile(t.obs_low, (n, 1)), np.tile(t.obs_high, (n, 1)), dtype=np.float32
        )
        self.single_action_space = spaces.Box(
            np.tile(t.act_low, (n, 1)), np.tile(t.act_high, (n, 1)), dtype=np.float32
        )
        self.observation_space = batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._pending_reset = False
        self._renderer: Any = None
        # Frames show the distance so far: record it from the start when rendering.
        self.task.record_history = self.render_mode is not None

    @property
    def positions(self) -> NDArray[np.float32]:
        """Agent positions (B, N, d), a copy."""
        return self.task.positions

    @property
    def active(self) -> NDArray[np.bool_]:
        """Active flags (B, N), a copy."""
        return self.task.active

    def _infos(self) -> dict[str, Any]:
        t = self.task
        mask = np.ones(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {
            "distance": t.distance.copy(),
            "_distance": mask,
            "floor": np.full(self.num_envs, t.floor),
            "_floor": mask.copy(),
        }
        if t.agent_reward_mode:
            infos["agent_rewards"] = t.agent_rewards()
            infos["_agent_rewards"] = mask.copy()
        return infos

    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every swarm; one integer seed seeds the whole batch."""
        if seed is not None and not isinstance(seed, int | np.integer):
            raise ValueError(
                f"seed must be one integer for the whole batch (or None), got {seed!r}"
            )
        super().reset(seed=seed)
        pos = None if options is None else options.get("positions")
        self.task.reset(self.np_random, positions=pos)
        self._autoreset[:] = False
        self._pending_reset = False
        if self.render_mode == "human":
            self.render()
        return self.task.observe(), self._infos()

    def step(
        self, actions: ArrayLike
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        """Step every swarm; actions (B, N, m). Swarms truncated last step reset."""
        t = self.task
        b = self.num_envs
        if self._pending_reset and self._autoreset.all():
            t.reset(self.np_random)
            self._autoreset[:] = False
            rewards = np.zeros(b)
            done = np.zeros(b, dtype=bool)
        else:
            a = t.check_actions(actions)
            t.step(self.np_random, a)
            rewards = t.team_rewards().copy()
            if self._pending_reset:
                idx = np.flatnonzero(self._autoreset)
                t.reset(self.np_random, swarms=idx)
                rewards[idx] = 0.0
            done = t.truncated
            self._autoreset = done.copy()
        self._pending_reset = bool(done.any())
        if self.render_mode == "human":
            self.render()
        return t.observe(), rewards, np.zeros(b, dtype=bool), done, self._infos()

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """One rgb frame per swarm (``"rgb_array"``), or draws swarm 0 (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array'"
            )
            return None
        if self._renderer is None:
            self._renderer = self.task.make_renderer(
                self.render_mode, self.metadata["render_fps"]
            )
        if self.render_mode == "human":
            self.task.render_frame(self._renderer, 0)
            return None
        return tuple(
            self.task.render_frame(self._renderer, b) for b in range(self.num_envs)
        )

    def close_extras(self, **kwargs: Any) -> None:
        """Close the render window if any (``close()`` may be called twice)."""
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None

    def __repr__(self) -> str:
        return f"CoverageVectorEnv(num_envs={self.num_envs}, {self.task.describe()})"
