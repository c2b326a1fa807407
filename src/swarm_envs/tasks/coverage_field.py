"""The coverage task's field and the checks of a config against float32.

:func:`build_field` makes the field of a :class:`~swarm_envs.tasks.CoverageConfig`
(a preset name, a field, a callable or an array); :func:`check_float32_range` and
:func:`check_step_resolution` refuse, before any state is built, what float32
observations and positions could not represent.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from swarm_envs.core import fields
from swarm_envs.core.fields import ScalarField, as_field
from swarm_envs.core.swarm import check_resolution
from swarm_envs.core.validate import ArgumentTypeError
from swarm_envs.tasks.config import CoverageConfig

__all__ = [
    "build_field",
    "check_float32_range",
    "check_step_resolution",
    "preset_field",
]


@lru_cache(maxsize=32)
def preset_field(name: str, dim: int) -> ScalarField:
    """A preset field, shared between envs (its lookup table is built only once)."""
    return as_field(name, dim=dim)


def build_field(spec: Any, dim: int | None) -> tuple[ScalarField, str | None]:
    """The field of a config and, for a preset, its name (so that tasks pickle by name).

    Raises:
        ValueError: If ``dim`` disagrees with the field, or the field is not
            strictly positive (naming the minimum and where it is).
        TypeError: If a callable field does not return an array of values.
    """
    if isinstance(spec, str):
        return preset_field(spec, 2 if dim is None else int(dim)), spec
    if isinstance(spec, ScalarField):
        if dim is not None and dim != spec.dim:
            raise ValueError(
                f"dim={dim} disagrees with the field's dimension {spec.dim}"
            )
        return spec, None
    if callable(spec):
        d = 2 if dim is None else dim
        probe = np.full((3, d), 0.5)
        try:
            out = spec(probe)
        except Exception as e:
            raise ArgumentTypeError(
                f"the field callable failed on points of shape (3, {d}): {e!r}"
            ) from None
        if not isinstance(out, np.ndarray) or out.shape != (3,):
            raise ArgumentTypeError(
                "a field callable must map points (..., d) to a numpy array of values "
                f"(...), got {type(out).__name__} "
                f"{getattr(out, 'shape', '')} for points of shape (3, {d})"
            )
        return as_field(spec, dim=d), None
    arr = np.asarray(spec)
    if dim is not None and arr.ndim != dim:
        raise ValueError(
            f"dim={dim} disagrees with the field array's shape {arr.shape}"
        )
    return as_field(arr), None


def check_float32_range(field: ScalarField, grad_used: bool) -> None:
    """Field values, F / ∫F (and gradients) must be normal float32 numbers.

    The values with :func:`swarm_envs.core.fields.check_float32_range`, the check
    (and the message) of every task.
    """
    top = float(np.finfo(np.float32).max)
    fields.check_float32_range(float(field.min), float(field.max), field.normalizer)
    if grad_used:
        with np.errstate(over="ignore", invalid="ignore"):
            g = float(np.abs(field.gradient(field.check_points())).max())
        if not np.isfinite(g) or g > top:
            raise ValueError(
                f"field gradients reach {g:.3g}, beyond float32: rescale the field"
            )


def check_step_resolution(domain: Any, cfg: CoverageConfig, dt: float) -> None:
    """float32 positions must resolve the walls and the steps (raise before any state).

    Raises:
        ValueError: If a step can cross the box more than 10³ times, or float32
            positions near the box are too far apart for its side and the step
            (:func:`~swarm_envs.core.swarm.check_resolution`).
    """
    side = float(np.min(domain.lengths))
    # A step's largest excursion: 6 sigma of the noise plus the drift.
    step = 6.0 * math.sqrt(2.0 * dt) * cfg.d_max + (
        cfg.v_max * dt if "drift" in cfg.controls else 0.0
    )
    step_frac = step / side
    if step_frac > 1e3:
        raise ValueError(
            f"the step is too large for the box: d_max={cfg.d_max:g}, dt={dt:g}"
            + (f", v_max={cfg.v_max:g}" if "drift" in cfg.controls else "")
            + f" move an agent up to {step_frac:.3g} box sides per step; float32 "
            "positions lose the walls beyond 1e3 (lower d_max, v_max or dt)"
        )
    check_resolution(domain, np.float32, step)
