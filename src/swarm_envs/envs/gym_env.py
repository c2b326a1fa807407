"""The single-swarm Gymnasium face of any task: observation (R, k), action (R, m).

``flatten=True`` (``gymnasium.make(id, flatten=True)``) gives 1-D spaces (R·k,)
and (R·m,) holding the same numbers, row-major (row i's k features at
``[i·k, (i+1)·k)``), for clients and wrappers built on 1-D Boxes (CleanRL,
``gymnasium.vector.SyncVectorEnv`` with 1-D action buffers).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from swarm_envs.envs.face import (
    TaskFace,
    check_render_mode,
    keep_on_error,
    set_render_backend,
)
from swarm_envs.tasks.base import check_options, check_seed, guard_rng
from swarm_envs.tasks.config import TaskConfig

__all__ = ["TaskEnv", "check_flatten", "flat_spaces", "numeric_array", "row_spaces"]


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


def flat_spaces(obs: spaces.Box, act: spaces.Box) -> tuple[spaces.Box, spaces.Box]:
    """The 1-D (row-major) Boxes of (R, k) and (R, m) Boxes: the same bounds, raveled."""
    return (
        spaces.Box(obs.low.ravel(), obs.high.ravel(), dtype=np.float32),
        spaces.Box(act.low.ravel(), act.high.ravel(), dtype=np.float32),
    )


def check_flatten(flatten: Any) -> bool:
    """``flatten`` if it is a bool.

    Raises:
        TypeError: Otherwise (``1`` or ``"yes"`` are refused, not read as True).
    """
    if not isinstance(flatten, bool):
        raise TypeError(f"flatten must be True or False, got {flatten!r}")
    return flatten


def numeric_array(actions: Any) -> NDArray | None:
    """``actions`` as a numeric array, or None (then the task's check says why)."""
    try:
        a = np.asarray(actions)
    except (ValueError, TypeError):  # ragged sequences
        return None
    return a if a.dtype.kind in "fiu" else None


class TaskEnv(TaskFace, gym.Env):
    """One swarm of a task as a Gymnasium env (rewards are Python floats).

    Args:
        config: The task's config; keywords override it.
        render_mode: ``"rgb_array"``, ``"human"`` or None.
        flatten: 1-D spaces (R·k,) and (R·m,), row-major: the same numbers.
        render_backend: Which renderer draws frames (None: the task's default;
            coverage: ``"raster"``, numpy frames for ``rgb_array``, or
            ``"matplotlib"``; docs/rendering.md).
        **kw: Fields of the task's config.

    Raises:
        TypeError: If ``flatten`` is not a bool.
        ValueError: On a bad render mode or backend (and the config's checks).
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
        flatten: bool = False,
        render_backend: str | None = None,
        **kw: Any,
    ) -> None:
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.flatten = check_flatten(flatten)
        self.task = self.task_class(1, config=config, **kw)
        set_render_backend(self, render_backend)
        obs, act = row_spaces(self.task)
        self.observation_space, self.action_space = (
            flat_spaces(obs, act) if flatten else (obs, act)
        )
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
        return self._obs(), self.task.info(0)

    def _obs(self) -> NDArray[np.float32]:
        o = self.task.observe()[0]
        return o.reshape(-1) if self.flatten else o

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One step of every agent; ``action`` has shape (R, m) ((R·m,) flattened).

        Raises:
            ResetNeeded: Before the first :meth:`reset`.
            EpisodeOver: After the episode ended.
            ValueError: On bad actions (see the task's ``check_actions``); the env
                is then as it was before the call.
        """
        self._check_can_step()
        t = self.task
        if self.flatten:
            a = numeric_array(action)
            if a is not None:
                flat = (t.n_rows * t.action_size,)
                if a.shape != flat:
                    raise ValueError(
                        f"action must have shape {flat} (flattened: {t.n_rows} rows "
                        f"of {t.action_size}), got {a.shape}"
                    )
                action = a.reshape(t.n_rows, t.action_size)
            # (anything else: the task's check names what is wrong)
        rng = self.np_random
        with guard_rng(rng):
            t.act(rng, action, batched=False)
        obs = self._obs()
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
