"""What every face of a task shares: the task, forwarded attributes, rendering.

A *face* adapts a :class:`~swarm_envs.tasks.Task` to one framework's API. Every face
holds its task as ``.task``, forwards the task's public attributes (``n_agents``,
``field``, ``dt``, the bounds …, listed in ``task.face_attributes``), exposes
``positions``/``active``/``distance`` with the same meaning everywhere (copies; a
float on single-swarm faces and (B,) arrays on batched ones), and raises the same
errors: :class:`~swarm_envs.tasks.ResetNeeded` for a step before the first reset
and :class:`~swarm_envs.tasks.EpisodeOver` for a step after a single-swarm episode
ended.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from swarm_envs.tasks.base import EpisodeOver, ResetNeeded, Task

__all__ = ["TaskFace", "check_render_mode"]


def check_render_mode(render_mode: str | None, modes: Sequence[str]) -> str | None:
    """``render_mode`` if it is None or one of ``modes``.

    Raises:
        ValueError: Naming the allowed modes.
    """
    if render_mode is not None and render_mode not in modes:
        raise ValueError(
            f"render_mode must be one of {list(modes)} or None, got {render_mode!r}"
        )
    return render_mode


class TaskFace:
    """Mixin of every face: the task, its attributes, the reset/episode guards."""

    #: The batched task class this face builds (set by each concrete face), called
    #: as ``task_class(n_swarms, config=config, **kw)``.
    task_class: ClassVar[Callable[..., Task]]
    #: Whether the face carries the swarm axis (VectorEnv, AgentVecEnv).
    _batched: ClassVar[bool] = False

    task: Task
    render_mode: str | None
    _renderer: Any = None
    _needs_reset: bool = True

    def __getattr__(self, name: str) -> Any:
        # Only called for attributes not found normally: forward the task's public
        # attributes (``task.face_attributes``) so that laws and users read the same
        # names on every face.
        task = self.__dict__.get("task")
        if task is not None and name in type(task).face_attributes:
            return getattr(task, name)
        raise AttributeError(
            f"{type(self).__name__!r} object has no attribute {name!r}"
        )

    @property
    def config(self) -> Any:
        """The task's frozen config."""
        return self.task.config

    @property
    def positions(self) -> NDArray[Any]:
        """Positions of the swarm (N, d) — or (B, N, d) on batched faces — a copy.

        Graph tasks give node indices (N,) or (B, N).
        """
        p = self.task.positions
        return p if self._batched else p[0]

    @property
    def active(self) -> NDArray[np.bool_]:
        """Active flags (N,) — or (B, N) on batched faces — a copy."""
        a = self.task.active
        return a if self._batched else a[0]

    @property
    def distance(self) -> NDArray[np.float64] | float:
        """Current distance to the target: a float, or one per swarm (B,) if batched."""
        if self._batched:
            return self.task.distance.copy()
        return float(self.task.distance[0])

    # ------------------------------------------------------------ guards
    def _check_can_step(self) -> None:
        """Raise if no episode is running (single-swarm faces)."""
        if self._needs_reset:
            raise ResetNeeded(
                f"{type(self).__name__}.step() called before reset(); call reset() first"
            )
        if not self._batched and bool(self.task.truncated[0]):
            raise EpisodeOver(
                f"the episode is over (truncated after {self.task.max_steps} steps); "
                "call reset()"
            )

    # --------------------------------------------------------- rendering
    def _frame(self, swarm: int = 0) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array'"
            )
            return None
        if self._renderer is None:
            fps = getattr(self, "metadata", {}).get("render_fps", 30)
            self._renderer = self.task.make_renderer(self.render_mode, fps)
        return self.task.render_frame(self._renderer, swarm)

    def _close_renderer(self) -> None:
        if self.__dict__.get("_renderer") is not None:
            self._renderer.close()
            self._renderer = None

    def __repr__(self) -> str:
        batch = f"num_envs={self.task.n_swarms}, " if self._batched else ""
        return f"{type(self).__name__}({batch}{self.task.describe()})"
