"""Observation and action layouts: names → columns → bounds → split/assemble.

A per-agent observation concatenates named features and an action concatenates named
controls, each feature or control taking one column or ``dim`` columns
(``"gradient"``, ``"drift"``). :class:`Layout` is the one place that knows this: the
tasks build their spaces from it, the laws and learned policies split observations
and assemble actions with it, and the RL adapters map normalised actions in [−1, 1]
to physical ones with it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.validate import check_names

__all__ = [
    "CONTROL_NAMES",
    "GRAPH_CONTROL_NAMES",
    "GRAPH_OBSERVATION_NAMES",
    "OBSERVATION_NAMES",
    "Layout",
]

#: Per-agent features of the box coverage task (``"gradient"`` has d columns).
OBSERVATION_NAMES = ("field", "gradient", "state", "time")
#: Controls of the box coverage task (``"drift"`` has d columns).
CONTROL_NAMES = ("diffusion", "drift", "switching")
#: Per-row features of the graph coverage task.
GRAPH_OBSERVATION_NAMES = ("field", "degree", "time")
#: Controls of the graph coverage task: the hop rate.
GRAPH_CONTROL_NAMES = ("rate",)
#: Names that take ``dim`` columns.
VECTOR_NAMES = frozenset({"gradient", "drift"})


@dataclass(frozen=True)
class Layout:
    """An ordered set of named columns, optionally with bounds.

    Args:
        names: Feature or control names, in column order.
        dim: Spatial dimension: ``"gradient"`` and ``"drift"`` take ``dim`` columns.
        known: The allowed names (checked; order and duplicates too).
        bounds: Optional ``{name: (low, high)}`` per name (scalars, broadcast to the
            name's columns).
        kind: What the names are (``"observations"``, ``"controls"``), for errors.

    Attributes:
        size: Number of columns.
        columns: ``{name: slice}`` into the last axis.
        labels: One label per column (``"drift[0]"`` …).
        low: float32 lower bound per column (−inf where none was given).
        high: float32 upper bound per column (inf where none was given).
    """

    names: tuple[str, ...]
    dim: int
    known: tuple[str, ...] = OBSERVATION_NAMES + CONTROL_NAMES
    bounds: Mapping[str, tuple[float, float]] | None = None
    kind: str = "layout"
    columns: dict[str, slice] = field(init=False, repr=False, compare=False)
    labels: tuple[str, ...] = field(init=False, repr=False, compare=False)
    low: NDArray[np.float32] = field(init=False, repr=False, compare=False)
    high: NDArray[np.float32] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = check_names(self.kind, self.names, self.known)
        object.__setattr__(self, "names", names)
        cols: dict[str, slice] = {}
        labels: list[str] = []
        lows: list[float] = []
        highs: list[float] = []
        for n in names:
            w = self.dim if n in VECTOR_NAMES else 1
            cols[n] = slice(len(labels), len(labels) + w)
            labels += (
                [f"{n}[{a}]" for a in range(w)] if w > 1 or n in VECTOR_NAMES else [n]
            )
            lo, hi = (-np.inf, np.inf)
            if self.bounds is not None and n in self.bounds:
                lo, hi = self.bounds[n]
            lows += [lo] * w
            highs += [hi] * w
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "labels", tuple(labels))
        object.__setattr__(self, "low", np.asarray(lows, dtype=np.float32))
        object.__setattr__(self, "high", np.asarray(highs, dtype=np.float32))

    # -------------------------------------------------------------- shape
    @property
    def size(self) -> int:
        """Number of columns."""
        return len(self.labels)

    # ---------------------------------------------------------- split/join
    def split(self, x: ArrayLike) -> dict[str, NDArray]:
        """Named parts of ``(..., size)`` rows: vector names (..., d), others (...)."""
        arr = np.asarray(x)
        if arr.shape[-1:] != (self.size,):
            raise ValueError(
                f"rows must have {self.size} columns for layout {list(self.names)}, "
                f"got shape {arr.shape}"
            )
        return {
            n: arr[..., sl] if n in VECTOR_NAMES else arr[..., sl.start]
            for n, sl in self.columns.items()
        }

    def assemble(
        self, parts: Mapping[str, Any], shape: tuple[int, ...], dtype: Any = np.float32
    ) -> NDArray:
        """Rows ``shape + (size,)`` from named parts; names not given are zero."""
        out = np.zeros((*shape, self.size), dtype=dtype)
        for n, v in parts.items():
            if n not in self.columns:
                raise ValueError(f"{n!r} is not in layout {list(self.names)}")
            if v is None:
                continue
            sl = self.columns[n]
            if n in VECTOR_NAMES:
                out[..., sl] = v
            else:
                out[..., sl.start] = v
        return out

    # ------------------------------------------------------ normalisation
    def _finite_bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        if not (np.isfinite(self.low).all() and np.isfinite(self.high).all()):
            raise ValueError(f"layout {list(self.names)} has no finite bounds")
        return self.low, self.high

    def normalize(self, x: ArrayLike) -> NDArray[np.float32]:
        """Physical values → [−1, 1] per column (affine; out-of-range values map outside)."""
        lo, hi = self._finite_bounds()
        scale = np.where(hi > lo, 0.5 * (hi - lo), 1.0).astype(np.float32)
        return ((np.asarray(x, dtype=np.float32) - 0.5 * (hi + lo)) / scale).astype(
            np.float32
        )

    def denormalize(self, u: ArrayLike) -> NDArray[np.float32]:
        """[−1, 1] per column → physical values (clipped to [−1, 1] first)."""
        lo, hi = self._finite_bounds()
        v = np.clip(np.asarray(u, dtype=np.float32), -1.0, 1.0)
        return (v * (0.5 * (hi - lo)) + 0.5 * (hi + lo)).astype(np.float32)

    def describe(self) -> str:
        """The layout as text for error messages."""
        return str(list(self.names))


def layout_size(names: Sequence[str], dim: int) -> int:
    """Columns of a layout of these names (no checks)."""
    return sum(dim if n in VECTOR_NAMES else 1 for n in names)
