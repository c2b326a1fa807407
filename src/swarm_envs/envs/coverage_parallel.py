"""The coverage task as a PettingZoo ``ParallelEnv`` (and its AEC form).

A thin shell over :class:`~swarm_envs.envs.coverage.CoverageTask` with B = 1: the
step packs the action dict into one (1, N, m) array and unpacks the (1, N, k)
observations into a dict; no per-agent simulation.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import ArrayLike, NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_envs.core.fields import ScalarField
from swarm_envs.envs.coverage import (
    DEFAULT_MAX_STEPS,
    RENDER_MODES,
    CoverageTask,
    _check_int,
    _check_render_mode,
    _TaskFace,
)

__all__ = ["CoverageAECEnv", "CoverageParallelEnv", "env", "parallel_env"]


class CoverageParallelEnv(_TaskFace, ParallelEnv):
    r"""N agents, one PettingZoo agent each, spread out to match μ_F.

    | | |
    |---|---|
    | Import | `from swarm_envs import coverage_v0` |
    | Parallel API | Yes |
    | Agents | `agents = ["agent_0", ..., "agent_{N-1}"]` |
    | Agents count | `n_agents` (3000) |
    | Action Shape | `(m,)`: 1 per scalar control, d for `"drift"` |
    | Action Values | `[0, d_max]`, `[−v_max, v_max]^d`, `[0, h_max]` |
    | Observation Shape | `(k,)`: 1 per scalar feature, d for `"gradient"` |
    | Observation Values | `[min F, max F]`, `±max‖∇F‖∞`, `[0, 1]`, `[0, 1]` |
    | State Shape | `(N (d + 1) + 1,)` |

    ## Description
    Every agent is a point robot in the box Ω that senses only the local value
    of an unknown positive field F (optionally its gradient, its own
    active/passive state and the clock) and chooses a diffusion coefficient D, a
    drift a and an active→passive switching rate H. The team goal is that the
    swarm's distribution approach μ_F = F / ∫F (Elamvazhuthi, Adams & Berman,
    CDC 2016). `swarm_envs.policies.DiffusionLaw.for_env(env).act(obs)` is the
    paper's law for this env.

    ## Dynamics
    Per step of `dt`, for active agents (passive agents stand still):
    X ← reflect(X + a dt + √(2 dt) D Z), Z ~ N(0, I) (Itô, exact specular
    reflection); then active → passive with probability 1 − exp(−H dt) and
    passive → active with probability 1 − exp(−k dt).

    ## Action Space
    Per agent `Box(low, high, (m,), float32)`, components in the order of
    `controls` (default `("diffusion", "drift", "switching")`): D ∈ [0, d_max],
    a ∈ [−v_max, v_max]^d, H ∈ [0, h_max]. Finite out-of-range actions are
    clipped to the box; NaN/inf, a wrong shape, or a missing or unknown agent id
    raise `ValueError` naming the agent.

    ## Observation Space
    Per agent `Box(low, high, (k,), float32)`, features in the order of
    `observations` (default `("field",)`): F(x) ∈ [min F, max F], ∇F(x) ∈
    ±max‖∇F‖∞, the active flag ∈ {0, 1}, t/T ∈ [0, 1]. F and ∇F come from a
    nearest-cell table of the field (1024² cells in 2-D).

    ## Rewards
    `reward="distance"` (default, shared): every agent gets −distance(swarm,
    μ_F) after the step (`metric` on `metric_grid` cells, active and passive
    agents counted); `"improvement"` (shared): the decrease of the distance;
    `"difference"` (per agent): r_i = −(c_j/P_j − 1), c_j the swarm's fraction
    in agent i's cell j, P_j = μ_F(cell j): the agent's marginal effect on the
    χ² distance. A shared reward gives each of N agents a 1/N share of the
    credit; the difference reward is what parameter-shared RL learns from.

    ## Starting State
    `init="gaussian"` (default): N(centre, (`init_std`·side)²) truncated to Ω,
    the paper's start; `"uniform"`. All agents active.
    `reset(options={"positions": X})` starts from X (N, d).

    ## Episode End
    No agent terminates. All agents are truncated together after `max_steps`
    steps (alias `max_cycles`); `agents` is then empty. `infos[agent]` holds
    `distance` and `floor` (the sampling floor: the expected distance of N
    i.i.d. samples of μ_F).

    ## Arguments
    ```python
    coverage_v0.parallel_env(
        n_agents=3000, field="case1", dim=None,
        controls=("diffusion", "drift", "switching"), observations=("field",),
        d_max=1.0, v_max=30.0, h_max=100.0, k=10.0, dt=0.002, max_steps=600,
        metric="tv", metric_grid=None, reward="distance",
        init="gaussian", init_std=0.1, render_mode=None, max_cycles=None,
    )
    ```
    `field`: a preset name (`"case1"`, `"case2"`, `"sin"`, `"quadratic"`,
    `"gaussian_mixture"`, `"constant"`), a `ScalarField` or an array of node
    values; `max_cycles`: PettingZoo's name for `max_steps`; `render_mode`:
    `"rgb_array"` or `"human"`. See
    :class:`~swarm_envs.envs.coverage.CoverageTask` for the others.

    ## Version History
    * v0: Initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "coverage_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 30,
        "is_parallelizable": True,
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
        max_cycles: int | None = None,
    ) -> None:
        if max_cycles is not None:
            max_cycles = _check_int("max_cycles", max_cycles)
            if max_steps not in (DEFAULT_MAX_STEPS, max_cycles):
                raise ValueError(
                    f"max_cycles={max_cycles} and max_steps={max_steps} disagree; "
                    "give one of them"
                )
            max_steps = max_cycles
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
        self.possible_agents = [f"agent_{i}" for i in range(t.n_agents)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._agent_keys = self._index.keys()
        self._obs_space = spaces.Box(t.obs_low, t.obs_high, dtype=np.float32)
        self._act_space = spaces.Box(t.act_low, t.act_high, dtype=np.float32)
        lo, hi = t.state_bounds()
        self.state_space = spaces.Box(lo, hi, dtype=np.float32)
        self.np_random, self.np_random_seed = seeding.np_random()
        self._renderer: Any = None
        # Frames show the distance so far: record it from the start when rendering.
        self.task.record_history = self.render_mode is not None

    # ---------------------------------------------------------------- spaces
    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(
                f"unknown agent {agent!r}; agents are 'agent_0' … "
                f"'agent_{self.task.n_agents - 1}'"
            )

    def observation_space(self, agent: str) -> spaces.Box:
        """The (shared) per-agent observation space."""
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        """The (shared) per-agent action space."""
        self._check_agent(agent)
        return self._act_space

    @property
    def max_cycles(self) -> int:
        """PettingZoo's name for ``max_steps``."""
        return self.task.max_steps

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.task.max_steps = _check_int("max_cycles", value)

    @property
    def positions(self) -> NDArray[np.float32]:
        """Agent positions (N, d), a copy, in the order of ``possible_agents``."""
        return self.task.swarm.positions[0].copy()

    @property
    def active(self) -> NDArray[np.bool_]:
        """Active flags (N,), a copy."""
        return self.task.swarm.active[0].copy()

    def state(self) -> NDArray[np.float32]:
        """Global state: all positions (row-major), active flags, then t/T."""
        return self.task.state(0)

    # --------------------------------------------------------------- episode
    def _infos(self) -> dict[str, dict[str, float]]:
        d = float(self.task.distance[0])
        f = self.task.floor
        return {a: {"distance": d, "floor": f} for a in self.agents}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, float]]]:
        """Start an episode; ``options={"positions": X}`` sets the start (N, d)."""
        if seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        pos = None if options is None else options.get("positions")
        self.task.reset(self.np_random, positions=pos)
        self.agents = self.possible_agents[:]
        if self.render_mode == "human":
            self.render()
        obs = self.task.observe()[0]
        return dict(zip(self.agents, obs)), self._infos()

    def _pack(self, actions: Mapping[str, Any]) -> NDArray[np.float32]:
        """The action dict as one (1, N, m) array, validated and clipped."""
        if not isinstance(actions, Mapping):
            raise ValueError(
                f"actions must be a dict {{agent: action}}, got {type(actions).__name__}"
            )
        if actions.keys() != self._agent_keys:
            unknown = [a for a in actions if a not in self._index]
            if unknown:
                raise ValueError(
                    f"unknown agent id(s) {unknown[:5]} in actions"
                    + (f" (and {len(unknown) - 5} more)" if len(unknown) > 5 else "")
                )
            missing = [a for a in self.agents if a not in actions]
            raise ValueError(
                f"actions are missing agent(s) {missing[:5]}"
                + (f" (and {len(missing) - 5} more)" if len(missing) > 5 else "")
                + "; every live agent needs an action"
            )
        n, m = self.task.n_agents, self.task.action_size
        vals = [actions[a] for a in self.possible_agents]
        try:
            arr = np.array(vals)
        except (ValueError, TypeError):  # ragged shapes, non-numbers
            arr = None
        ok = (
            arr is not None
            and arr.dtype != object
            and (arr.shape == (n, m) or (m == 1 and arr.shape == (n,)))
        )
        if not ok:
            for agent, v in zip(self.possible_agents, vals):
                if not _is_numeric(v):
                    raise ValueError(
                        f"action of {agent} must be numeric, got {type(v).__name__}"
                    )
                shape = np.shape(v)
                if shape != (m,) and not (m == 1 and shape == ()):
                    raise ValueError(
                        f"action of {agent} has shape {shape}, expected ({m},) "
                        f"(layout {list(self.task.controls)})"
                    )
            raise ValueError("actions could not be stacked into one array")
        names = self.possible_agents
        return self.task.check_actions(
            arr, batched=False, describe=lambda b, i: names[i]
        )

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, NDArray[np.float32]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, float]],
    ]:
        """Step every agent; ``actions`` maps every live agent to its action."""
        if not self.agents:
            raise RuntimeError(
                "the episode is over (all agents truncated); call reset()"
            )
        t = self.task
        a = self._pack(actions)
        t.step(self.np_random, a)
        agents = self.agents
        obs = dict(zip(agents, t.observe()[0]))
        if t.agent_reward_mode:
            rewards = dict(zip(agents, t.agent_rewards()[0].tolist()))
        else:
            rewards = dict.fromkeys(agents, float(t.team_rewards()[0]))
        done = bool(t.truncated[0])
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, done)
        infos = self._infos()
        if done:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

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

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_agent_keys")  # dict views do not pickle
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._agent_keys = self._index.keys()

    def __repr__(self) -> str:
        return f"CoverageParallelEnv({self.task.describe()})"

    __str__ = __repr__


