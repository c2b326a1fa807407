"""Axis-aligned boxes: exact specular reflection, initial sampling and cell grids.

Domains with walls and obstacles live beside it: ``OccupancyDomain``
(:mod:`swarm_envs.core.occupancy`), ``PolygonDomain`` (:mod:`swarm_envs.core.polygon`)
and the presets of :mod:`swarm_envs.core.domain_presets`.

Everything here is plain numpy and works on arrays of positions whose last axis is
the spatial dimension, so a batch ``(B, N, d)`` of swarms is handled like a single
``(N, d)`` swarm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Box", "BoxBounded", "CellGrid"]


def _as_bounds(low: ArrayLike, high: ArrayLike) -> tuple[NDArray, NDArray]:
    lo = np.atleast_1d(np.asarray(low, dtype=np.float64))
    hi = np.atleast_1d(np.asarray(high, dtype=np.float64))
    if lo.ndim != 1 or hi.ndim != 1 or lo.shape != hi.shape:
        raise ValueError(
            f"Box bounds must be 1-D of equal length, got low {lo.shape}, high {hi.shape}"
        )
    if not 1 <= lo.size <= 3:
        raise ValueError(f"Box dimension must be 1, 2 or 3, got {lo.size}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"Box bounds must be finite, got low={lo}, high={hi}")
    if np.any(hi <= lo):
        raise ValueError(f"Box needs high > low on every axis, got low={lo}, high={hi}")
    return lo, hi


def _fold(v: NDArray, lo: np.floating, length: np.floating, hi: np.floating) -> None:
    """Specular fold of ``v`` into [lo, hi] in place (see :meth:`Box.reflect`).

    In units of the period 2L: u = frac((v − lo) / 2L) ∈ [0, 1) and the folded
    coordinate is lo + L (1 − |2u − 1|). floor-based, since ``np.mod`` on floats is
    far slower than ``floor`` here.
    """
    one = v.dtype.type(1)
    v -= lo
    v *= one / (2 * length)
    frac = np.floor(v)
    v -= frac
    v *= 2
    v -= one
    np.abs(v, out=v)
    np.subtract(one, v, out=v)
    v *= length
    v += lo
    if lo + length != hi:  # round-off guard for bounds not exact in this dtype
        np.minimum(v, hi, out=v)


@dataclass(frozen=True)
class Box:
    """The domain Ω = (low, high) ⊂ R^d, d ∈ {1, 2, 3}, with reflecting walls.

    Args:
        low: Lower corner, one number per axis.
        high: Upper corner, one number per axis.

    Example:
        >>> box = Box.unit(2)
        >>> box.reflect(np.array([[1.3, -0.2]]))
        array([[0.7, 0.2]])
    """

    low: NDArray[np.float64]
    high: NDArray[np.float64]
    #: Boxes reflect by folding (:meth:`reflect`); other domains have
    #: ``is_box = False`` and reflect a path with ``reflect_segment(start, end)``.
    is_box: ClassVar[bool] = True

    def __init__(self, low: ArrayLike, high: ArrayLike) -> None:
        lo, hi = _as_bounds(low, high)
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    @classmethod
    def unit(cls, dim: int) -> Box:
        """The unit box (0, 1)^dim."""
        if dim not in (1, 2, 3):
            raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")
        return cls(np.zeros(dim), np.ones(dim))

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return int(self.low.size)

    @property
    def lengths(self) -> NDArray[np.float64]:
        """Side lengths high − low."""
        return self.high - self.low

    @property
    def volume(self) -> float:
        """Lebesgue measure of the box."""
        return float(np.prod(self.lengths))

    @property
    def center(self) -> NDArray[np.float64]:
        """Centre of the box."""
        return 0.5 * (self.low + self.high)

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Box)
            and np.array_equal(self.low, other.low)
            and np.array_equal(self.high, other.high)
        )

    def __hash__(self) -> int:
        return hash((tuple(self.low), tuple(self.high)))

    def __repr__(self) -> str:
        return f"Box(low={self.low.tolist()}, high={self.high.tolist()})"

    # ------------------------------------------------------------------ checks
    def check_points(self, x: ArrayLike, name: str = "positions") -> NDArray:
        """Return ``x`` as a float array of shape (..., d), or raise ``ValueError``."""
        arr = np.asarray(x)
        if arr.ndim == 0 or arr.shape[-1] != self.dim:
            raise ValueError(
                f"{name} must have last axis of length {self.dim}, got shape {arr.shape}"
            )
        if not np.issubdtype(arr.dtype, np.floating):
            arr = arr.astype(np.float64)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contain NaN or inf")
        return arr

    def contains(self, x: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point lies in the closed box [low, high]."""
        arr = np.asarray(x)
        lo = self.low.astype(arr.dtype)
        hi = self.high.astype(arr.dtype)
        return np.all((arr >= lo) & (arr <= hi), axis=-1)

    # -------------------------------------------------------------- reflection
    def reflect(self, x: NDArray, out: NDArray | None = None) -> NDArray:
        """Fold positions back into the box by specular reflection.

        Exact for any displacement: a straight step that crosses walls ``m`` times
        (on the same axis or different ones) ends where the specularly reflected
        path ends. On each axis the reflected coordinate is the unfolded one taken
        modulo ``2 L`` and mirrored on the upper half, so no loop over crossings is
        needed.

        Args:
            x: Positions (..., d), any float dtype.
            out: Optional array to write into (may be ``x`` itself).

        Returns:
            The reflected positions, inside ``[low, high]``.
        """
        if out is None:
            out = np.array(x, copy=True)
        elif out is not x:
            np.copyto(out, x)
        for view, lo, length, hi in self._axis_views(out):
            _fold(view, lo, length, hi)
        return out

    def _axis_views(self, x: NDArray):
        """(view, low, length, high) per axis, or once for the whole array if equal.

        Broadcasting a length-d vector against (..., d) makes numpy run its inner loop
        over d ≤ 3 elements, several times slower than scalar operations on the whole
        array or on a strided per-axis view.
        """
        dt = x.dtype.type
        if np.all(self.low == self.low[0]) and np.all(self.high == self.high[0]):
            yield x, dt(self.low[0]), dt(self.lengths[0]), dt(self.high[0])
            return
        for a in range(self.dim):
            yield x[..., a], dt(self.low[a]), dt(self.lengths[a]), dt(self.high[a])

    # ---------------------------------------------------------------- sampling
    def sample_uniform(
        self, rng: np.random.Generator, shape: Sequence[int] | int
    ) -> NDArray:
        """Uniform points in the box, of shape ``(*shape, d)``."""
        shape = (shape,) if isinstance(shape, int | np.integer) else tuple(shape)
        u = rng.random((*shape, self.dim))
        return self.low + u * self.lengths

    def sample_gaussian(
        self,
        rng: np.random.Generator,
        shape: Sequence[int] | int,
        mean: ArrayLike | None = None,
        std: float | ArrayLike = 0.1,
    ) -> NDArray:
        """Gaussian points truncated to the box (the paper's initial condition).

        Points are drawn from N(mean, std² I) conditioned on lying in the box, by
        vectorised rejection (each round redraws only the rejected points).

        Args:
            rng: Random generator.
            shape: Leading shape, e.g. ``(B, N)``.
            mean: Centre; the box centre by default.
            std: Standard deviation, scalar or one per axis.

        Returns:
            Positions of shape ``(*shape, d)``.
        """
        shape = (shape,) if isinstance(shape, int | np.integer) else tuple(shape)
        mu = (
            self.center
            if mean is None
            else np.broadcast_to(np.asarray(mean, dtype=np.float64), (self.dim,))
        )
        sd = np.broadcast_to(np.asarray(std, dtype=np.float64), (self.dim,))
        if np.any(~np.isfinite(sd)) or np.any(sd <= 0):
            raise ValueError(f"std must be positive and finite, got {std!r}")
        if not np.all(self.contains(mu)):
            raise ValueError(f"Gaussian mean {mu} lies outside {self}")
        x = rng.normal(mu, sd, size=(*shape, self.dim))
        bad = ~self.contains(x)
        for _ in range(1000):
            nbad = int(bad.sum())
            if nbad == 0:
                return x
            x[bad] = rng.normal(mu, sd, size=(nbad, self.dim))
            bad = ~self.contains(x)
        raise RuntimeError(
            "rejection sampling of the truncated Gaussian did not finish"
        )

    def grid(self, shape: int | Sequence[int]) -> CellGrid:
        """A regular cell grid over this box (``shape`` cells per axis)."""
        return CellGrid(self, shape)


