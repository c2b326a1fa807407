"""Tasks: the simulators behind every face, and their configs.

:class:`CoverageTask` (box coverage),
:class:`~swarm_envs.tasks.graph_coverage.GraphCoverageTask` (coverage on a graph)
and the field-estimation task follow one protocol (:class:`Task`, see
:mod:`swarm_envs.tasks.base`); their settings are frozen configs
(:class:`CoverageConfig`, :class:`GraphCoverageConfig`,
:class:`FieldEstimationConfig`).
"""

from swarm_envs.tasks.base import EpisodeOver, ResetNeeded, Task
from swarm_envs.tasks.config import (
    CoverageConfig,
    FieldEstimationConfig,
    GraphCoverageConfig,
    TaskConfig,
)
from swarm_envs.tasks.coverage import CoverageTask

__all__ = [
    "CoverageConfig",
    "CoverageTask",
    "EpisodeOver",
    "FieldEstimationConfig",
    "GraphCoverageConfig",
    "ResetNeeded",
    "Task",
    "TaskConfig",
    "make_task",
    "task_class",
]


def task_class(task: str | None = None, config: object = None) -> type[Task]:
    """The task class of a name (``"coverage"``, ``"graph_coverage"``) or a config.

    Raises:
        ValueError: On an unknown task name.
    """
    from swarm_envs.core.validate import check_choice

    if task is None:
        task = getattr(config, "task", None) or "coverage"
    check_choice("task", task, ("coverage", "graph_coverage"))
    if task == "graph_coverage":
        from swarm_envs.tasks.graph_coverage import GraphCoverageTask

        return GraphCoverageTask
    return CoverageTask


def make_task(
    task: str | None = None, n_swarms: int = 1, *, config: object = None, **kw: object
) -> Task:
    """Build B swarms of a task from its name or config, and keywords."""
    cls = task_class(task, config)
    if config is not None and not isinstance(config, dict):
        expected = getattr(cls, "config_class", None)
        if expected is not None and not isinstance(config, expected):
            raise TypeError(
                f"task {cls.name!r} takes a {expected.__name__}, got "
                f"{type(config).__name__}"
            )
    return cls(n_swarms, config=config, **kw)  # type: ignore[call-arg]
