"""The observer's env: estimate μ_F over Ω from counts of agents in a small sub-box.

One episode is one field-estimation trial of the paper (its Problem 2 and Section
IV-B; DESIGN.md §2). Registered as ``swarm_envs/FieldEstimation-v0``. The reference
estimators are ``swarm_envs.estimation.observer_policy(env, method=...)``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.fields import ScalarField, as_field
from swarm_envs.core.swarm import Swarm
from swarm_envs.estimation.data import (
    INIT_CONDITIONS,
    CountRecord,
    LawTable,
    ObservedCells,
    converge,
    estimation_error,
    snapshot_times,
)

__all__ = ["FieldEstimationEnv"]

RENDER_MODES = ("rgb_array", "human")
# Default reconstruction cells per axis and observed cells per side of O.
_DEFAULT_GRID = {1: 50, 2: 16, 3: 8}
_DEFAULT_OBS_CELLS = {1: 30, 2: 6, 3: 3}


def _number(name: str, value: Any, low: float = 0.0, strict: bool = True) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    ok = v > low if strict else v >= low
    if not (np.isfinite(v) and ok):
        raise ValueError(
            f"{name} must be {'>' if strict else '≥'} {low} and finite, got {value!r}"
        )
    return v


def _count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


class FieldEstimationEnv(gym.Env):
    r"""Estimate μ_F over all of Ω from the counts of a dispersing swarm in O ⊂ Ω.

    | | |
    |---|---|
    | Action Space | `Box(0, 1, (n_cells,), float32)`: cell probabilities |
    | Observation Space | `Box(low, high, (n_obs + 1,), float32)`: fractions, time |
    | Import | `gymnasium.make("swarm_envs/FieldEstimation-v0")` |
    | Reference policies | `swarm_envs.estimation.observer_policy(env, method)` |

    ## Description
    The observer of Elamvazhuthi, Adams & Berman (CDC 2016), Problem 2: N agents
    first converge towards μ_F = F / ∫F under the diffusion law D = c / √F (they
    sense only F), then disperse with a known constant diffusivity. The observer
    never sees F nor the agents outside a small sub-box O; it sees the fractions
    y_ω(t) of the swarm in the cells ω of a partition of O over time, and must
    reconstruct μ_F on a grid over all of Ω. It can, because the Neumann heat
    equation is approximately observable from O.

    ## Dynamics
    Phase 1 (at `reset`), t ∈ [0, T1]: Itô dX = √2 D(X) dW with D = c / √F and
    specular reflection, by Euler–Maruyama in ⌈T1/`dt`⌉ equal steps (the core's
    `Swarm.step`); the density obeys ∂t u = Δ(D² u) and converges to μ_F at the rate
    of the mean field's spectral gap (14.1 c² for `"sin"`, 15.7 c² for `"quadratic"`
    on (0, 1)). c = `law_gain`, by default √(mean F), i.e. 1 for the paper's fields.
    Phase 2 (the steps), t ∈ (T1, T2]: D = √`diffusivity`, so ∂t u = d Δu with
    Neumann walls; each observation interval (T2 − T1)/`n_snapshots` is one exact
    step (reflected Brownian motion in a box is folded free Brownian motion).
    Time is in the units of d: side² / time.

    The mean field is within a relative L² of 7e-8 (`"sin"`) and 5e-4
    (`"quadratic"`) of μ_F by the default T1 = 0.5. Euler–Maruyama with reflection
    is only weakly order ½ where D varies sharply at a wall, though: for `"sin"`
    (max F / min F = 101) the swarm's histogram at T1 is off μ_F by a relative L²
    of ≈ 0.053 at `dt = 5e-4`, 0.037 at 2e-4 and 0.024 at 1e-4 (2·10⁵ agents, 50
    cells, sampling floor removed). `init="stationary"` skips phase 1 (i.i.d.
    samples of μ_F, the T1 → ∞ limit) where that bias is unwanted.

    ## Observation Space
    | Num | Observation | Min | Max |
    |---|---|---|---|
    | 0 … n_obs − 1 | y_ω(t): fraction of the N agents in observed cell ω | 0 | 1 |
    | n_obs | t, the time (T1 at reset, T2 at the last two steps) | T1 | T2 |

    Cells are numbered in C order (last axis fastest); n_obs = Π side(O)/`cell_width`.

    ## Action Space
    The estimate of μ_F: one probability per cell of the reconstruction grid `grid`
    over Ω (C order). Only the action of the final step is used; it is clipped to
    [0, 1] and normalised to sum 1 (an all-zero estimate counts as uniform). A
    wrong length or NaN/inf raises `ValueError`.

    ## Rewards
    0 until the final step, then −‖p̂/|c| − μ_F(c)/|c|‖_{L²(Ω)}: the L² distance
    between the estimated and the true density, both piecewise constant on the grid.
    `info` of the final step holds `l2_error` and `relative_l2_error` (divided by
    ‖μ_F‖_{L²}).

    ## Starting State
    `init="gaussian"`: N(centre, (`init_std`·side)²) truncated to Ω (the paper's);
    `"uniform"`; `"stationary"`: i.i.d. samples of μ_F (no phase 1). The first
    observation is y(T1).

    ## Episode End
    `n_snapshots` + 1 steps: steps 1 … K advance the swarm to t_k = T1 + k (T2 −
    T1)/K and reveal y(t_k); step K + 1 takes the estimate and terminates (its
    observation repeats the last one). Never truncated. Stepping a finished episode
    raises `RuntimeError`.

    ## Arguments
    ```python
    gymnasium.make(
        "swarm_envs/FieldEstimation-v0",
        field="sin", n_agents=1000, observed=None, cell_width=None,
        t1=0.5, t2=1.5, diffusivity=0.1, dt=1e-4, grid=None, dim=None,
        n_snapshots=100, init="gaussian", init_std=0.1, law_gain=None,
        render_mode=None,
    )
    ```
    * `field`: preset name (`"sin"`, `"quadratic"`, … as `swarm_envs.core.as_field`),
      a `ScalarField` (its box is Ω), a node array or a callable.
    * `observed`: O, an interval `(low, high)` or a box `((x0, y0), (x1, y1))`
      (default: the last 30 % of each side, the paper's (0.7, 1)).
    * `cell_width`: width of the observed cells; it must divide O's sides (default:
      side(O)/30 in 1-D, i.e. the paper's fine 1/100; side(O)/6 in 2-D).
    * `grid`: reconstruction cells per axis (default 50 in 1-D, 16 in 2-D).
    * `dim`: dimension when `field` is a preset (default 1, or O's dimension).
    * `dt`: Euler–Maruyama step of phase 1.

    ## Version History
    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": list(RENDER_MODES),
        "render_fps": 10,
    }

    def __init__(
        self,
        field: Any = "sin",
        n_agents: int = 1000,
        observed: Box | ArrayLike | None = None,
        cell_width: float | ArrayLike | None = None,
        t1: float = 0.5,
        t2: float = 1.5,
        diffusivity: float = 0.1,
        dt: float = 1e-4,
        grid: int | tuple[int, ...] | None = None,
        dim: int | None = None,
        n_snapshots: int = 100,
        init: str = "gaussian",
        init_std: float = 0.1,
        law_gain: float | None = None,
        render_mode: str | None = None,
    ) -> None:
        if dim is None and not isinstance(field, ScalarField):
            if observed is not None and not isinstance(observed, Box):
                dim = int(np.size(np.asarray(observed, dtype=object)[0]))
            elif isinstance(observed, Box):
                dim = observed.dim
            else:
                dim = 1
        self.field: ScalarField = as_field(field, dim=dim)
        self.domain: Box = self.field.domain
        d = self.domain.dim
        self.dim = d
        if observed is None:
            observed = Box(
                self.domain.low + 0.7 * self.domain.lengths, self.domain.high.copy()
            )
        if cell_width is None:
            region = observed if isinstance(observed, Box) else Box(*observed)
            cell_width = region.lengths / _DEFAULT_OBS_CELLS[d]
        self.cells = ObservedCells(self.domain, observed, cell_width)
        self.n_agents = _count("n_agents", n_agents)
        self.t1 = _number("t1", t1, strict=False)
        self.t2 = _number("t2", t2)
        self.diffusivity = _number("diffusivity", diffusivity)
        self.dt = _number("dt", dt)
        self.n_snapshots = _count("n_snapshots", n_snapshots)
        self.times = snapshot_times(self.t1, self.t2, self.n_snapshots)
        if init not in INIT_CONDITIONS:
            raise ValueError(f"init must be one of {INIT_CONDITIONS}, got {init!r}")
        self.init = init
        self.init_std = _number("init_std", init_std)
        self.law_gain = None if law_gain is None else _number("law_gain", law_gain)
        self.grid = CellGrid(self.domain, _DEFAULT_GRID[d] if grid is None else grid)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None")
        self.render_mode = render_mode
        self.target = self.field.cell_masses(self.grid).copy()
        self.target.setflags(write=False)

        n_obs = self.cells.n_cells
        low = np.zeros(n_obs + 1, dtype=np.float32)
        high = np.ones(n_obs + 1, dtype=np.float32)
        low[-1], high[-1] = np.float32(self.t1), np.float32(self.t2)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, (self.grid.n_cells,), dtype=np.float32)

        self._law: LawTable | None = None  # built at the first reset that needs it
        self._swarm: Swarm | None = None
        self._counts = np.zeros((self.times.size, n_obs), dtype=np.int64)
        self._k = 0
        self._done = True
        self._estimate: NDArray | None = None
        self._renderer: Any = None

    # ----------------------------------------------------------- accessors
    @property
    def positions(self) -> NDArray:
        """Positions (N, d) of the current swarm."""
        if self._swarm is None:
            raise RuntimeError("call reset() first")
        return self._swarm.positions[0]

    @property
    def time(self) -> float:
        """Current time (T1 after reset)."""
        return float(self.times[min(self._k, self.times.size - 1)])

    @property
    def n_observed_cells(self) -> int:
        """n_obs."""
        return self.cells.n_cells

    def count_record(self) -> CountRecord:
        """The counts observed so far (snapshots t_0 … t_k) as a :class:`CountRecord`."""
        if self._swarm is None:
            raise RuntimeError("call reset() first")
        k = min(self._k, self.times.size - 1) + 1
        return CountRecord(
            self.cells,
            self.times[:k],
            self._counts[:k].copy(),
            self.n_agents,
            self.t1,
            self.diffusivity,
        )

    def _obs(self) -> NDArray[np.float32]:
        k = min(self._k, self.times.size - 1)
        out = np.empty(self.cells.n_cells + 1, dtype=np.float32)
        out[:-1] = self._counts[k] / self.n_agents
        out[-1] = np.clip(self.times[k], self.t1, self.t2)
        return out

    # ------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Run phase 1 and observe the swarm at T1."""
        super().reset(seed=seed)
        if self._law is None and self.init != "stationary" and self.t1 > 0:
            self._law = LawTable(self.field, self.law_gain)
        self._swarm = converge(
            self.field,
            self.n_agents,
            self.t1,
            self.dt,
            self.np_random,
            1,
            self.init,
            self.init_std,
            self.law_gain,
            self._law,
        )
        self._counts[:] = 0
        self._counts[0] = self.cells.counts(self._swarm.positions)[0]
        self._k = 0
        self._done = False
        self._estimate = None
        if self.render_mode == "human":
            self.render()
        return self._obs(), {"time": self.time, "snapshot": 0}

    def _check_action(self, action: ArrayLike) -> NDArray[np.float64]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(
                f"the estimate must have one probability per reconstruction cell, "
                f"shape {self.action_space.shape}, got {a.shape}"
            )
        if not np.isfinite(a).all():
            raise ValueError("the estimate contains NaN or inf")
        return a

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Advance the dispersion phase by one interval, or take the final estimate."""
        if self._done or self._swarm is None:
            raise RuntimeError("the episode is over (or not started): call reset()")
        a = self._check_action(action)
        k_last = self.times.size - 1
        if self._k < k_last:
            h = float(self.times[self._k + 1] - self.times[self._k])
            self._swarm.step(self.np_random, h, np.sqrt(self.diffusivity), check=False)
            self._k += 1
            self._counts[self._k] = self.cells.counts(self._swarm.positions)[0]
            info = {"time": self.time, "snapshot": self._k}
            if self.render_mode == "human":
                self.render()
            return self._obs(), 0.0, False, False, info
        p = np.clip(a, 0.0, 1.0)
        total = p.sum()
        p = p / total if total > 0 else np.full(p.size, 1.0 / p.size)
        self._estimate = p
        err = estimation_error(p, self.target, self.grid)
        rel = estimation_error(p, self.target, self.grid, relative=True)
        self._done = True
        info = {
            "time": self.time,
            "snapshot": self._k,
            "l2_error": err,
            "relative_l2_error": rel,
        }
        if self.render_mode == "human":
            self.render()
        return self._obs(), -float(err), True, False, info

    # ------------------------------------------------------------- render
    def render(self) -> NDArray[np.uint8] | None:
        """Draw μ_F, the swarm's histogram, O and (at the end) the estimate."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; nothing drawn")
            return None
        if self._swarm is None:
            raise RuntimeError("call reset() before render()")
        frame = _draw(self)
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def _show(self, frame: NDArray[np.uint8]) -> None:
        plt = _import_pyplot()
        if self._renderer is None:
            fig, ax = plt.subplots()
            ax.axis("off")
            self._renderer = (fig, ax.imshow(frame))
        else:
            self._renderer[1].set_data(frame)
        plt.pause(1.0 / self.metadata["render_fps"])

    def close(self) -> None:
        """Close the human-mode window, if any."""
        if self._renderer is not None:
            plt = _import_pyplot()
            plt.close(self._renderer[0])
            self._renderer = None


# ====================================================================== drawing
def _import_matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover - depends on the installation
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            "matplotlib is needed to render (pip install swarm-envs[render])"
        ) from e
    return matplotlib