@dataclass(frozen=True, eq=False)
class CellGrid:
    """A regular grid of cells over a box, for histograms and finite volumes.

    Cells are numbered in C order (last axis fastest), the same order as
    ``np.ravel`` of an array of shape ``self.shape``.

    Args:
        box: The domain.
        shape: Cells per axis; an int means the same number on every axis.
    """

    box: Box
    shape: tuple[int, ...] = field(default=())

    def __init__(self, box: Box, shape: int | Sequence[int]) -> None:
        if isinstance(shape, int | np.integer):
            shp = (int(shape),) * box.dim
        else:
            shp = tuple(int(s) for s in shape)
        if len(shp) != box.dim or any(s < 1 for s in shp):
            raise ValueError(
                f"grid shape must be {box.dim} positive integers, got {shape!r}"
            )
        object.__setattr__(self, "box", box)
        object.__setattr__(self, "shape", shp)

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, CellGrid)
            and self.box == other.box
            and self.shape == other.shape
        )

    def __hash__(self) -> int:
        return hash((self.box, self.shape))

    def __repr__(self) -> str:
        return f"CellGrid({self.box!r}, shape={self.shape})"

    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return self.box.dim

    @property
    def n_cells(self) -> int:
        """Total number of cells."""
        return int(np.prod(self.shape))

    @property
    def spacing(self) -> NDArray[np.float64]:
        """Cell widths per axis."""
        return self.box.lengths / np.asarray(self.shape)

    @property
    def cell_volume(self) -> float:
        """Volume of one cell."""
        return float(np.prod(self.spacing))

    def edges(self, axis: int) -> NDArray[np.float64]:
        """Cell edges along one axis (length ``shape[axis] + 1``)."""
        return np.linspace(
            self.box.low[axis], self.box.high[axis], self.shape[axis] + 1
        )

    def axis_centers(self, axis: int) -> NDArray[np.float64]:
        """Cell centres along one axis."""
        e = self.edges(axis)
        return 0.5 * (e[1:] + e[:-1])

    def centers(self) -> NDArray[np.float64]:
        """Centres of all cells, shape ``(n_cells, d)`` in C order."""
        axes = [self.axis_centers(a) for a in range(self.dim)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=-1)

    def cell_index(self, x: NDArray) -> NDArray[np.intp]:
        """Flat index of the cell holding each point (points outside go to the edge)."""
        dt = x.dtype.type if np.issubdtype(x.dtype, np.floating) else np.float64
        itype = np.int32 if self.n_cells < 2**31 else np.intp
        flat: NDArray | None = None
        for a, n in enumerate(self.shape):  # loop over axes (≤ 3), not agents
            t = np.multiply(x[..., a], dt(n / self.box.lengths[a]))
            if self.box.low[a] != 0:
                t -= dt(self.box.low[a] * n / self.box.lengths[a])
            np.clip(t, dt(0), dt(n - 1), out=t)
            i = t.astype(itype)
            if flat is None:
                flat = i
            else:
                flat *= itype(n)
                flat += i
        assert flat is not None
        return flat

    def counts(self, x: NDArray) -> NDArray[np.int64]:
        """Number of points per cell.

        Args:
            x: Positions ``(..., N, d)``; leading axes are independent swarms.

        Returns:
            Counts of shape ``(..., n_cells)``.
        """
        idx = self.cell_index(x)
        lead = idx.shape[:-1]
        n_sw = int(np.prod(lead)) if lead else 1
        flat = idx.reshape(n_sw, -1)
        flat = flat + (np.arange(n_sw, dtype=np.intp) * self.n_cells)[:, None]
        c = np.bincount(flat.ravel(), minlength=n_sw * self.n_cells)
        return c.reshape(*lead, self.n_cells)

    def fractions(self, x: NDArray) -> NDArray[np.float64]:
        """Fraction of points per cell, shape ``(..., n_cells)`` (rows sum to 1)."""
        c = self.counts(x)
        n = x.shape[-2]
        return c / float(n)

    def to_array(self, values: NDArray) -> NDArray:
        """Reshape a trailing ``n_cells`` axis into the grid's shape."""
        return np.asarray(values).reshape(*np.shape(values)[:-1], *self.shape)


