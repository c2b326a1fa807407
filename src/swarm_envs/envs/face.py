"""What every face of a task shares: the task, forwarded attributes, rendering.

A *face* adapts a :class:`~swarm_envs.tasks.Task` to one framework's API. Every face
holds its task as ``.task``, forwards the task's public attributes (``n_agents``,
``field``, ``dt``, the bounds …, listed in ``task.face_attributes``), exposes
``positions``/``active``/``distance`` with the same meaning everywhere (copies; a
float on single-swarm faces and (B,) arrays on batched ones), and raises the same
errors: :class:`~swarm_envs.tasks.ResetNeeded` for a step before the first reset
and :class:`~swarm_envs.tasks.EpisodeOver` for a step after an episode ended that
was not reset. Their inputs go through one door (:mod:`swarm_envs.tasks.base`):
``check_seed``, ``check_options`` and the task's option checks, and the task's
``check_actions``; a refused reset or step leaves the face's generator and the
task's state as they were.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from swarm_envs.tasks.base import Task, episode_over, reset_needed

__all__ = ["TaskFace", "check_render_mode", "keep_on_error", "set_render_backend"]


class keep_on_error:
    """Put an object's attributes and its generator's state back if the block raises.

    What makes a refused ``reset(seed=..., options=...)`` change nothing: the
    face's generator (replaced when seeded, drawn from by the task) and its seed
    are restored.

    Args:
        obj: The face.
        attrs: Names of the attributes to restore (the generator and its seed).
        rng: The generator whose bit-generator state to restore, if any.
    """

    __slots__ = ("_obj", "_rng", "_saved", "_state")

    def __init__(
        self, obj: Any, attrs: Sequence[str], rng: np.random.Generator | None
    ) -> None:
        self._obj = obj
        self._saved = {a: obj.__dict__.get(a, _MISSING) for a in attrs}
        self._rng = rng
        self._state: Any = None if rng is None else rng.bit_generator.state

    def __enter__(self) -> keep_on_error:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            return
        for name, value in self._saved.items():
            if value is _MISSING:
                self._obj.__dict__.pop(name, None)
            else:
                self._obj.__dict__[name] = value
        if self._rng is not None:
            self._rng.bit_generator.state = self._state


_MISSING = object()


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


def set_render_backend(face: Any, backend: str | None) -> str | None:
    """Check a face's ``render_backend`` against its task and mode, and set it.

    None keeps the task's default (coverage: numpy raster frames for
    ``rgb_array``, matplotlib for ``human``); ``"matplotlib"`` or ``"raster"``
    choose (docs/rendering.md).

    Raises:
        ValueError: On an unknown backend, one the task does not have, or
            ``"raster"`` with ``human`` mode.
    """
    if backend is not None:
        from swarm_envs.render.swarm import check_render_backend

        check_render_backend(backend, face.render_mode)
        have = getattr(type(face.task), "render_backends", ())
        if backend not in have:
            raise ValueError(
                f"render_backend={backend!r}: {type(face.task).__name__} has "
                f"{list(have) or 'only its own renderer (render_backend=None)'}"
            )
    face.__dict__["render_backend"] = backend
    return backend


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
    #: Which renderer draws the frames (None: the task's default; coverage:
    #: ``"raster"`` or ``"matplotlib"``); set it before the first frame.
    render_backend: str | None = None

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
            raise reset_needed()
        if not self._batched and bool(self.task.truncated[0]):
            raise episode_over(self.task.max_steps)

    # --------------------------------------------------------- rendering
    def _frame(self, swarm: int = 0) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array'"
            )
            return None
        if self._renderer is None:
            fps = getattr(self, "metadata", {}).get("render_fps", 30)
            self._renderer = self._make_renderer(self.render_mode, fps)
        return self.task.render_frame(self._renderer, swarm)

    def _make_renderer(self, render_mode: str, fps: float) -> Any:
        """The task's renderer, with the face's ``render_backend`` if one is set."""
        backend = self.__dict__.get("render_backend")
        if backend is None:
            return self.task.make_renderer(render_mode, fps)
        # (only tasks with ``render_backends`` take it; checked here)
        make: Callable[..., Any] = self.task.make_renderer
        return make(render_mode, fps, backend=set_render_backend(self, backend))

    def _close_renderer(self) -> None:
        if self.__dict__.get("_renderer") is not None:
            self._renderer.close()
            self._renderer = None

    def __repr__(self) -> str:
        batch = f"num_envs={self.task.n_swarms}, " if self._batched else ""
        return f"{type(self).__name__}({batch}{self.task.describe()})"
