"""Argument checks shared by the core, the task configs and the faces.

Every check raises a ``ValueError`` (or ``TypeError`` for a value of the wrong kind)
that names the parameter and the allowed range, so bad input is caught at the door
instead of deep inside numpy.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "ArgumentTypeError",
    "check_choice",
    "check_float",
    "check_int",
    "check_int_tuple",
    "check_keys",
    "check_names",
]


class ArgumentTypeError(TypeError, ValueError):
    """A value of the wrong kind (``dim=True``, ``metric_grid=2.5``, a misspelt key).

    Both a ``TypeError`` (Python's convention) and a ``ValueError`` (this package's
    rule for bad input), so either ``except`` catches it.
    """


def check_int(name: str, value: Any, low: int = 1, high: int | None = None) -> int:
    """An integer in [low, high] (bools and non-integral numbers are rejected).

    Raises:
        ArgumentTypeError: If ``value`` is not an integer (``True``, ``2.5``, ``"3"``).
        ValueError: If it is out of range.
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ArgumentTypeError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if v < low or (high is not None and v > high):
        rng = f"≥ {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be an integer {rng}, got {v}")
    return v


def check_float(
    name: str,
    value: Any,
    *,
    low: float = 0.0,
    allow_low: bool = False,
    high: float | None = None,
) -> float:
    """A finite real number > low (≥ low with ``allow_low``) and ≤ high.

    Raises:
        TypeError: If ``value`` is not a real number (bools included).
        ValueError: If it is NaN, infinite or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise ArgumentTypeError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if v < low or (v == low and not allow_low) or (high is not None and v > high):
        lo = f"{'≥' if allow_low else '>'} {low:g}"
        rng = lo if high is None else f"{lo} and ≤ {high:g}"
        raise ValueError(f"{name} must be {rng}, got {value!r}")
    return v


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """One of ``choices``; the error suggests the closest one."""
    if not isinstance(value, str) or value not in choices:
        hint = _suggest(value, choices)
        raise ValueError(
            f"unknown {name} {value!r}{hint}; {name} must be one of {list(choices)}"
        )
    return value


def check_names(name: str, values: Any, known: Sequence[str]) -> tuple[str, ...]:
    """A non-empty ordered subset of ``known`` without duplicates (a str is one name)."""
    if isinstance(values, str):
        values = (values,)
    try:
        out = tuple(values)
    except TypeError:
        raise ArgumentTypeError(
            f"{name} must be a sequence of names, got {values!r}"
        ) from None
    if not out:
        raise ValueError(f"{name} must name at least one of {list(known)}")
    what = name[:-1] if name.endswith("s") else name
    for n in out:
        if not isinstance(n, str) or n not in known:
            raise ValueError(
                f"unknown {what} {n!r} in {name}{_suggest(n, known)}; known: "
                f"{list(known)}"
            )
    if len(set(out)) != len(out):
        raise ValueError(f"{name} has duplicates: {list(out)}")
    return out


def check_int_tuple(name: str, value: Any, dim: int, low: int = 1) -> tuple[int, ...]:
    """An integer or ``dim`` integers (each ≥ low) as a ``dim``-tuple; no truncation."""
    vals = (value,) * dim if not isinstance(value, Sequence | np.ndarray) else value
    vals = tuple(np.asarray(vals, dtype=object).ravel()) if len(vals) else ()
    if len(vals) != dim:
        raise ValueError(f"{name} must be an integer or {dim} integers, got {value!r}")
    return tuple(check_int(f"{name}[{i}]", v, low) for i, v in enumerate(vals))


def check_keys(name: str, given: Iterable[str], known: Iterable[str]) -> None:
    """Raise naming every key of ``given`` that is not in ``known`` (with a hint)."""
    known = list(known)
    bad = [k for k in given if k not in known]
    if bad:
        hints = "".join(_suggest(k, known) for k in bad[:1])
        # Python's own wording first: libraries (TorchRL's GymEnv, for one) retry
        # without an optional keyword when they read "unexpected keyword argument".
        raise ArgumentTypeError(
            f"unexpected keyword argument {bad[0]!r}: unknown {name} {bad}{hints}; "
            f"known: {sorted(known)}"
        )


def _suggest(value: Any, choices: Iterable[str]) -> str:
    if not isinstance(value, str):
        return ""
    close = difflib.get_close_matches(value, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""