class BoxBounded:
    """Base of the domains with walls: the bounding-box properties, read from ``box``.

    Subclasses (occupancy arrays, polygons) set ``self.box`` (the :class:`Box` they
    lie in) and provide the free-space methods (``contains``, ``reflect_segment``,
    sampling, ``grid``).
    """

    box: Box
    #: Only a :class:`Box` reflects by folding; these reflect along the path.
    is_box: ClassVar[bool] = False

    def _segment_arrays(
        self, start: ArrayLike, end: ArrayLike, out: NDArray | None
    ) -> tuple[NDArray, NDArray, NDArray]:
        """The arrays of ``reflect_segment``: ``out`` holding ``end``, and (m, d) rows.

        Returns:
            ``(out, s, e)``: ``out`` (a float copy of ``end`` if None), the starts
            ``s`` and the ends ``e`` as (m, d) rows (``e`` a view of ``out`` when it is
            contiguous; the caller copies it back otherwise).

        Raises:
            ValueError: ``start`` and ``end`` differ in shape or are not (..., d).
        """
        x0 = np.asarray(start)
        if out is None:
            out = np.array(end, copy=True, dtype=np.result_type(end, np.float32))
        elif out is not end:
            np.copyto(out, end)
        d = self.dim
        if x0.shape != out.shape or out.shape[-1] != d:
            raise ValueError(
                f"start and end must have the same shape (..., {d}), got "
                f"{x0.shape} and {out.shape}"
            )
        return out, x0.reshape(-1, d), out.reshape(-1, d)

    @property
    def bounding_box(self) -> Box:
        """The box the domain lies in."""
        return self.box

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return self.box.dim

    @property
    def low(self) -> NDArray[np.float64]:
        """Lower corner of the bounding box."""
        return self.box.low

    @property
    def high(self) -> NDArray[np.float64]:
        """Upper corner of the bounding box."""
        return self.box.high

    @property
    def lengths(self) -> NDArray[np.float64]:
        """Side lengths of the bounding box."""
        return self.box.lengths
