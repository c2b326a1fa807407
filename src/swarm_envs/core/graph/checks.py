"""Argument checks shared by the graph swarm and the graph mean field."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from swarm_envs.core.validate import check_float


def check_dt(dt: float) -> None:
    """Raise unless ``dt`` is a positive finite number."""
    if not (isinstance(dt, int | float | np.floating | np.integer) and np.isfinite(dt)):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")


def positive_scalar(name: str, value: Any) -> float:
    """``value`` as a float > 0, or a ValueError naming ``name``."""
    return check_float(name, value)


def rate_array(values: ArrayLike, shape: tuple[int, ...], name: str, check: bool):
    """Rates broadcast to ``shape`` (checked finite and ≥ 0 when ``check``)."""
    arr = np.asarray(values)
    if check and arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    try:
        arr = np.broadcast_to(arr.astype(np.float64, copy=False), shape)
    except ValueError:
        raise ValueError(
            f"{name} has shape {np.shape(values)}, which does not broadcast to {shape}"
        ) from None
    if check:
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or inf")
        if arr.size and arr.min() < 0:
            raise ValueError(f"{name} must be ≥ 0, got minimum {arr.min():.4g}")
    return arr