def _is_numeric(v: Any) -> bool:
    try:
        return np.asarray(v).dtype.kind in "fiub"
    except (ValueError, TypeError):
        return False


#: Attributes of the parallel env that the AEC form passes through.
_FORWARDED = frozenset(
    {
        "positions",
        "active",
        "task",
        "field",
        "dim",
        "controls",
        "observations",
        "d_max",
        "v_max",
        "h_max",
        "k",
        "dt",
        "max_steps",
        "max_cycles",
        "floor",
        "distance",
        "n_agents",
        "np_random",
    }
)


class CoverageAECEnv(parallel_to_aec_wrapper):
    """``parallel_to_aec`` of :class:`CoverageParallelEnv`, forwarding its attributes.

    PettingZoo's converter hides the parallel env's attributes; this subclass
    passes the coverage ones (``positions``, ``active``, ``field``, the bounds and
    layout) through, so ``env.positions`` and ``DiffusionLaw.for_env(env)`` work on
    the AEC form too. Everything else is the upstream converter.
    """

    def __getattr__(self, name: str) -> Any:
        inner = self.__dict__.get("env")
        if name in _FORWARDED and inner is not None:
            return getattr(inner, name)
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")


def parallel_env(**kwargs: Any) -> CoverageParallelEnv:
    """The PettingZoo parallel coverage env (keywords of :class:`CoverageParallelEnv`)."""
    return CoverageParallelEnv(**kwargs)


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The AEC coverage env: ``parallel_to_aec`` of :func:`parallel_env`.

    Takes the keywords of :class:`CoverageParallelEnv`. The AEC form steps the
    simulator once per cycle, after the last agent has acted.
    """
    return OrderEnforcingWrapper(CoverageAECEnv(CoverageParallelEnv(**kwargs)))


# Show the explicit keywords of the class in help() and IDEs.
parallel_env.__signature__ = inspect.signature(CoverageParallelEnv)  # type: ignore[attr-defined]
env.__signature__ = inspect.signature(CoverageParallelEnv)  # type: ignore[attr-defined]
