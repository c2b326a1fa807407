"""The observer's env without T1: identify μ_F from counts while the swarm converges.

Registered as ``swarm_envs/FieldIdentification-v0``. The reference estimator is
``swarm_envs.estimation.IdentificationEstimator``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import CellGrid
from swarm_envs.core.fields import ScalarField, as_field, check_float32_range
from swarm_envs.core.swarm import Swarm
from swarm_envs.core.validate import check_float, check_int
from swarm_envs.envs.face import keep_on_error
from swarm_envs.estimation.data import (
    CountRecord,
    LawTable,
    ObservedCells,
    estimation_error,
    snapshot_times,
)
from swarm_envs.estimation.identification import IDENTIFICATION_INITS, law_step
from swarm_envs.tasks.base import (
    check_options,
    check_seed,
    episode_over,
    guard_rng,
    reset_needed,
)
from swarm_envs.tasks.field_estimation import check_estimate

__all__ = ["FieldIdentificationEnv"]


class FieldIdentificationEnv(gym.Env):
    r"""Estimate μ_F over Ω from counts in O of a swarm that runs the diffusion law.

    | | |
    |---|---|
    | Action Space | `Box(0, 1, (n_cells,), float32)`: cell probabilities |
    | Observation Space | `Box(low, high, (n_obs + 1,), float32)`: fractions, time |
    | Import | `gymnasium.make("swarm_envs/FieldIdentification-v0")` |
    | Reference estimator | `swarm_envs.estimation.IdentificationEstimator` |

    ## Description
    The coefficient-identification form of the field-estimation problem (the
    future work of Elamvazhuthi, Adams & Berman, CDC 2016): there is no T1 and no
    dispersion phase. N agents start from a known distribution and run the
    diffusion law D = c / √F for the whole episode; the observer sees only the
    fractions of the swarm in the cells of O ⊂ Ω and must estimate μ_F on a grid
    over Ω. The transient carries D² = c²/F, so the estimate need not wait for
    the swarm to converge.

    ## Dynamics
    Itô dX = √2 D(X) dW, D = c / √F (c = `law_gain`, by default √(mean F)),
    specular reflection, Euler–Maruyama with steps ≤ `dt`; the mean field obeys
    ∂t u = Δ(D² u) with zero flux. Each step advances t by `t_end` / `n_snapshots`.

    ## Observation Space
    | Num | Observation | Min | Max |
    |---|---|---|---|
    | 0 … n_obs − 1 | fraction of the N agents in observed cell ω | 0 | 1 |
    | n_obs | t, the time | 0 | `t_end` |

    ## Action Space
    The estimate of μ_F, one probability per cell of `grid` over Ω (C order); only
    the final step's action is used, clipped to [0, 1] and normalised (all-zero
    counts as uniform). A wrong length or NaN/inf raises `ValueError`.

    ## Rewards
    0 until the final step, then −‖p̂/|c| − μ_F(c)/|c|‖_{L²(Ω)}; `info` of the
    final step holds `l2_error` and `relative_l2_error`.

    ## Starting State
    `init="gaussian"`: N(centre, (`init_std`·side)²) truncated to Ω (the paper's);
    `"uniform"`. The first observation is taken at t = 0.

    ## Episode End
    `n_snapshots` + 1 steps: steps 1 … K reveal y(t_k); step K + 1 takes the
    estimate and terminates. Never truncated. Stepping a finished episode raises
    `EpisodeOver`, stepping before `reset()` `ResetNeeded` (both `RuntimeError` and
    `ValueError`).

    ## Arguments
    ```python
    gymnasium.make(
        "swarm_envs/FieldIdentification-v0",
        field="sin", n_agents=1000, observed=(0.7, 1.0), cell_width=0.01,
        t_end=1.0, dt=1e-4, grid=50, n_snapshots=100, init="gaussian",
        init_std=0.1, law_gain=None,
    )
    ```
    1-D and 2-D boxes are accepted (the reference estimator is 1-D).

    ## Version History
    * v0: initial version.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (gymnasium's Env.metadata)
        "render_modes": [],
        "render_fps": 10,
    }

    def __init__(
        self,
        field: Any = "sin",
        n_agents: int = 1000,
        observed: Any = (0.7, 1.0),
        cell_width: float | ArrayLike = 0.01,
        t_end: float = 1.0,
        dt: float = 1e-4,
        grid: int | tuple[int, ...] = 50,
        n_snapshots: int = 100,
        init: str = "gaussian",
        init_std: float = 0.1,
        law_gain: float | None = None,
    ) -> None:
        dim = None
        if not isinstance(field, ScalarField):
            dim = int(np.size(np.asarray(observed, dtype=object)[0]))
        self.field: ScalarField = as_field(field, dim=dim)
        f = self.field  # (checked as on every task)
        check_float32_range(f.min, f.max, f.normalizer)
        self.domain = self.field.domain
        self.cells = ObservedCells(self.domain, observed, cell_width)
        self.n_agents = check_int("n_agents", n_agents)
        self.t_end = check_float("t_end", t_end)
        self.dt = check_float("dt", dt)
        self.n_snapshots = check_int("n_snapshots", n_snapshots)
        self.times = snapshot_times(0.0, self.t_end, self.n_snapshots)
        if init not in IDENTIFICATION_INITS:
            raise ValueError(
                f"init must be one of {IDENTIFICATION_INITS}, got {init!r}"
            )
        self.init = init
        self.init_std = check_float("init_std", init_std)
        self.law_gain = None if law_gain is None else check_float("law_gain", law_gain)
        self.grid = CellGrid(self.domain, grid)
        self.target = self.field.cell_masses(self.grid).copy()
        self.target.setflags(write=False)
        n_obs = self.cells.n_cells
        low = np.zeros(n_obs + 1, dtype=np.float32)
        high = np.ones(n_obs + 1, dtype=np.float32)
        high[-1] = np.float32(self.t_end)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, (self.grid.n_cells,), dtype=np.float32)
        self._law = LawTable(self.field, self.law_gain)
        self._swarm: Swarm | None = None
        self._counts = np.zeros((self.times.size, n_obs), dtype=np.int64)
        self._k = 0
        self._done = True

    @property
    def positions(self) -> NDArray:
        """Positions (N, d) of the current swarm."""
        if self._swarm is None:
            raise reset_needed()
        return self._swarm.positions[0]

    def count_record(self) -> CountRecord:
        """The counts observed so far as a :class:`CountRecord` (t1 = 0)."""
        if self._swarm is None:
            raise reset_needed()
        k = self._k + 1
        return CountRecord(
            self.cells, self.times[:k], self._counts[:k].copy(), self.n_agents, 0.0, 1.0
        )

    def _obs(self) -> NDArray[np.float32]:
        out = np.empty(self.cells.n_cells + 1, dtype=np.float32)
        out[:-1] = self._counts[self._k] / self.n_agents
        out[-1] = self.times[self._k]
        return out

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Place the swarm at its start and observe it at t = 0.

        Raises:
            ValueError: On a bad ``seed`` (``TypeError`` too for any option: this
                env has none); the env is then as it was before the call.
        """
        seed = check_seed(seed)
        check_options(options, ())
        with keep_on_error(
            self, ("_np_random", "_np_random_seed"), self.__dict__.get("_np_random")
        ):
            super().reset(seed=seed)
        box = self.domain
        shape = (1, self.n_agents)
        if self.init == "gaussian":
            x0 = box.sample_gaussian(
                self.np_random, shape, std=self.init_std * box.lengths
            )
        else:
            x0 = box.sample_uniform(self.np_random, shape)
        self._swarm = Swarm(box, x0)
        self._counts[:] = 0
        self._counts[0] = self.cells.counts(self._swarm.positions)[0]
        self._k = 0
        self._done = False
        return self._obs(), {"time": 0.0, "snapshot": 0}

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Advance the swarm by one snapshot interval, or take the final estimate."""
        if self._swarm is None:
            raise reset_needed()
        if self._done:
            raise episode_over(why="terminated: the estimate was taken")
        a = check_estimate(action, self.grid.n_cells)
        if self._k < self.times.size - 1:
            h = float(self.times[self._k + 1] - self.times[self._k])
            with guard_rng(self.np_random):
                law_step(self._swarm, self.np_random, self._law, h, self.dt)
            self._k += 1
            self._counts[self._k] = self.cells.counts(self._swarm.positions)[0]
            info = {"time": float(self.times[self._k]), "snapshot": self._k}
            return self._obs(), 0.0, False, False, info
        p = np.clip(a, 0.0, 1.0)
        total = p.sum()
        p = p / total if total > 0 else np.full(p.size, 1.0 / p.size)
        err = estimation_error(p, self.target, self.grid)
        rel = estimation_error(p, self.target, self.grid, relative=True)
        self._done = True
        info = {
            "time": float(self.times[self._k]),
            "snapshot": self._k,
            "l2_error": err,
            "relative_l2_error": rel,
        }
        return self._obs(), -float(err), True, False, info
