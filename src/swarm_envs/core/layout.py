"""Observation and action layouts: names → columns → bounds → split/assemble.

A per-agent observation concatenates named features and an action concatenates named
controls, each feature or control taking one column, ``dim`` columns
(``"gradient"``, ``"density_gradient"``, ``"drift"``) or a width of its own given in
``widths`` (``"neighbours"``: k·(d + 1) columns, k blocks of d relative coordinates
and a mask, nearest first; see ``docs/sensing.md``). :class:`Layout` is the one place that knows this: the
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
    "KINEMATIC_CONTROL_NAMES",
    "KINEMATIC_OBSERVATION_NAMES",
    "OBSERVATION_NAMES",
    "SIZED_NAMES",
    "Layout",
    "neighbours_width",
]

#: Per-agent features of the box coverage task (``"gradient"`` and
#: ``"density_gradient"`` have d columns, ``"neighbours"`` k·(d + 1)).
OBSERVATION_NAMES = (
    "field",
    "gradient",
    "state",
    "time",
    "density",
    "density_gradient",
    "neighbours",
)
#: Controls of the box coverage task (``"drift"`` has d columns).
CONTROL_NAMES = ("diffusion", "drift", "switching")
#: Per-row features of the graph coverage task.
GRAPH_OBSERVATION_NAMES = ("field", "degree", "time")
#: Controls of the graph coverage task: the hop rate.
GRAPH_CONTROL_NAMES = ("rate",)
#: Controls of the kinematic dynamics models (``"force"`` has d columns).
KINEMATIC_CONTROL_NAMES = ("speed", "turn", "tumble", "force")
#: Features of the kinematic models' state (``"heading"``, ``"velocity"``: d columns).
KINEMATIC_OBSERVATION_NAMES = ("heading", "velocity", "wall_contact")
#: Names that take ``dim`` columns.
VECTOR_NAMES = frozenset(
    {"gradient", "drift", "density_gradient", "heading", "velocity", "force"}
)
#: Names whose width is given by the layout's ``widths`` (no default width).
SIZED_NAMES = frozenset({"neighbours"})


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
        widths: ``{name: columns}`` of the names with a width of their own
            (:data:`SIZED_NAMES`: ``"neighbours"`` takes k·(d + 1)); such a name
            splits to (..., width) rows. Bounds of such a name may also be
            per-column sequences of that width.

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
    widths: Mapping[str, int] | None = None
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
        widths = dict(self.widths or {})
        for n in names:
            w = self._width(n, widths)
            cols[n] = slice(len(labels), len(labels) + w)
            labels += (
                [f"{n}[{a}]" for a in range(w)]
                if w > 1 or n in VECTOR_NAMES or n in SIZED_NAMES
                else [n]
            )
            lo: Any = -np.inf
            hi: Any = np.inf
            if self.bounds is not None and n in self.bounds:
                lo, hi = self.bounds[n]
            lows += np.broadcast_to(np.asarray(lo, dtype=np.float64), (w,)).tolist()
            highs += np.broadcast_to(np.asarray(hi, dtype=np.float64), (w,)).tolist()
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "labels", tuple(labels))
        object.__setattr__(self, "low", np.asarray(lows, dtype=np.float32))
        object.__setattr__(self, "high", np.asarray(highs, dtype=np.float32))

    def _width(self, name: str, widths: Mapping[str, int]) -> int:
        if name in SIZED_NAMES:
            w = widths.get(name)
            if isinstance(w, bool) or not isinstance(w, int | np.integer) or w < 1:
                raise ValueError(
                    f"{self.kind} name {name!r} needs its width (columns ≥ 1) in "
                    f"widths, got {w!r}"
                )
            return int(w)
        return self.dim if name in VECTOR_NAMES else 1

    # -------------------------------------------------------------- shape
    @property
    def size(self) -> int:
        """Number of columns."""
        return len(self.labels)

    # ---------------------------------------------------------- split/join
    def split(self, x: ArrayLike) -> dict[str, NDArray]:
        """Named parts of ``(..., size)`` rows: vector and sized names (..., width), others (...)."""
        arr = np.asarray(x)
        if arr.shape[-1:] != (self.size,):
            raise ValueError(
                f"rows must have {self.size} columns for layout {list(self.names)}, "
                f"got shape {arr.shape}"
            )
        return {
            n: arr[..., sl] if _wide(n) else arr[..., sl.start]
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
            if _wide(n):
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


def _wide(name: str) -> bool:
    """Whether a name's part is a (..., width) block rather than one column."""
    return name in VECTOR_NAMES or name in SIZED_NAMES


def layout_size(
    names: Sequence[str], dim: int, widths: Mapping[str, int] | None = None
) -> int:
    """Columns of a layout of these names (no checks; sized names from ``widths``)."""
    w = dict(widths or {})
    return sum(
        int(w.get(n, 0)) if n in SIZED_NAMES else dim if n in VECTOR_NAMES else 1
        for n in names
    )


def neighbours_width(k: int, dim: int) -> int:
    """Columns of the ``"neighbours"`` feature: k blocks of d coordinates and a mask."""
    return int(k) * (int(dim) + 1)
