"""The single-swarm Gymnasium face of any task: observation (R, k), action (R, m)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from swarm_envs.envs.face import TaskFace, check_render_mode, keep_on_error
from swarm_envs.tasks.base import check_options, check_seed, guard_rng
from swarm_envs.tasks.config import TaskConfig

__all__ = ["TaskEnv", "row_spaces"]


def row_spaces(task: Any) -> tuple[spaces.Box, spaces.Box]:
    """One swarm's observation (R, k) and action (R, m) spaces from the layouts."""
    r = task.n_rows
    obs = spaces.Box(
        np.tile(task.obs_low, (r, 1)), np.tile(task.obs_high, (r, 1)), dtype=np.float32
    )
    act = spaces.Box(
        np.tile(task.act_low, (r, 1)), np.tile(task.act_high, (r, 1)), dtype=np.float32
    )
    return obs, act


class TaskEnv(TaskFace, gym.Env):
    """One swarm of a task as a Gymnasium env (rewards are Python floats).

    Args:
        config: The task's config; keywords override it.
        render_mode: ``"rgb_array"``, ``"human"`` or None.
        **kw: Fields of the task's config.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (gymnasium's Env.metadata)
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
    }

    def __init__(
        self,
        *,
        config: TaskConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        **kw: Any,
    ) -> None:
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.task = self.task_class(1, config=config, **kw)
        self.observation_space, self.action_space = row_spaces(self.task)
        self._renderer = None
        self._needs_reset = True
        # Frames show the distance so far: record it from the start when rendering.
        self.task.record_history = self.render_mode is not None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode (``options``: see the task's reset options).

        Raises:
            ValueError: On a bad ``seed`` or option value (``TypeError`` too for an
                unknown option key or a value of the wrong kind); the env is then
                as it was before the call.
        """
        seed = check_seed(seed)
        opts = check_options(options, self.task.reset_options)
        with keep_on_error(
            self, ("_np_random", "_np_random_seed"), self.__dict__.get("_np_random")
        ):
            super().reset(seed=seed)
            self.task.reset(self.np_random, options=opts)
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self.task.observe()[0], self.task.info(0)

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One step of every agent; ``action`` has shape (R, m).

        Raises:
            ResetNeeded: Before the first :meth:`reset`.
            EpisodeOver: After the episode ended.
            ValueError: On bad actions (see the task's ``check_actions``); the env
                is then as it was before the call.
        """
        self._check_can_step()
        t = self.task
        rng = self.np_random
        with guard_rng(rng):
            t.act(rng, action, batched=False)
        obs = t.observe()[0]
        reward = float(t.team_rewards()[0])
        if self.render_mode == "human":
            self.render()
        return obs, reward, bool(t.terminated[0]), bool(t.truncated[0]), t.info(0)

    def render(self) -> NDArray[np.uint8] | None:
        """An rgb frame (``"rgb_array"``), a window update (``"human"``) or None."""
        return self._frame(0)

    def close(self) -> None:
        """Close the render window if any (safe to call twice)."""
        self._close_renderer()
