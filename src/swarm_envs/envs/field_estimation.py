"""The observer's env: estimate μ_F over Ω from counts of agents in a small sub-box.

One episode is one field-estimation trial of the paper (its Problem 2 and Section
IV-B; see ``docs/science.md``). Registered as ``swarm_envs/FieldEstimation-v0``; the
simulation is :class:`~swarm_envs.tasks.field_estimation.FieldEstimationTask`. The
reference estimators are ``swarm_envs.estimation.observer_policy(env, method=...)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from swarm_envs.envs.face import check_render_mode, keep_on_error
from swarm_envs.tasks.base import (
    check_options,
    check_seed,
    episode_over,
    guard_rng,
    reset_needed,
)
from swarm_envs.tasks.config import FieldEstimationConfig
from swarm_envs.tasks.field_estimation import FieldEstimationTask

__all__ = ["FieldEstimationEnv"]

RENDER_MODES = ("rgb_array", "human")

#: Task attributes the env forwards (what observers and users read).
_FORWARDED = frozenset(
    {
        "field",
        "domain",
        "dim",
        "cells",
        "grid",
        "times",
        "n_agents",
        "t1",
        "t2",
        "diffusivity",
        "dt",
        "n_snapshots",
        "init",
        "init_std",
        "law_gain",
        "target",
        "positions",
        "time",
        "n_observed_cells",
        "count_record",
        "estimate",
    }
)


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
    raises `EpisodeOver`, stepping before `reset()` `ResetNeeded` (both
    `RuntimeError`).

    ## Arguments
    ```python
    gymnasium.make("swarm_envs/FieldEstimation-v0", config=FieldEstimationConfig(...))
    gymnasium.make(
        "swarm_envs/FieldEstimation-v0",
        field="sin", n_agents=1000, observed=None, cell_width=None,
        t1=0.5, t2=1.5, diffusivity=0.1, dt=1e-4, grid=None, dim=None,
        n_snapshots=100, init="gaussian", init_std=0.1, law_gain=None,
        domain=None, domain_options=None, render_mode=None,
    )
    ```
    The keywords are the fields of :class:`~swarm_envs.tasks.FieldEstimationConfig`:
    * `field`: preset name (`"sin"`, `"quadratic"`, … as `swarm_envs.core.as_field`),
      a `ScalarField` (its box is Ω), a node array or a callable.
    * `observed`: O, an interval `(low, high)` or a box `((x0, y0), (x1, y1))`
      (default: the last 30 % of each side, the paper's (0.7, 1)).
    * `cell_width`: width of the observed cells; it must divide O's sides (default:
      side(O)/30 in 1-D, i.e. the paper's fine 1/100; side(O)/6 in 2-D); at most
      10⁶ observed cells.
    * `grid`: reconstruction cells per axis (default 50 in 1-D, 16 in 2-D).
    * `dim`: dimension when `field` is a preset (default 1, or O's dimension).
    * `dt`: Euler–Maruyama step of phase 1 (and of phase 2 on a domain with walls,
      where one long reflected step is not reflected Brownian motion).
    * `domain`: the free space, as for coverage (a preset `"rooms"`, `"obstacles"`,
      `"maze"` with `domain_options`, an occupancy array, polygons or a Box; default
      the field's box). Agents reflect at its walls in both phases, the observed
      cells must lie in it, μ_F and the score are those of the free space, and the
      spectral observer uses the finite-volume heat semigroup of its free cells.

    ## Version History
    * v0: initial version (`config=` since 0.2, same dynamics).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (gymnasium's Env.metadata)
        "render_modes": list(RENDER_MODES),
        "render_fps": 10,
    }

    def __init__(
        self,
        *,
        config: FieldEstimationConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        **kw: Any,
    ) -> None:
        self.render_mode = check_render_mode(render_mode, RENDER_MODES)
        self.task = FieldEstimationTask(config, **kw)
        t = self.task
        n_obs = t.cells.n_cells
        low = np.zeros(n_obs + 1, dtype=np.float32)
        high = np.ones(n_obs + 1, dtype=np.float32)
        low[-1], high[-1] = np.float32(t.t1), np.float32(t.t2)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, (t.grid.n_cells,), dtype=np.float32)
        self._renderer: Any = None

    def __getattr__(self, name: str) -> Any:
        task = self.__dict__.get("task")
        if task is not None and name in _FORWARDED:
            return getattr(task, name)
        raise AttributeError(
            f"{type(self).__name__!r} object has no attribute {name!r}"
        )

    @property
    def config(self) -> FieldEstimationConfig:
        """The frozen config."""
        return self.task.config

    # ------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Run phase 1 and observe the swarm at T1.

        Raises:
            ValueError: On a bad ``seed`` (``TypeError`` too for any option: this
                env has none); the env is then as it was before the call.
        """
        seed = check_seed(seed)
        opts = check_options(options, self.task.reset_options)
        with keep_on_error(
            self, ("_np_random", "_np_random_seed"), self.__dict__.get("_np_random")
        ):
            super().reset(seed=seed)
            self.task.reset(self.np_random, opts)
        if self.render_mode == "human":
            self.render()
        return self.task.observe(), {"time": self.task.time, "snapshot": 0}

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Advance the dispersion phase by one interval, or take the final estimate."""
        t = self.task
        if t.swarm is None:
            raise reset_needed()
        if t.done:
            raise episode_over(why="terminated: the estimate was taken")
        a = t.check_estimate(action)
        if not t.last_snapshot:
            with guard_rng(self.np_random):
                t.advance(self.np_random)
            info = {"time": t.time, "snapshot": t.snapshot}
            if self.render_mode == "human":
                self.render()
            return t.observe(), 0.0, False, False, info
        err, rel = t.score(a)
        info = {
            "time": t.time,
            "snapshot": t.snapshot,
            "l2_error": err,
            "relative_l2_error": rel,
        }
        if self.render_mode == "human":
            self.render()
        return t.observe(), -float(err), True, False, info

    # ------------------------------------------------------------- render
    def render(self) -> NDArray[np.uint8] | None:
        """Draw μ_F, the swarm's histogram, O and (at the end) the estimate."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; nothing drawn")
            return None
        if self.task.swarm is None:
            raise reset_needed()
        from swarm_envs.render.backend import import_pyplot
        from swarm_envs.render.estimation import estimation_frame

        frame = estimation_frame(self)
        if self.render_mode == "rgb_array":
            return frame
        plt = import_pyplot()
        if self._renderer is None:
            fig, ax = plt.subplots()
            ax.axis("off")
            self._renderer = (fig, ax.imshow(frame))
        else:
            self._renderer[1].set_data(frame)
        plt.pause(1.0 / self.metadata["render_fps"])
        return None

    def close(self) -> None:
        """Close the human-mode window, if any."""
        if self.__dict__.get("_renderer") is not None:
            from swarm_envs.render.backend import import_pyplot

            import_pyplot().close(self._renderer[0])
            self._renderer = None

    def __repr__(self) -> str:
        return f"FieldEstimationEnv({self.task.config!r})"
