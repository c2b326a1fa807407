"""Cell grids over domains with walls: each cell knows the volume of its free part.

A :class:`FreeCellGrid` is a :class:`~swarm_envs.core.domain.CellGrid` over a domain's
bounding box, plus, for every cell, the fraction of it that lies in the free space and,
for every face between two neighbouring cells, the fraction of the face that is open
(free on both sides). Metrics use the free volumes for μ_F of partly blocked cells; the
mean field uses both (cut-cell finite volumes with zero flux across obstacle faces).

The fractions come from an occupancy array (exact, by separable overlap of the two
grids); polygon domains pass a fine rasterisation of themselves.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from swarm_envs.core.domain import Box, CellGrid

__all__ = [
    "FreeCellGrid",
    "describe_pieces",
    "free_fractions",
    "overlap_matrix",
]


def overlap_matrix(coarse: NDArray, fine: NDArray) -> NDArray[np.float64]:
    """Fraction of each coarse interval covered by each fine interval.

    Args:
        coarse: Edges of the coarse intervals (G + 1,), ascending.
        fine: Edges of the fine intervals (S + 1,), ascending, same span.

    Returns:
        W of shape (G, S) with W[i, k] = |coarse_i ∩ fine_k| / |coarse_i|.
    """
    lo = np.maximum(coarse[:-1, None], fine[None, :-1])
    hi = np.minimum(coarse[1:, None], fine[None, 1:])
    return np.clip(hi - lo, 0.0, None) / np.diff(coarse)[:, None]


def _apply_axes(arr: NDArray, mats: Sequence[NDArray | None]) -> NDArray:
    """Contract each axis of ``arr`` with its matrix (None: keep the axis)."""
    out = arr
    for a, w in enumerate(mats):
        if w is not None:
            out = np.moveaxis(np.tensordot(w, out, axes=([1], [a])), 0, a)
    return out


def free_fractions(
    free: NDArray[np.bool_], box: Box, shape: Sequence[int]
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """Free volume and open face fractions of a cell grid over an occupancy array.

    Both are exact for the piecewise-constant free space of the occupancy array.

    Args:
        free: Occupancy (True = free) over ``box``, first axis x.
        box: The box both grids cover.
        shape: Cells per axis of the coarse grid.

    Returns:
        ``(volume, faces)``: volume fractions of shape ``shape``, and per axis the open
        fraction of the interior faces, shape ``shape`` with that axis one shorter.
    """
    d = free.ndim
    occ_edges = [
        np.linspace(box.low[a], box.high[a], free.shape[a] + 1) for a in range(d)
    ]
    grid_edges = [np.linspace(box.low[a], box.high[a], shape[a] + 1) for a in range(d)]
    mats = [overlap_matrix(grid_edges[a], occ_edges[a]) for a in range(d)]
    volume = _apply_axes(free.astype(np.float64), mats)
    faces = []
    for a in range(d):
        n_occ = free.shape[a]
        # Position of each interior grid face in occupancy-cell units along axis a.
        u = (grid_edges[a][1:-1] - box.low[a]) / box.lengths[a] * n_occ
        k = np.rint(u).astype(np.intp)
        on_edge = np.abs(u - k) < 1e-9 * n_occ
        below = np.where(on_edge, k - 1, np.floor(u).astype(np.intp))
        above = np.where(on_edge, k, np.floor(u).astype(np.intp))
        below = np.clip(below, 0, n_occ - 1)
        above = np.clip(above, 0, n_occ - 1)
        slab = np.take(free, below, axis=a) & np.take(free, above, axis=a)
        others = [None if b == a else mats[b] for b in range(d)]
        faces.append(np.clip(_apply_axes(slab.astype(np.float64), others), 0.0, 1.0))
    return np.clip(volume, 0.0, 1.0), faces


def describe_pieces(
    labels: NDArray[np.intp], n_pieces: int, box: Box, limit: int = 6
) -> str:
    """Human-readable list of the connected pieces of a labelled occupancy array.

    Each piece is named by its size (cells and share of the free volume), its bounding
    box and a point inside it, largest first.
    """
    sizes = np.bincount(labels.ravel(), minlength=n_pieces + 1)[1:]
    order = np.argsort(-sizes)
    h = box.lengths / np.asarray(labels.shape)
    slices = ndimage.find_objects(labels)
    parts = []
    for rank, j in enumerate(order[:limit]):
        sl = slices[j]
        lo = box.low + np.array([s.start for s in sl]) * h
        hi = box.low + np.array([s.stop for s in sl]) * h
        cell = np.argwhere(labels == j + 1)[0]
        point = box.low + (cell + 0.5) * h
        parts.append(
            f"piece {rank + 1}: {int(sizes[j])} cells "
            f"({100 * sizes[j] / sizes.sum():.1f} % of the free space) in "
            f"[{np.round(lo, 4).tolist()}, {np.round(hi, 4).tolist()}], "
            f"e.g. x = {np.round(point, 4).tolist()}"
        )
    if n_pieces > limit:
        parts.append(f"… and {n_pieces - limit} more")
    return "; ".join(parts)


class FreeCellGrid(CellGrid):
    """A regular cell grid over a domain's bounding box that knows the free space.

    Cells are numbered as in :class:`CellGrid` (C order). Cells with no free volume
    carry zero target mass and are never occupied by agents.

    Args:
        domain: A domain with walls (e.g. an occupancy or polygon domain); it
            provides ``bounding_box`` and ``free_fractions(shape)``.
        shape: Cells per axis; an int means the same number on every axis.

    Attributes:
        domain: The domain.
        volume_fraction: Free fraction of each cell, flat (n_cells,).
        face_fraction: Per axis, the open fraction of each interior face, shape
            ``shape`` with that axis one shorter.
        free: Cells with a positive free volume, flat bool (n_cells,).
    """

    domain: Any
    volume_fraction: NDArray[np.float64]
    face_fraction: list[NDArray[np.float64]]
    free: NDArray[np.bool_]

    def __init__(self, domain: Any, shape: int | Sequence[int]) -> None:
        super().__init__(domain.bounding_box, shape)
        vol, faces = domain.free_fractions(self.shape)
        vol = vol.ravel()
        vol[vol < 1e-12] = 0.0
        for f in faces:
            f[f < 1e-12] = 0.0
        for arr in (vol, *faces):
            arr.setflags(write=False)
        free = vol > 0
        free.setflags(write=False)
        object.__setattr__(self, "domain", domain)
        object.__setattr__(self, "volume_fraction", vol)
        object.__setattr__(self, "face_fraction", faces)
        object.__setattr__(self, "free", free)
        # μ_F cell masses per field (see metrics.free_cell_masses), computed once.
        object.__setattr__(self, "mass_cache", weakref.WeakKeyDictionary())

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, FreeCellGrid)
            and self.domain == other.domain
            and self.shape == other.shape
        )

    def __hash__(self) -> int:
        return hash((self.domain, self.shape))

    def __repr__(self) -> str:
        return f"FreeCellGrid({self.domain!r}, shape={self.shape})"

    def __reduce__(self) -> tuple[type, tuple[Any, tuple[int, ...]]]:
        return (FreeCellGrid, (self.domain, self.shape))

    @property
    def free_volume(self) -> NDArray[np.float64]:
        """Free volume of each cell (n_cells,), in the domain's units."""
        return self.volume_fraction * self.cell_volume

    @property
    def free_cells(self) -> NDArray[np.intp]:
        """Flat indices of the cells with a positive free volume."""
        return np.flatnonzero(self.free)

    def pieces(self) -> tuple[int, NDArray[np.intp]]:
        """Connected pieces of the free cells, joined through open faces.

        Returns:
            ``(n_pieces, labels)`` with labels (n_cells,) in 1..n_pieces on free
            cells and 0 on blocked ones.
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = self.n_cells
        idx = np.arange(n).reshape(self.shape)
        rows, cols = [], []
        for a, f in enumerate(self.face_fraction):
            lo = np.take(idx, np.arange(self.shape[a] - 1), axis=a).ravel()
            hi = np.take(idx, np.arange(1, self.shape[a]), axis=a).ravel()
            open_ = f.ravel() > 0
            rows.append(lo[open_])
            cols.append(hi[open_])
        r = np.concatenate(rows) if rows else np.zeros(0, np.intp)
        c = np.concatenate(cols) if cols else np.zeros(0, np.intp)
        adj = coo_matrix((np.ones(r.size), (r, c)), shape=(n, n))
        _, lab = connected_components(adj, directed=False)
        labels = np.zeros(n, dtype=np.intp)
        free_idx = self.free_cells
        _, inv = np.unique(lab[free_idx], return_inverse=True)
        labels[free_idx] = inv + 1
        return int(inv.max() + 1 if inv.size else 0), labels

    def check_connected(self) -> None:
        """Raise ``ValueError`` if the free cells form several pieces on this grid."""
        n, labels = self.pieces()
        if n > 1:
            desc = describe_pieces(labels.reshape(self.shape), n, self.box)
            raise ValueError(
                f"the free cells of {self!r} form {n} disconnected pieces ({desc}); "
                "a finer grid resolves the passages between them"
            )
