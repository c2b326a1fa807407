"""An SB3 ``VecEnv`` with one slot per agent of B coverage swarms (parameter sharing).

Stable-Baselines3 treats each slot as an independent env, so a single policy is
trained on every agent's local observation and reward: parameter-shared
decentralised control, with no dict or per-agent Python objects in the step.
SuperSuit's PettingZoo→SB3 path (``concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(
coverage_v2.parallel_env()), 1, base_class="stable_baselines3")``) does the same
through per-agent dicts: it trains with SB3's PPO (checked with SuperSuit 3.11 and
SB3 2.9), except that ``PPO(..., seed=s)`` raises ``AttributeError`` there
(SuperSuit's ``ConcatVecEnv`` has no ``seed()``, which SB3 calls): leave ``seed``
out. This adapter steps the batched core directly, without the dicts, and takes
SB3's seeding (throughputs in docs/clients.md).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import ArrayLike, NDArray
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
)

from swarm_envs.envs.face import TaskFace, check_render_mode
from swarm_envs.tasks import make_task
from swarm_envs.tasks.base import (
    check_action_array,
    check_seed,
    guard_rng,
    reset_needed,
)
from swarm_envs.tasks.config import TaskConfig

__all__ = ["AgentVecEnv"]


class _NoActions:
    """No actions stored by ``step_async`` (None is an action, if a bad one)."""

    def __reduce__(self) -> str:
        return "_NO_ACTIONS"  # (the module's one instance, also after pickling)


_NO_ACTIONS = _NoActions()


class AgentVecEnv(TaskFace, VecEnv):
    r"""B swarms of a task as an SB3 VecEnv with B·R slots, one per agent (or node).

    | | |
    |---|---|
    | `num_envs` | B·N (slot b·N + i is agent i of swarm b) |
    | Action Space | `Box(-1, 1, (m,), float32)`, normalised |
    | Observation Space | `Box(low, high, (k,), float32)`, as the parallel env |
    | Reward | `"difference"` per agent by default |

    ## Description
    A task (box coverage by default, graph coverage with `task="graph_coverage"`
    or a `GraphCoverageConfig`) for parameter-shared training: every agent of
    every swarm is one SB3 env slot sharing one policy (every node, in the
    graph task's `action_mode="node"`). The swarms are stepped as one batch.

    ## Dynamics
    As the task's Gymnasium env (see `docs/science.md`): for coverage,
    Euler–Maruyama with exact reflection, active/passive switching, passive
    agents still; for graphs, exact continuous-time jumps.

    ## Action Space
    `Box(-1, 1, (m,))` per slot, components in the order of `controls`. A value
    u ∈ [−1, 1] is mapped affinely to the physical bound [low, high] of its
    control (D ∈ [0, d_max], a ∈ [−v_max, v_max], H ∈ [0, h_max]): D = d_max (u +
    1)/2, a = v_max u, H = h_max (u + 1)/2. Actions outside [−1, 1] are clipped;
    NaN/inf or a wrong shape raise `ValueError` naming the slot. A law made
    ``for_env`` on this env already returns [−1, 1] actions (pass them as they are);
    other physical actions are converted by :meth:`normalize_actions`.

    ## Observation Space
    The parallel env's per-agent Box: features in the order of `observations`.

    ## Rewards
    `reward="difference"` (default): slot i gets r_i = −(c_j/P_j − 1) (c_j its
    swarm's fraction in the agent's metric cell j, P_j = μ_F(cell j)), the
    agent's marginal effect on the χ² distance; with a shared reward each agent
    would get 1/N of the credit and PPO learns the wrong trend (see
    `docs/science.md`, "Learning"). `"distance"` and `"improvement"` give every slot its swarm's
    shared reward.

    ## Starting State
    As the coverage env; all swarms draw from one generator seeded by
    :meth:`seed` (used at the next reset). With B = 1 the trajectory equals the
    parallel env's for the same seed and (physical) actions.

    ## Episode End
    All slots are done together after `max_steps` steps (truncation: infos carry
    `TimeLimit.truncated=True` and `terminal_observation`); the swarms are then
    reset in the same step, SB3-style. Every step's infos carry `distance` and
    `floor` of the slot's swarm. For speed, the slots of one swarm share one
    info dict between episode ends: treat it as read-only.

    ## Arguments
    ```python
    AgentVecEnv(n_swarms=1, config=None, task=None, render_mode=None, **kwargs)
    ```
    The keywords are the fields of the task's config
    (:class:`~swarm_envs.tasks.CoverageConfig` by default) and `version`: without
    `config` they override the defaults of `Coverage-v{version}`, `version=2`
    by default for coverage (the v2 step sizes and engine streams; `version=0` gives
    the settings this env had before v2), the graph task's v0; when neither
    `config` nor `reward` is given the reward is `"difference"`. `task` is
    `"coverage"` or `"graph_coverage"` (default: from the config's type, else
    coverage). `render_mode` `"rgb_array"` renders swarm 0.

    ## Version History
    * v0: Initial version. Coverage defaults are `Coverage-v2`'s since v2
      (before: `Coverage-v0`'s, still there with `version=0`).
    """

    _batched = True

    def __init__(
        self,
        n_swarms: int = 1,
        *,
        config: TaskConfig | dict[str, Any] | None = None,
        task: str | None = None,
        render_mode: str | None = None,
        **kw: Any,
    ) -> None:
        self.render_mode = check_render_mode(render_mode, ("human", "rgb_array"))
        if config is None:
            if task in (None, "coverage"):  # Coverage-v2's defaults unless asked
                kw.setdefault("version", 2)
            kw.setdefault("reward", "difference")
        self.task = make_task(task, n_swarms, config=config, **kw)
        t = self.task
        self.n_swarms = t.n_swarms
        obs_space = spaces.Box(t.obs_low, t.obs_high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (t.action_size,), dtype=np.float32)
        self._seed: int | None = None
        self.np_random, self.np_random_seed = seeding.np_random()
        self._renderer: Any = None
        self._needs_reset = True
        # Frames show the distance so far: record it from the start when rendering.
        self.task.record_history = self.render_mode is not None
        self._closed = False
        super().__init__(t.n_swarms * t.n_rows, obs_space, act_space)
        self._actions: Any = _NO_ACTIONS

    # ------------------------------------------------------------ accessors
    def normalize_actions(self, actions: ArrayLike) -> NDArray[np.float32]:
        """Physical actions (…, m) → this env's [−1, 1] actions (clipped).

        For physical controls computed elsewhere. A law made ``for_env`` on this
        env returns normalised actions already: ``env.step(law(obs))``, with no
        second conversion (normalising them again would map D to 0).
        """
        return np.clip(self.task.act_layout.normalize(actions), -1.0, 1.0)

    def physical_actions(self, actions: ArrayLike) -> NDArray[np.float32]:
        """This env's [−1, 1] actions (…, m) → physical actions (clipped)."""
        return self.task.act_layout.denormalize(actions)

    # ------------------------------------------------------------- episodes
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the batch's generator at the next :meth:`reset`.

        Raises:
            ValueError: If ``seed`` is not one integer ≥ 0 (or None).
        """
        self._seed = check_seed(seed)
        return [self._seed]

    def _slot_infos(self) -> list[dict[str, Any]]:
        t = self.task
        out: list[dict[str, Any]] = []
        for b in range(self.n_swarms):  # loop over swarms, not agents
            out += [{"distance": float(t.distance[b]), "floor": t.floor}] * t.n_rows
        return out

    def reset(self) -> NDArray[np.float32]:
        """Reset all swarms; returns observations (B·N, k)."""
        if self._seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(self._seed)
            self._seed = None
        self.task.reset(self.np_random)
        self._needs_reset = False
        self.reset_infos = self._slot_infos()
        self._reset_options()
        if self.render_mode == "human":
            self.render()
        return self.task.observe().reshape(self.num_envs, -1)

    def step_async(self, actions: NDArray) -> None:
        """Store the slots' actions (B·N, m) for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step all swarms; auto-resets them at the end of an episode."""
        if self._needs_reset:
            raise reset_needed()
        if self._actions is _NO_ACTIONS:
            raise RuntimeError("step_wait() called before step_async()")
        t = self.task
        actions, self._actions = self._actions, _NO_ACTIONS
        n = t.n_rows
        row = "agent" if n == t.n_agents else "node"

        def describe(b: int, i: int) -> str:
            return f"slot {b * n + i} ({row} {i} of swarm {b})"

        flat = (self.num_envs, t.action_size)
        a = check_action_array(
            actions,
            flat,
            t.act_layout,
            lambda b, s: describe(s // n, s % n),
            batched=False,
            finite=False,
        )[0].reshape(t.n_swarms, n, t.action_size)
        rng = self.np_random
        with guard_rng(rng):
            t.act(rng, a, normalized=True, describe=describe)
        obs = t.observe().reshape(self.num_envs, -1)
        if t.agent_reward_mode:
            rewards = t.agent_rewards().reshape(-1).astype(np.float32, copy=False)
        else:
            rewards = np.repeat(t.team_rewards().astype(np.float32), n)
        done = bool(t.truncated.all())
        dones = np.full(self.num_envs, done)
        if done:
            infos = [
                {
                    "distance": float(t.distance[s // n]),
                    "floor": t.floor,
                    "terminal_observation": o,
                    "TimeLimit.truncated": True,
                }
                for s, o in enumerate(obs)
            ]
            obs = self.reset()
        else:
            infos = self._slot_infos()
            if self.render_mode == "human":
                self.render()
        return obs, rewards, dones, infos

    def render(self, mode: str | None = None) -> NDArray[np.uint8] | None:
        """Render swarm 0 (``rgb_array`` frame, or a window in ``human`` mode)."""
        mode = mode or self.render_mode
        if mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array'"
            )
            return None
        if mode != self.render_mode:
            raise ValueError(f"this env renders {self.render_mode!r}, not {mode!r}")
        if self._renderer is None:
            self._renderer = self._make_renderer(mode, 30.0)
        return self.task.render_frame(self._renderer, 0)

    def get_images(self) -> Sequence[NDArray[np.uint8] | None]:
        """One frame per swarm (``rgb_array`` mode)."""
        if self.render_mode != "rgb_array":
            return [None] * self.n_swarms
        if self._renderer is None:
            self._renderer = self._make_renderer("rgb_array", 30.0)
        return [self.task.render_frame(self._renderer, b) for b in range(self.n_swarms)]

    def close(self) -> None:
        """Close the render window if any (safe to call twice)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._closed = True

    # ------------------------------------------------ SB3 attribute plumbing
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        idx = list(self._get_indices(indices))
        bad = [i for i in idx if not 0 <= i < self.num_envs]
        if bad:
            raise ValueError(
                f"slot indices {bad[:5]} out of range [0, {self.num_envs})"
            )
        return idx

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the shared env, once per requested slot."""
        value = getattr(self, attr_name)
        return [value] * len(self._indices(indices))

    def set_attr(
        self, attr_name: str, value: Any, indices: VecEnvIndices = None
    ) -> None:
        """Set an attribute of the shared env (all slots share it)."""
        idx = self._indices(indices)
        if len(idx) != self.num_envs:
            raise ValueError("the slots share one env: set attributes on all of them")
        setattr(self, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of the shared env once; its result for each slot."""
        n = len(self._indices(indices))
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result] * n

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """No slot is a wrapped gymnasium env."""
        return [False] * len(self._indices(indices))

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int | np.integer):
            return [int(indices)]
        return indices

    def __repr__(self) -> str:
        return f"AgentVecEnv(n_swarms={self.n_swarms}, {self.task.describe()})"
