"""Fast ``rgb_array`` frames of a swarm over its field, in numpy alone.

The default ``rgb_array`` renderer of the coverage faces (docs/rendering.md).
matplotlib draws a frame in about 125 ms whatever N is (its figure, text and
artists), which caps ``gymnasium.wrappers.RecordVideo`` near 8 steps/s; this
renderer draws the same content as pixels in a few milliseconds at N = 3000,
so a video records near the env's own step speed. matplotlib stays the
renderer of ``human`` mode and of figures (:class:`~swarm_envs.render.SwarmRenderer`,
:func:`~swarm_envs.render.render_swarm`; ``render_backend="matplotlib"`` on
the faces for matplotlib ``rgb_array`` frames).

Why not a plotting or drawing library here: the frame is a few fancy-indexed
writes into a cached background (no figure, no text layout), which no
dependency makes cheaper; PIL's ``ImageDraw`` draws shapes one call at a time,
a Python loop over agents.

A frame (``size`` = (width, height), 720 × 400 by default) has two panels:

* left, the field: F on the free space as a viridis image (2-D; 3-D: averaged
  over the third axis, agents projected on the first two), walls and obstacles
  grey (every cell or polygon of the domain, from ``domain.contains`` at the
  pixel centres), active agents white and passive agents red (2 × 2 pixel
  dots), heading arrows (orange) when the dynamics have headings, sensing
  circles (yellow) around a few agents on request. In 1-D: μ_F as a dark curve,
  the swarm's histogram (64 bins) in light blue and a rug of positions below
  (active above, passive below);
* right, the distance to μ_F at each step so far (dark curve) with the sampling
  floor (red dashes); the step axis ends at ``max_steps``.

There is no text on raster frames (the caption is the matplotlib renderer's).
What does not change between frames (the field image, the walls, the panel
frames, the density curve) is drawn once into a background; each frame copies
it and writes the agents vectorised (no Python loop over agents).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.fields import ScalarField

__all__ = ["VIRIDIS", "GraphRasterRenderer", "RasterRenderer", "raster_swarm"]

# matplotlib's viridis at 17 evenly spaced points, interpolated linearly to 256
# entries (within 5/255 of matplotlib's table, checked in
# tests/test_render_raster.py): the matplotlib frames' look without matplotlib.
_VIRIDIS_17 = np.array(
    [
        (0.2670, 0.0049, 0.3294),
        (0.2823, 0.0950, 0.4173),
        (0.2788, 0.1755, 0.4834),
        (0.2590, 0.2515, 0.5247),
        (0.2297, 0.3224, 0.5457),
        (0.1994, 0.3876, 0.5546),
        (0.1727, 0.4488, 0.5579),
        (0.1490, 0.5081, 0.5572),
        (0.1276, 0.5669, 0.5506),
        (0.1206, 0.6258, 0.5335),
        (0.1579, 0.6838, 0.5017),
        (0.2461, 0.7389, 0.4520),
        (0.3692, 0.7889, 0.3829),
        (0.5160, 0.8312, 0.2943),
        (0.6785, 0.8637, 0.1895),
        (0.8456, 0.8873, 0.0997),
        (0.9932, 0.9062, 0.1439),
    ]
)
_t = np.linspace(0.0, 1.0, 256)
#: The viridis colour map as a (256, 3) uint8 table.
VIRIDIS: NDArray[np.uint8] = np.round(
    255 * np.stack([np.interp(_t, np.linspace(0, 1, 17), c) for c in _VIRIDIS_17.T], 1)
).astype(np.uint8)


def _rgb(hex_colour: str) -> NDArray[np.uint8]:
    h = hex_colour.lstrip("#")
    return np.array([int(h[i : i + 2], 16) for i in (0, 2, 4)], dtype=np.uint8)


ACTIVE = _rgb("#ffffff")
PASSIVE = _rgb("#e4572e")
HEADING = _rgb("#f79d26")
SENSING = _rgb("#ffd166")
WALL = _rgb("#595959")
PAPER = _rgb("#ffffff")
AXIS = _rgb("#404040")
CURVE = _rgb("#1b4965")
HIST = _rgb("#5fa8d3")
FLOOR = _rgb("#e4572e")

_MARGIN = 10
_ARROW_PX = 7  # heading arrow length in pixels
_SENSING_AGENTS = 8  # sensing circles around this many agents (evenly spaced)
_MAX_ARROWS = 400  # heading arrows on at most this many agents (every k-th): legible


def _segments(
    x0: NDArray, y0: NDArray, x1: NDArray, y1: NDArray
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Pixels of many line segments at once (DDA: one sample per pixel step).

    Args:
        x0: Start columns (pixels, floats).
        y0: Start rows.
        x1: End columns.
        y1: End rows (all four of one shape).

    Returns:
        Column and row indices of every sample of every segment, flat.
    """
    x0, y0 = np.ravel(x0), np.ravel(y0)
    dx, dy = np.ravel(x1) - x0, np.ravel(y1) - y0
    n = np.ceil(np.maximum(np.abs(dx), np.abs(dy))).astype(np.intp) + 1
    seg = np.repeat(np.arange(n.size), n)
    start = np.cumsum(n) - n
    t = (np.arange(seg.size) - start[seg]) / np.maximum(n - 1, 1)[seg]
    cols = np.rint(x0[seg] + t * dx[seg]).astype(np.intp)
    rows = np.rint(y0[seg] + t * dy[seg]).astype(np.intp)
    return cols, rows