def _import_pyplot() -> Any:
    _import_matplotlib()
    import matplotlib.pyplot as plt

    return plt


def _draw(env: FieldEstimationEnv) -> NDArray[np.uint8]:
    """One frame on an off-screen Agg canvas (no pyplot state)."""
    _import_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    grid, region = env.grid, env.cells.region
    x = env.positions
    hist = grid.fractions(x[None])[0] / grid.cell_volume
    if env.dim == 1:
        fig = Figure(figsize=(6.0, 3.2), dpi=80)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        edges = grid.edges(0)
        ax.stairs(env.target / grid.cell_volume, edges, color="k", lw=1.5, label="μ_F")
        ax.stairs(hist, edges, color="tab:blue", alpha=0.6, label="swarm")
        if env._estimate is not None:
            est = env._estimate / grid.cell_volume
            ax.stairs(est, edges, color="tab:red", lw=1.5, label="estimate")
        ax.axvspan(
            region.low[0], region.high[0], color="tab:orange", alpha=0.15, label="O"
        )
        ax.set_xlim(env.domain.low[0], env.domain.high[0])
        ax.set_xlabel("x")
        ax.set_ylabel("density")
        ax.legend(loc="upper left", fontsize=7)
        ax.set_title(f"t = {env.time:.3f}", fontsize=9)
    else:
        panels = [("μ_F", env.target / grid.cell_volume), ("swarm", hist)]
        if env._estimate is not None:
            panels.append(("estimate", env._estimate / grid.cell_volume))
        fig = Figure(figsize=(2.4 * len(panels), 2.6), dpi=80)
        FigureCanvasAgg(fig)
        vmax = float(max(p.max() for _, p in panels))
        ext = (
            env.domain.low[0],
            env.domain.high[0],
            env.domain.low[1],
            env.domain.high[1],
        )
        for i, (name, dens) in enumerate(panels):
            ax = fig.add_subplot(1, len(panels), i + 1)
            img = grid.to_array(dens)
            if env.dim == 3:  # mean over the last axis
                img = img.mean(-1)
            ax.imshow(
                img.T, origin="lower", extent=ext, vmin=0, vmax=vmax, cmap="viridis"
            )
            ax.add_patch(
                Rectangle(
                    (region.low[0], region.low[1]),
                    region.lengths[0],
                    region.lengths[1],
                    fill=False,
                    color="tab:orange",
                    lw=1.5,
                )
            )
            ax.set_title(f"{name}, t = {env.time:.3f}" if i == 1 else name, fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
