"""Drawing a swarm over its field with matplotlib (``human`` mode and figures).

The coverage faces' ``rgb_array`` frames are numpy raster frames by default
(:mod:`swarm_envs.render.raster`, a few ms each); this renderer draws them with
``render_backend="matplotlib"`` (labelled axes and a caption, ≈ 100 ms or more a
frame) and draws every ``human`` window. :func:`coverage_renderer` picks one.

matplotlib is the optional extra ``render``; it is imported only when a frame is drawn,
never at ``import swarm_envs``. ``rgb_array`` frames are drawn on an off-screen Agg
canvas (no pyplot state, so any number of renderers coexist); ``human`` keeps one
pyplot window per renderer and shows it when the backend is interactive.

A frame has two panels: the field with the agents on it, and the distance to μ_F so
far with the sampling floor. In 2-D the field is an image of F with active agents in
white and passive agents in red; in 3-D it is F averaged over the third axis with the
agents projected on the first two; in 1-D it is the target density μ_F, the swarm's
histogram and a rug of agent positions (active above, passive below).

Reuse from another env: build one :class:`SwarmRenderer` per env and call
:meth:`SwarmRenderer.draw` with the current positions, or call :func:`render_swarm`
for a one-off frame::

    from swarm_envs.render import render_swarm
    frame = render_swarm(field, positions, active, distances=[0.4, 0.3], floor=0.05)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.fields import ScalarField
from swarm_envs.render.backend import import_matplotlib

__all__ = [
    "RENDER_BACKENDS",
    "RENDER_MODES",
    "SwarmRenderer",
    "check_render_backend",
    "coverage_renderer",
    "render_swarm",
]

RENDER_MODES = ("human", "rgb_array")
#: The coverage renderers: numpy raster frames, matplotlib figures.
RENDER_BACKENDS = ("raster", "matplotlib")

# Backends that cannot show a window; "human" mode only draws there.
_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}

_ACTIVE_COLOR = "#ffffff"
_PASSIVE_COLOR = "#e4572e"


def _draw_walls(ax: Any, domain: Any, ext: tuple[float, ...]) -> None:
    """Grey walls and obstacles over the field image (2-D view of the domain)."""
    free = getattr(domain, "free", None)
    if free is not None:  # occupancy array: blocked cells (3-D: blocked in every slice)
        blocked = ~free if free.ndim == 2 else ~free.any(axis=2)
        rgba = np.zeros((*blocked.T.shape, 4))
        rgba[blocked.T] = (0.35, 0.35, 0.35, 1.0)
        ax.imshow(
            rgba, origin="lower", extent=ext, aspect="auto", interpolation="nearest"
        )
        return
    rings = getattr(domain, "rings", None)
    if rings is None:
        return
    from matplotlib.patches import Polygon

    outer, *holes = rings
    ax.add_patch(Polygon(outer, closed=True, fill=False, ec="0.35", lw=2.0))
    for h in holes:
        ax.add_patch(Polygon(h, closed=True, fc="0.35", ec="0.35", lw=1.0))


def _field_image(field: ScalarField, resolution: int) -> NDArray[np.float64]:
    """F on a regular grid over the first two axes (3-D: averaged over the third)."""
    box = field.domain
    axes = [
        np.linspace(lo, hi, resolution + 1)[:-1] + 0.5 * (hi - lo) / resolution
        for lo, hi in zip(box.low[:2], box.high[:2])
    ]
    if field.dim == 2:
        gx, gy = np.meshgrid(*axes, indexing="ij")
        return field.value(np.stack([gx, gy], axis=-1))
    n3 = 16
    z = np.linspace(box.low[2], box.high[2], n3 + 1)[:-1] + 0.5 * box.lengths[2] / n3
    gx, gy, gz = np.meshgrid(*axes, z, indexing="ij")
    return field.value(np.stack([gx, gy, gz], axis=-1)).mean(axis=-1)


class SwarmRenderer:
    """A reusable figure that draws a swarm over its field, one frame per call.

    Args:
        field: The target field F (its domain sets the axes).
        render_mode: ``"rgb_array"`` (frames returned as H×W×3 uint8 arrays) or
            ``"human"`` (drawn in a pyplot window; :meth:`draw` returns None).
        title: Text above the field panel.
        size: Frame size in pixels (width, height).
        fps: Frames per second in ``human`` mode (the pause after each frame).
        max_agents: At most this many agents are drawn (every k-th agent beyond).
        resolution: Pixels per axis of the field image (2-D, 3-D) or points of
            the density curve (1-D).
        domain: The free space if it is not the field's box: its walls and
            obstacles are drawn in grey (occupancy arrays cell by cell, polygons by
            their rings).

    Raises:
        ValueError: On an unknown render mode or a non-positive size.
        gymnasium.error.DependencyNotInstalled: If matplotlib is missing (raised
            at the first :meth:`draw`).
    """

    def __init__(
        self,
        field: ScalarField,
        render_mode: str = "rgb_array",
        *,
        title: str = "",
        size: tuple[int, int] = (720, 400),
        fps: float = 30.0,
        max_agents: int = 20_000,
        resolution: int = 160,
        domain: Any = None,
    ) -> None:
        if render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {list(RENDER_MODES)}, got {render_mode!r}"
            )
        if len(size) != 2 or min(size) < 16:
            raise ValueError(f"size must be (width, height) ≥ 16 pixels, got {size!r}")
        if max_agents < 1 or resolution < 2 or not fps > 0:
            raise ValueError("max_agents ≥ 1, resolution ≥ 2 and fps > 0 are required")
        self.field = field
        self.render_mode = render_mode
        self.title = title
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        self.max_agents = int(max_agents)
        self.resolution = int(resolution)
        self.domain = (
            None if domain is None or getattr(domain, "is_box", True) else domain
        )
        self._fig: Any = None
        self._artists: dict[str, Any] = {}

    # ------------------------------------------------------------- plumbing
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_fig"] = None  # figures do not pickle; rebuilt at the next draw
        state["_artists"] = {}
        return state

    def _build(self) -> None:
        mpl = import_matplotlib()
        dpi = 80
        figsize = (self.size[0] / dpi, self.size[1] / dpi)
        if self.render_mode == "human":
            import matplotlib.pyplot as plt

            fig = plt.figure(figsize=figsize, dpi=dpi)
            if mpl.get_backend().lower() not in _NON_INTERACTIVE:
                plt.show(block=False)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=figsize, dpi=dpi)
            FigureCanvasAgg(fig)
        grid = fig.add_gridspec(1, 2, width_ratios=(1.25, 1.0), wspace=0.3)
        ax_f = fig.add_subplot(grid[0])
        ax_d = fig.add_subplot(grid[1])
        fig.subplots_adjust(left=0.07, right=0.97, bottom=0.12, top=0.9)
        box = self.field.domain
        art: dict[str, Any] = {"ax_f": ax_f, "ax_d": ax_d}
        if self.field.dim == 1:
            xs = np.linspace(box.low[0], box.high[0], self.resolution)
            dens = self.field.density(xs[:, None])
            ax_f.plot(xs, dens, color="#1b4965", lw=1.5, label="μ_F")
            top = 1.6 * float(dens.max())
            edges = np.linspace(box.low[0], box.high[0], 65)
            art["edges"] = edges
            art["hist"] = ax_f.stairs(
                np.zeros(64), edges, color="#5fa8d3", lw=1.2, label="swarm"
            )
            art["active"] = ax_f.scatter([], [], s=4, c="#1b4965", lw=0)
            art["passive"] = ax_f.scatter([], [], s=4, c=_PASSIVE_COLOR, lw=0)
            art["top"] = top
            ax_f.set_xlim(box.low[0], box.high[0])
            ax_f.set_ylim(-0.12 * top, top)
            ax_f.set_xlabel("x")
            ax_f.legend(loc="upper right", fontsize=8, frameon=False)
        else:
            img = _field_image(self.field, self.resolution)
            ext = (box.low[0], box.high[0], box.low[1], box.high[1])
            ax_f.imshow(
                img.T, origin="lower", extent=ext, cmap="viridis", aspect="auto"
            )
            if self.domain is not None:
                _draw_walls(ax_f, self.domain, ext)
            art["active"] = ax_f.scatter([], [], s=3, c=_ACTIVE_COLOR, lw=0, alpha=0.8)
            art["passive"] = ax_f.scatter([], [], s=4, c=_PASSIVE_COLOR, lw=0)
            ax_f.set_xlim(box.low[0], box.high[0])
            ax_f.set_ylim(box.low[1], box.high[1])
            ax_f.set_xlabel("x₁")
            ax_f.set_ylabel("x₂" + (" (x₃ projected)" if self.field.dim == 3 else ""))
        art["title"] = ax_f.set_title(self.title, fontsize=9)
        (art["curve"],) = ax_d.plot([], [], color="#1b4965", lw=1.5, label="distance")
        art["floor"] = ax_d.axhline(
            0.0, color="#e4572e", ls="--", lw=1.0, label="sampling floor"
        )
        art["floor"].set_visible(False)
        ax_d.set_xlabel("step")
        ax_d.set_title("distance to μ_F", fontsize=9)
        ax_d.legend(loc="upper right", fontsize=8, frameon=False)
        self._fig = fig
        self._artists = art

    # ----------------------------------------------------------------- draw
    def draw(
        self,
        positions: ArrayLike,
        active: ArrayLike | None = None,
        *,
        distances: Sequence[float] | NDArray = (),
        floor: float | None = None,
        caption: str = "",
        max_steps: int | None = None,
    ) -> NDArray[np.uint8] | None:
        """Draw one frame.

        Args:
            positions: Agent positions (N, d) in the field's domain.
            active: Active flags (N,); all active if omitted.
            distances: The distance to μ_F at each step so far (drawn as a curve).
            floor: The sampling floor (a dashed line), if known.
            caption: Text shown above the field panel (after the title).
            max_steps: Right end of the distance panel's step axis.

        Returns:
            An H×W×3 uint8 array in ``rgb_array`` mode, None in ``human`` mode.

        Raises:
            ValueError: If positions or flags have the wrong shape.
        """
        x = np.asarray(positions, dtype=np.float64)
        d = self.field.dim
        if x.ndim != 2 or x.shape[1] != d:
            raise ValueError(f"positions must have shape (N, {d}), got {x.shape}")
        act = np.ones(len(x), bool) if active is None else np.asarray(active, bool)
        if act.shape != (len(x),):
            raise ValueError(f"active must have shape ({len(x)},), got {act.shape}")
        if self._fig is None:
            self._build()
        art = self._artists
        stride = max(1, -(-len(x) // self.max_agents))
        xs, acts = x[::stride], act[::stride]
        if d == 1:
            counts, _ = np.histogram(x[:, 0], bins=art["edges"])
            width = np.diff(art["edges"])
            art["hist"].set_data(counts / max(len(x), 1) / width)
            # Rug: active agents just below zero, passive ones further down.
            y_act = np.full(int(acts.sum()), -0.04 * art["top"])
            y_pas = np.full(int((~acts).sum()), -0.09 * art["top"])
            art["active"].set_offsets(np.column_stack([xs[acts, 0], y_act]))
            art["passive"].set_offsets(np.column_stack([xs[~acts, 0], y_pas]))
        else:
            art["active"].set_offsets(xs[acts, :2])
            art["passive"].set_offsets(xs[~acts, :2])
        text = self.title if not caption else f"{self.title}  {caption}".strip()
        art["title"].set_text(text)
        dist = np.asarray(distances, dtype=np.float64).ravel()
        steps = np.arange(dist.size)
        art["curve"].set_data(steps, dist)
        ax_d = art["ax_d"]
        right = max(int(max_steps) if max_steps else 0, dist.size - 1, 1)
        ax_d.set_xlim(0, right)
        top = max(float(np.nanmax(dist)) if dist.size else 0.0, floor or 0.0, 1e-9)
        ax_d.set_ylim(0, 1.08 * top)
        if floor is not None and np.isfinite(floor):
            art["floor"].set_ydata([floor, floor])
            art["floor"].set_visible(True)
        fig = self._fig
        if self.render_mode == "human":
            fig.canvas.draw_idle()
            mpl = import_matplotlib()
            if mpl.get_backend().lower() not in _NON_INTERACTIVE:
                import matplotlib.pyplot as plt

                plt.pause(1.0 / self.fps)
            else:
                fig.canvas.draw()
            return None
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()

    def draw_task(self, task: Any, swarm: int = 0) -> NDArray[np.uint8] | None:
        """Draw one swarm of a coverage task (its state, distances and caption)."""
        return self.draw(
            task.swarm.positions[swarm],
            task.swarm.active[swarm],
            distances=task.history[swarm],
            floor=task.floor,
            caption=task.caption(swarm),
            max_steps=task.max_steps,
        )

    def close(self) -> None:
        """Close the window (``human``) or drop the figure; safe to call twice."""
        if self._fig is not None and self.render_mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self._fig)
        self._fig = None
        self._artists = {}


def render_swarm(
    field: ScalarField,
    positions: ArrayLike,
    active: ArrayLike | None = None,
    *,
    distances: Sequence[float] | NDArray = (),
    floor: float | None = None,
    title: str = "",
    size: tuple[int, int] = (720, 400),
) -> NDArray[np.uint8]:
    """One off-screen frame of a swarm over its field (see :class:`SwarmRenderer`).

    Args:
        field: The target field.
        positions: Agent positions (N, d).
        active: Active flags (N,), all active if omitted.
        distances: Distances to μ_F so far, for the right-hand panel.
        floor: The sampling floor, drawn as a dashed line.
        title: Text above the field panel.
        size: Frame size in pixels (width, height).

    Returns:
        An H×W×3 uint8 image.
    """
    r = SwarmRenderer(field, "rgb_array", title=title, size=size)
    frame = r.draw(positions, active, distances=distances, floor=floor)
    r.close()
    assert frame is not None
    return frame


def check_render_backend(backend: Any, render_mode: str | None) -> str | None:
    """``backend`` if it is None or a renderer that draws ``render_mode``.

    Raises:
        ValueError: On an unknown backend, or ``"raster"`` with ``human`` mode.
    """
    if backend is None:
        return None
    if not isinstance(backend, str) or backend not in RENDER_BACKENDS:
        raise ValueError(
            f"render_backend must be one of {list(RENDER_BACKENDS)} or None, got "
            f"{backend!r}"
        )
    if backend == "raster" and render_mode == "human":
        raise ValueError(
            "render_backend='raster' draws rgb_array frames only; human mode is "
            "drawn by matplotlib (render_backend='matplotlib' or None)"
        )
    return backend


def coverage_renderer(
    task: Any, render_mode: str, fps: float, backend: str | None = None
) -> Any:
    """The renderer of a coverage task's frames.

    Args:
        task: A :class:`~swarm_envs.tasks.CoverageTask`.
        render_mode: ``"rgb_array"`` or ``"human"``.
        fps: Frames per second of ``human`` mode.
        backend: ``"raster"`` (the default for ``rgb_array``: numpy frames in a
            few ms, :class:`~swarm_envs.render.RasterRenderer`) or
            ``"matplotlib"`` (the default for ``human``, and labelled
            ``rgb_array`` frames at about 125 ms each: :class:`SwarmRenderer`).

    Returns:
        A renderer with ``draw_task(task, swarm)`` and ``close()``.

    Raises:
        ValueError: On an unknown backend or mode.
    """
    backend = check_render_backend(backend, render_mode)
    if backend is None:
        backend = "raster" if render_mode == "rgb_array" else "matplotlib"
    if backend == "raster":
        from swarm_envs.render.raster import RasterRenderer

        return RasterRenderer(task.field, domain=task.domain, fps=fps)
    return SwarmRenderer(
        task.field,
        render_mode,
        title=f"coverage: {task.field.name}, N = {task.n_agents}",
        fps=fps,
        domain=task.domain,
    )