class RasterRenderer:
    """Frames of a swarm over its field as H×W×3 uint8 arrays, numpy only.

    Args:
        field: The target field F (its box sets the panel's extent).
        domain: The free space if it is not the field's box: what lies outside
            it is drawn as wall.
        size: Frame size in pixels (width, height), each ≥ 64.
        render_mode: Only ``"rgb_array"`` (``human`` is the matplotlib
            :class:`~swarm_envs.render.SwarmRenderer`).
        fps: Kept for the faces' interface (frames are returned, not paced).

    Raises:
        ValueError: On another render mode or a size below 64 pixels.
    """

    render_mode = "rgb_array"

    def __init__(
        self,
        field: ScalarField,
        *,
        domain: Any = None,
        size: tuple[int, int] = (720, 400),
        render_mode: str = "rgb_array",
        fps: float = 30.0,
    ) -> None:
        if render_mode != "rgb_array":
            raise ValueError(
                f"the raster renderer draws render_mode 'rgb_array' only, got "
                f"{render_mode!r} (human mode: SwarmRenderer)"
            )
        if len(size) != 2 or min(int(size[0]), int(size[1])) < 64:
            raise ValueError(f"size must be (width, height) ≥ 64 pixels, got {size!r}")
        self.field = field
        self.domain = (
            None if domain is None or getattr(domain, "is_box", True) else domain
        )
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        self._background: NDArray[np.uint8] | None = None

    @property
    def field_rect(self) -> tuple[int, int, int, int]:
        """The field panel in the frame: (column, row, width, height) in pixels.

        A point (x₁, x₂) is drawn at column ``column + (x₁ − low₁)·width/L₁``,
        row ``row + (high₂ − x₂)·height/L₂`` (rounded down; a 2 × 2 dot from
        there).
        """
        if self._background is None:
            self._layout()
        return self._field_rect

    # ------------------------------------------------------------ layout
    def _layout(self) -> None:
        """Panel rectangles and the cached background (built at the first frame)."""
        w, h = self.size
        m = _MARGIN
        box = self.field.domain
        side = h - 2 * m  # the field panel is at most side × side pixels
        side = min(side, (w - 3 * m) * 5 // 9)
        if self.field.dim == 1:
            fw, fh = side, side
        else:
            lx, ly = (float(v) for v in box.lengths[:2])
            s = side / max(lx, ly)
            fw, fh = max(8, round(lx * s)), max(8, round(ly * s))
        self._field_rect = (m, m + (side - fh) // 2, fw, fh)  # x, y, width, height
        cx = m + side + m
        self._curve_rect = (cx + m, m + m, w - cx - 2 * m, h - 4 * m)
        bg = np.empty((h, w, 3), np.uint8)
        bg[:] = PAPER
        x, y, fw, fh = self._field_rect
        if self.field.dim == 1:
            self._layout_1d(bg)
        else:
            bg[y : y + fh, x : x + fw] = self._field_pixels(fw, fh)
        self._frame_rect(bg, self._field_rect)
        cxr, cyr, cw, ch = self._curve_rect
        bg[cyr + ch, cxr : cxr + cw] = AXIS  # step axis
        bg[cyr : cyr + ch + 1, cxr] = AXIS  # distance axis
        self._background = bg

    @staticmethod
    def _frame_rect(img: NDArray, rect: tuple[int, int, int, int]) -> None:
        x, y, w, h = rect
        img[y - 1, x - 1 : x + w + 1] = AXIS
        img[y + h, x - 1 : x + w + 1] = AXIS
        img[y - 1 : y + h + 1, x - 1] = AXIS
        img[y - 1 : y + h + 1, x + w] = AXIS

    def _pixel_centres(self, fw: int, fh: int) -> list[NDArray]:
        box = self.field.domain
        xs = box.low[0] + (np.arange(fw) + 0.5) * box.lengths[0] / fw
        ys = box.high[1] - (np.arange(fh) + 0.5) * box.lengths[1] / fh  # top row first
        return [xs, ys]

    def _field_pixels(self, fw: int, fh: int) -> NDArray[np.uint8]:
        """The field image of the panel (rows top to bottom), walls grey.

        F is evaluated at the free pixel centres only (a field need not be
        defined inside the walls).
        """
        xs, ys = self._pixel_centres(fw, fh)
        gy, gx = np.meshgrid(ys, xs, indexing="ij")  # (fh, fw)
        if self.field.dim == 2:
            pts = np.stack([gx, gy], -1)
            free = (
                np.ones(pts.shape[:-1], bool)
                if self.domain is None
                else np.asarray(self.domain.contains(pts), bool)
            )
            f = np.zeros(free.shape)
            f[free] = self.field.value(pts[free])
        else:  # 3-D: F averaged over the third axis, blocked where every slice is
            box = self.field.domain
            nz = 8
            zs = box.low[2] + (np.arange(nz) + 0.5) * box.lengths[2] / nz
            pts = np.stack(
                np.broadcast_arrays(gx[..., None], gy[..., None], zs), -1
            )  # (fh, fw, nz, 3)
            inside = (
                np.ones(pts.shape[:-1], bool)
                if self.domain is None
                else np.asarray(self.domain.contains(pts), bool)
            )
            vals = np.zeros(inside.shape)
            vals[inside] = self.field.value(pts[inside])
            n_in = inside.sum(-1)
            free = n_in > 0
            f = vals.sum(-1) / np.maximum(n_in, 1)
        f = np.asarray(f, np.float64)
        lo, hi = (float(f[free].min()), float(f[free].max())) if free.any() else (0, 1)
        idx = np.zeros(f.shape, np.intp)
        if hi > lo:
            idx = np.clip(((f - lo) / (hi - lo) * 255).round(), 0, 255).astype(np.intp)
        img = VIRIDIS[idx]
        img[~free] = WALL
        return img

    def _layout_1d(self, bg: NDArray[np.uint8]) -> None:
        """1-D: the density curve (cached) and the vertical scale of the histogram."""
        x, y, fw, fh = self._field_rect
        box = self.field.domain
        xs = box.low[0] + (np.arange(fw) + 0.5) * box.lengths[0] / fw
        free = (
            np.ones(fw, bool)
            if self.domain is None
            else np.asarray(self.domain.contains(xs[:, None]), bool)
        )
        dens = np.zeros(fw)
        dens[free] = self.field.density(xs[free][:, None])
        self._rug = int(0.12 * fh)  # rows below zero for the rug
        self._top = 1.6 * float(dens[free].max())  # the density at the panel's top
        self._zero_row = y + fh - self._rug  # the row of density 0
        self._px_per_unit = (fh - self._rug) / self._top
        panel = bg[y : y + fh, x : x + fw]
        panel[:, ~free] = WALL
        rows = self._zero_row - dens * self._px_per_unit
        c, r = _segments(
            np.arange(fw - 1) + x, rows[:-1], np.arange(1, fw) + x, rows[1:]
        )
        keep = (r >= y) & (r < y + fh)
        self._density_px = (r[keep], c[keep])
        self._hist_edges = np.linspace(box.low[0], box.high[0], 65)

    # -------------------------------------------------------------- draw
    def _to_pixels(self, x: NDArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Columns and rows of points (…, ≥ 2) in the field panel (float pixels)."""
        box = self.field.domain
        px, py, fw, fh = self._field_rect
        col = px + (x[..., 0] - box.low[0]) * (fw / box.lengths[0])
        row = py + (box.high[1] - x[..., 1]) * (fh / box.lengths[1])
        return col, row

    def _put(
        self,
        img: NDArray[np.uint8],
        cols: NDArray,
        rows: NDArray,
        colour: NDArray[np.uint8],
        rect: tuple[int, int, int, int] | None = None,
    ) -> None:
        """Set the pixels (cols, rows) that lie inside ``rect`` to ``colour``."""
        x, y, w, h = self._field_rect if rect is None else rect
        c = np.asarray(cols, np.intp).ravel()
        r = np.asarray(rows, np.intp).ravel()
        keep = (c >= x) & (c < x + w) & (r >= y) & (r < y + h)
        img[r[keep], c[keep]] = colour

    def draw(
        self,
        positions: ArrayLike,
        active: ArrayLike | None = None,
        *,
        distances: Sequence[float] | NDArray = (),
        floor: float | None = None,
        max_steps: int | None = None,
        headings: ArrayLike | None = None,
        sensing_radius: float | None = None,
        caption: str = "",
    ) -> NDArray[np.uint8]:
        """Draw one frame.

        Args:
            positions: Agent positions (N, d) in the field's domain.
            active: Active flags (N,); all active if omitted.
            distances: The distance to μ_F at each step so far.
            floor: The sampling floor (red dashes), if known.
            max_steps: Right end of the step axis.
            headings: Unit heading vectors (N, d) to draw as short arrows
                (2-D and 3-D: their first two components; on at most 400
                agents, every k-th, so that they stay legible), or None.
            sensing_radius: Draw circles of this radius (in domain units)
                around a few agents (every (N/8)-th), or None.
            caption: Ignored (no text on raster frames; kept for the faces'
                interface).

        Returns:
            An H×W×3 uint8 array (H, W = ``size[1]``, ``size[0]``).

        Raises:
            ValueError: If positions, flags or headings have the wrong shape.
        """
        del caption
        x = np.asarray(positions, dtype=np.float64)
        d = self.field.dim
        if x.ndim != 2 or x.shape[1] != d:
            raise ValueError(f"positions must have shape (N, {d}), got {x.shape}")
        act = np.ones(len(x), bool) if active is None else np.asarray(active, bool)
        if act.shape != (len(x),):
            raise ValueError(f"active must have shape ({len(x)},), got {act.shape}")
        if self._background is None:
            self._layout()
        assert self._background is not None
        img = self._background.copy()
        if d == 1:
            self._draw_1d(img, x[:, 0], act)
        else:
            col, row = self._to_pixels(x)
            if headings is not None:
                self._draw_headings(img, col, row, headings, len(x))
            if sensing_radius is not None and len(x):
                self._draw_sensing(img, col, row, float(sensing_radius))
            self._draw_dots(img, col, row, act)
        self._draw_curve(img, distances, floor, max_steps)
        return img

    def _draw_dots(
        self, img: NDArray[np.uint8], col: NDArray, row: NDArray, act: NDArray
    ) -> None:
        """2 × 2 dots, active white then passive red over them (flat indices).

        The dot's corner is kept inside the panel (an agent on the high wall
        is drawn one pixel in), so no point needs a bounds mask.
        """
        px, py, fw, fh = self._field_rect
        c = np.clip(np.floor(col).astype(np.intp), px, px + fw - 2)
        r = np.clip(np.floor(row).astype(np.intp), py, py + fh - 2)
        w = img.shape[1]
        base = r * w + c
        flat = img.reshape(-1, 3)
        offsets = np.array([0, 1, w, w + 1], dtype=np.intp)
        flat[(base[:, None] + offsets).ravel()] = ACTIVE
        if not act.all():
            flat[(base[~act][:, None] + offsets).ravel()] = PASSIVE

    def _draw_1d(self, img: NDArray[np.uint8], x: NDArray, act: NDArray) -> None:
        px, py, fw, _ = self._field_rect
        counts = np.histogram(x, bins=self._hist_edges)[0]
        width = np.diff(self._hist_edges)
        dens = counts / max(len(x), 1) / width  # (64,)
        tops = np.maximum(py, np.rint(self._zero_row - dens * self._px_per_unit))
        edges = px + (np.arange(65) * fw) // 64
        # One slice per bin (64 rectangles; a boolean mask of the panel costs 10×).
        for top, c0, c1 in zip(tops.astype(int).tolist(), edges[:-1], edges[1:]):
            if top < self._zero_row:
                img[top : self._zero_row, c0:c1] = HIST
        img[self._density_px] = CURVE
        box = self.field.domain
        col = np.floor(px + (x - box.low[0]) * (fw / box.lengths[0])).astype(np.intp)
        for flags, dy, colour in ((act, 0.3, CURVE), (~act, 0.7, PASSIVE)):
            r0 = self._zero_row + int(dy * self._rug)
            c = col[flags][:, None] + np.zeros(3, np.intp)
            r = r0 + np.arange(3)[None, :] + np.zeros_like(c)
            self._put(img, c, r, colour)

    def _draw_headings(
        self,
        img: NDArray[np.uint8],
        col: NDArray,
        row: NDArray,
        headings: ArrayLike,
        n: int,
    ) -> None:
        h = np.asarray(headings, dtype=np.float64)
        d = self.field.dim
        if h.shape != (n, d):
            raise ValueError(f"headings must have shape ({n}, {d}), got {h.shape}")
        k = max(1, -(-n // _MAX_ARROWS))
        ux, uy = h[::k, 0], -h[::k, 1]  # screen rows grow downwards
        c0, r0 = col[::k] + 0.5, row[::k] + 0.5  # from the dot's centre
        tip_c, tip_r = c0 + _ARROW_PX * ux, r0 + _ARROW_PX * uy
        # Shaft, and two barbs at ±150° from the heading, 3 px long.
        cs, sn = np.cos(np.deg2rad(150.0)), np.sin(np.deg2rad(150.0))
        bx1, by1 = ux * cs - uy * sn, ux * sn + uy * cs
        bx2, by2 = ux * cs + uy * sn, -ux * sn + uy * cs
        x0 = np.concatenate([c0, tip_c, tip_c])
        y0 = np.concatenate([r0, tip_r, tip_r])
        x1 = np.concatenate([tip_c, tip_c + 3 * bx1, tip_c + 3 * bx2])
        y1 = np.concatenate([tip_r, tip_r + 3 * by1, tip_r + 3 * by2])
        c, r = _segments(x0, y0, x1, y1)
        self._put(img, c, r, HEADING)

    def _draw_sensing(
        self, img: NDArray[np.uint8], col: NDArray, row: NDArray, radius: float
    ) -> None:
        if not np.isfinite(radius) or radius <= 0:
            return
        box = self.field.domain
        _, _, fw, _ = self._field_rect
        r_px = radius * fw / float(box.lengths[0])
        n = len(col)
        pick = np.unique(np.linspace(0, n - 1, min(n, _SENSING_AGENTS)).astype(int))
        m = int(max(16, min(2048, np.ceil(2 * np.pi * r_px * 1.5))))
        ang = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
        c = col[pick, None] + 0.5 + r_px * np.cos(ang)
        r = row[pick, None] + 0.5 + r_px * np.sin(ang)
        self._put(img, np.floor(c), np.floor(r), SENSING)

    def _draw_curve(
        self,
        img: NDArray[np.uint8],
        distances: Sequence[float] | NDArray,
        floor: float | None,
        max_steps: int | None,
    ) -> None:
        dist = np.asarray(distances, dtype=np.float64).ravel()
        x, y, w, h = self._curve_rect
        fl = floor if floor is not None and np.isfinite(floor) else None
        finite = dist[np.isfinite(dist)]
        top = max(float(finite.max()) if finite.size else 0.0, fl or 0.0, 1e-9) * 1.08
        right = max(int(max_steps) if max_steps else 0, dist.size - 1, 1)
        rect = (x + 1, y, w - 1, h)
        if fl is not None:
            floor_row = y + h - 1 - round(fl / top * (h - 1))
            cols = np.arange(x + 1, x + w)
            cols = cols[(cols - x) % 8 < 5]  # dashes
            self._put(img, cols, np.full(cols.size, floor_row), FLOOR, rect)
        if dist.size == 0:
            return
        dist = np.where(np.isfinite(dist), dist, 0.0)
        cx = x + 1 + np.arange(dist.size) * ((w - 2) / right)
        cy = y + h - 1 - dist / top * (h - 1)
        if dist.size == 1:
            self._put(img, np.rint(cx), np.rint(cy), CURVE, rect)
            return
        c, r = _segments(cx[:-1], cy[:-1], cx[1:], cy[1:])
        self._put(img, c, r, CURVE, rect)
        self._put(img, c, r + 1, CURVE, rect)  # 2 px thick

    # ---------------------------------------------------------- plumbing
    def draw_task(self, task: Any, swarm: int = 0) -> NDArray[np.uint8]:
        """Draw one swarm of a coverage task (headings and sensing if it has them).

        Headings are drawn when the task has a ``headings(swarm)`` method that
        returns an (N, d) array; sensing circles when ``task.sensing_radius`` is
        a number and ``task.config.render_sensing`` is true.
        """
        return self.draw(
            task.swarm.positions[swarm],
            task.swarm.active[swarm],
            distances=task.history[swarm],
            floor=task.floor,
            max_steps=task.max_steps,
            headings=task_headings(task, swarm),
            sensing_radius=task_sensing_radius(task),
        )

    def close(self) -> None:
        """Drop the cached background (rebuilt at the next frame); safe twice."""
        self._background = None


class GraphRasterRenderer:
    """Frames of a swarm on a graph as H×W×3 uint8 arrays, numpy only.

    The default ``rgb_array`` renderer of the graph coverage faces: edges in
    light grey, each node a disc coloured by f (viridis) whose radius grows with
    the square root of its share of the agents (1.5 pixels when empty, 9 at
    the most occupied node), as the matplotlib
    :class:`~swarm_envs.render.GraphRenderer` draws them (which stays the
    ``human`` renderer and ``render_backend="matplotlib"``). No text. The edges
    and the node colours are drawn once; a frame writes the discs by fancy
    indexing (no loop over nodes or agents).

    Args:
        graph: The graph (its node positions, or a spectral layout).
        values: f on the nodes (n,).
        size: Frame size (width, height), each ≥ 64 pixels.
        render_mode: Only ``"rgb_array"``.
        fps: Kept for the faces' interface.

    Raises:
        ValueError: On another render mode, a size below 64 pixels or values
            of the wrong shape.
    """

    render_mode = "rgb_array"
    _R_MAX = 9

    def __init__(
        self,
        graph: Any,
        values: ArrayLike,
        *,
        size: tuple[int, int] = (384, 320),
        render_mode: str = "rgb_array",
        fps: float = 10.0,
    ) -> None:
        from swarm_envs.render.graph import graph_layout

        if render_mode != "rgb_array":
            raise ValueError(
                f"the raster renderer draws render_mode 'rgb_array' only, got "
                f"{render_mode!r} (human mode: GraphRenderer)"
            )
        if len(size) != 2 or min(int(size[0]), int(size[1])) < 64:
            raise ValueError(f"size must be (width, height) ≥ 64 pixels, got {size!r}")
        v = np.asarray(values, dtype=np.float64)
        if v.shape != (graph.n_nodes,):
            raise ValueError(
                f"values must have shape ({graph.n_nodes},), got {v.shape}"
            )
        self.graph = graph
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        w, h = self.size
        pad = _MARGIN + self._R_MAX
        xy = graph_layout(graph)
        lo, hi = xy.min(0), xy.max(0)
        span = np.where(hi - lo > 0, hi - lo, 1.0)
        scale = min((w - 2 * pad) / span[0], (h - 2 * pad) / span[1])
        centre = np.array([w / 2, h / 2])
        px = centre + (xy - (lo + hi) / 2) * scale * np.array([1.0, -1.0])
        #: Node centres in the frame, (n, 2) as (column, row) pixels.
        self.node_pixels = np.rint(px).astype(np.intp)
        bg = np.empty((h, w, 3), np.uint8)
        bg[:] = PAPER
        coo = graph.adjacency.tocoo()
        upper = coo.row < coo.col
        a, b = coo.row[upper], coo.col[upper]
        c, r = _segments(px[a, 0], px[a, 1], px[b, 0], px[b, 1])
        keep = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        bg[r[keep], c[keep]] = _rgb("#c8c8c8")
        self._background = bg
        span_v = float(v.max() - v.min())
        idx = np.zeros(v.shape, np.intp) if span_v <= 0 else (v - v.min()) / span_v
        self._colours = VIRIDIS[
            np.clip(np.rint(np.asarray(idx) * 255), 0, 255).astype(np.intp)
        ]
        k = np.arange(-self._R_MAX, self._R_MAX + 1)
        dy, dx = np.meshgrid(k, k, indexing="ij")
        d = np.hypot(dx, dy).ravel()
        order = np.argsort(d, kind="stable")
        self._off = np.stack([dx.ravel()[order], dy.ravel()[order]], 1)
        self._off_r = d[order]

    def frame(self, counts: ArrayLike, title: str | None = None) -> NDArray[np.uint8]:
        """Draw one frame from the agents on each node (any non-negative numbers).

        Args:
            counts: Agents (or fractions) on each node, (n,).
            title: Ignored (no text on raster frames).

        Returns:
            An H×W×3 uint8 array.

        Raises:
            ValueError: If ``counts`` has the wrong shape.
        """
        del title
        n = self.graph.n_nodes
        cnt = np.asarray(counts, dtype=np.float64)
        if cnt.shape != (n,):
            raise ValueError(f"counts must have shape ({n},), got {cnt.shape}")
        top = float(cnt.max()) if n else 0.0
        share = cnt / top if top > 0 else np.zeros(n)
        # 1.5 px (a 3 × 3 plus) when empty, _R_MAX at the most occupied node.
        radius = 1.5 + np.sqrt(np.clip(share, 0.0, 1.0)) * (self._R_MAX - 1.5)
        # Offsets within each node's radius: the first m_i of the sorted offsets.
        m = np.searchsorted(self._off_r, radius, side="right")
        node = np.repeat(np.arange(n), m)
        start = np.cumsum(m) - m
        j = np.arange(node.size) - start[node]
        c = self.node_pixels[node, 0] + self._off[j, 0]
        r = self.node_pixels[node, 1] + self._off[j, 1]
        img = self._background.copy()
        h, w = img.shape[:2]
        keep = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        img[r[keep], c[keep]] = self._colours[node[keep]]
        return img

    def close(self) -> None:
        """Nothing to release (the background stays cached)."""


def task_headings(task: Any, swarm: int = 0) -> NDArray | None:
    """The task's heading vectors (N, d) of one swarm, if its dynamics have them."""
    fn = getattr(task, "headings", None)
    if not callable(fn):
        return None
    h = fn(swarm)
    return None if h is None else np.asarray(h)


def task_sensing_radius(task: Any) -> float | None:
    """The sensing radius to draw, if the task has one and its config asks for it."""
    radius = getattr(task, "sensing_radius", None)
    if not getattr(getattr(task, "config", None), "render_sensing", False):
        return None
    if isinstance(radius, bool) or not isinstance(radius, int | float | np.number):
        return None
    return float(radius)


def raster_swarm(
    field: ScalarField,
    positions: ArrayLike,
    active: ArrayLike | None = None,
    *,
    distances: Sequence[float] | NDArray = (),
    floor: float | None = None,
    domain: Any = None,
    size: tuple[int, int] = (720, 400),
) -> NDArray[np.uint8]:
    """One raster frame of a swarm over its field (see :class:`RasterRenderer`).

    Args:
        field: The target field.
        positions: Agent positions (N, d).
        active: Active flags (N,), all active if omitted.
        distances: Distances to μ_F so far, for the right-hand panel.
        floor: The sampling floor.
        domain: The free space, if not the field's box (walls drawn grey).
        size: Frame size in pixels (width, height).

    Returns:
        An H×W×3 uint8 image.
    """
    r = RasterRenderer(field, domain=domain, size=size)
    return r.draw(positions, active, distances=distances, floor=floor)
