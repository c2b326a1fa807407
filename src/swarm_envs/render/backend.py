"""The one place that imports matplotlib (the optional ``render`` extra)."""

from __future__ import annotations

from typing import Any

__all__ = ["import_matplotlib", "import_pyplot"]


def import_matplotlib() -> Any:
    """Import matplotlib, or raise Gymnasium's ``DependencyNotInstalled``."""
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover - depends on the environment
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            "matplotlib is needed to render (pip install swarm-envs[render])"
        ) from e
    return matplotlib


def import_pyplot() -> Any:
    """matplotlib.pyplot, with the same clear error when matplotlib is missing."""
    import_matplotlib()
    import matplotlib.pyplot as plt

    return plt
