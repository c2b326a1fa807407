"""The natively batched Gymnasium VectorEnv face of any task: B swarms, one batch.

Autoreset follows Gymnasium 1.x and is chosen with ``autoreset_mode`` (also
``gymnasium.make_vec(id, num_envs=B, autoreset_mode="same_step")``):

* ``NEXT_STEP`` (default): the ``step()`` after a truncation resets those swarms,
  ignores their actions and returns reward 0;
* ``SAME_STEP``: truncated swarms are reset within the step that ended them; their
  last observation and info are in ``infos["final_obs"]`` / ``infos["final_info"]``;
* ``DISABLED``: nothing resets by itself; ``reset(options={"reset_mask": mask})``
  resets the swarms of ``mask``.

``flatten=True`` flattens each swarm's spaces to (R·k,) and (R·m,) for clients that
reject 2-D Boxes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.validate import check_int
from swarm_envs.envs.face import (
    TaskFace,
    check_render_mode,
    keep_on_error,
    set_render_backend,
)
from swarm_envs.envs.gym_env import (
    check_flatten,
    flat_spaces,
    numeric_array,
    row_spaces,
)
from swarm_envs.tasks.base import (
    ResetNeeded,
    check_options,
    check_reset_mask,
    check_seed,
    episode_over,
    guard_rng,
)
from swarm_envs.tasks.config import TaskConfig

__all__ = ["TaskVectorEnv", "as_autoreset_mode"]


def as_autoreset_mode(mode: Any) -> AutoresetMode:
    """An :class:`AutoresetMode` from the enum or its name/value (any case)."""
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str):
        for m in AutoresetMode:
            if mode.lower() in (m.value.lower(), m.name.lower()):
                return m
    raise ValueError(
        f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {mode!r}"
    )


class TaskVectorEnv(TaskFace, VectorEnv):
    """B independent swarms of a task stepped as one (B, R, ·) batch.

    Args:
        num_envs: B.
        config: The task's config; keywords override it.
        autoreset_mode: ``"next_step"`` (default), ``"same_step"`` or ``"disabled"``.
        flatten: Flat per-swarm spaces (R·k,) and (R·m,).
        render_mode: ``"rgb_array"``, ``"human"`` or None.
        render_backend: Which renderer draws frames (as on
            :class:`~swarm_envs.envs.gym_env.TaskEnv`).
        **kw: Fields of the task's config.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (gymnasium's Env.metadata)
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }
    _batched: ClassVar[bool] = True

    def __init__(
        self,
        num_envs: int = 1,
        *,
        config: TaskConfig | Mapping[str, Any] | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        flatten: bool = False,
        render_mode: str | None = None,
        render_backend: str | None = None,
        **kw: Any,
    ) -> None:
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.autoreset_mode = as_autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.flatten = check_flatten(flatten)
        self.task = self.task_class(
            check_int("num_envs", num_envs), config=config, **kw
        )
        set_render_backend(self, render_backend)
        t = self.task
        self.num_envs = t.n_swarms
        obs, act = row_spaces(t)
        if flatten:
            obs, act = flat_spaces(obs, act)
        self.single_observation_space, self.single_action_space = obs, act
        self.observation_space = batch_space(obs, self.num_envs)
        self.action_space = batch_space(act, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._renderer = None
        self._needs_reset = True
        # Frames show the distance so far: record it from the start when rendering.
        self.task.record_history = self.render_mode is not None

    def _obs(self) -> NDArray[np.float32]:
        o = self.task.observe()
        return o.reshape(self.num_envs, -1) if self.flatten else o

    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every swarm (or those of ``options["reset_mask"]``); one seed for all.

        Raises:
            ValueError: On a bad ``seed``, ``reset_mask`` or option value
                (``TypeError`` too for an unknown option key); the env is then as
                it was before the call.
            ResetNeeded: If the first reset does not reset every swarm.
        """
        seed = check_seed(seed)
        opts = check_options(options, (*self.task.reset_options, "reset_mask"))
        mask = opts.pop("reset_mask", None)
        m = None if mask is None else check_reset_mask(mask, self.num_envs)
        if m is not None and self._needs_reset and not m.all():
            raise ResetNeeded("the first reset() must reset every swarm")
        with keep_on_error(
            self, ("_np_random", "_np_random_seed"), self.__dict__.get("_np_random")
        ):
            super().reset(seed=seed)
            if m is None:
                self.task.reset(self.np_random, options=opts)
            else:
                self.task.reset(self.np_random, np.flatnonzero(m), options=opts)
        if m is None:
            self._autoreset[:] = False
        else:
            self._autoreset[m] = False
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self._obs(), self.task.infos()

    def step(
        self, actions: ArrayLike
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        """Step every swarm; actions (B, R, m) (or (B, R·m) when flattened).

        Raises:
            ResetNeeded: Before the first :meth:`reset`.
            EpisodeOver: With ``autoreset_mode="disabled"``, while a swarm that
                ended is not reset.
            ValueError: On bad actions (see the task's ``check_actions``); the env
                is then as it was before the call.
        """
        self._check_can_step()
        t = self.task
        b = self.num_envs
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED:
            ended = t.truncated | t.terminated
            if np.count_nonzero(ended):
                raise episode_over(t.max_steps, np.flatnonzero(ended))
        if self.flatten:
            a = numeric_array(actions)
            flat = (b, t.n_rows * t.action_size)
            if a is not None:
                if a.shape != flat:
                    raise ValueError(
                        f"actions must have shape {flat} (flattened), got {a.shape}"
                    )
                actions = a.reshape(b, t.n_rows, t.action_size)
            # (anything else: the task's check names what is wrong)
        # (count_nonzero: a fraction of a small array's .any()/.all() reduction)
        if mode == AutoresetMode.NEXT_STEP and np.count_nonzero(self._autoreset) == b:
            with guard_rng(self.np_random):
                # (the actions are ignored, but still checked: the same door)
                t.check_actions(actions)
            t.reset(self.np_random)
            self._autoreset[:] = False
            rewards = np.zeros(b)
            done = np.zeros(b, dtype=bool)
            infos: dict[str, Any] = t.infos()
        else:
            rng = self.np_random
            with guard_rng(rng):
                t.act(rng, actions)
            rewards = t.team_rewards().copy()
            infos = {}
            if mode == AutoresetMode.NEXT_STEP and np.count_nonzero(self._autoreset):
                idx = np.flatnonzero(self._autoreset)
                t.reset(self.np_random, idx)
                rewards[idx] = 0.0
            done = t.truncated | t.terminated
            if mode == AutoresetMode.SAME_STEP and np.count_nonzero(done):
                final_obs = self._obs()
                final_info = t.infos()
                t.reset(self.np_random, np.flatnonzero(done))
                infos["final_obs"] = np.array(
                    [final_obs[i] if done[i] else None for i in range(b)], dtype=object
                )
                infos["_final_obs"] = done.copy()
                infos["final_info"] = final_info
                infos["_final_info"] = done.copy()
            infos.update(t.infos())
            if mode == AutoresetMode.NEXT_STEP:
                self._autoreset = done.copy()
        if self.render_mode == "human":
            self.render()
        return self._obs(), rewards, t.terminated.copy(), done, infos

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """One rgb frame per swarm (``"rgb_array"``), or draws swarm 0 (``"human"``)."""
        if self.render_mode != "rgb_array":
            self._frame(0)
            return None
        return tuple(self._frame(b) for b in range(self.num_envs))  # type: ignore[misc]

    def close_extras(self, **kwargs: Any) -> None:
        """Close the render window if any (``close()`` may be called twice)."""
        self._close_renderer()
