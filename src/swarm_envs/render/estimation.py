"""Frames of the field-estimation env: μ_F, the swarm's histogram, O and the estimate."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.render.backend import import_matplotlib

__all__ = ["estimation_frame"]


def estimation_frame(env: Any) -> NDArray[np.uint8]:
    """One frame on an off-screen Agg canvas (no pyplot state)."""
    import_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    grid, region = env.grid, env.cells.region
    x = env.positions
    hist = grid.fractions(x[None])[0] / grid.cell_volume
    if env.dim == 1:
        fig = Figure(figsize=(6.0, 3.2), dpi=80)
        canvas = FigureCanvasAgg(fig)  # becomes fig.canvas
        ax = fig.add_subplot(1, 1, 1)
        edges = grid.edges(0)
        ax.stairs(env.target / grid.cell_volume, edges, color="k", lw=1.5, label="μ_F")
        ax.stairs(hist, edges, color="tab:blue", alpha=0.6, label="swarm")
        if env.estimate is not None:
            est = env.estimate / grid.cell_volume
            ax.stairs(est, edges, color="tab:red", lw=1.5, label="estimate")
        ax.axvspan(
            region.low[0], region.high[0], color="tab:orange", alpha=0.15, label="O"
        )
        ax.set_xlim(env.domain.low[0], env.domain.high[0])
        ax.set_xlabel("x")
        ax.set_ylabel("density")
        ax.legend(loc="upper left", fontsize=7)
        ax.set_title(f"t = {env.time:.3f}", fontsize=9)
    else:
        panels = [("μ_F", env.target / grid.cell_volume), ("swarm", hist)]
        if env.estimate is not None:
            panels.append(("estimate", env.estimate / grid.cell_volume))
        fig = Figure(figsize=(2.4 * len(panels), 2.6), dpi=80)
        canvas = FigureCanvasAgg(fig)  # becomes fig.canvas
        vmax = float(max(p.max() for _, p in panels))
        ext = (
            env.domain.low[0],
            env.domain.high[0],
            env.domain.low[1],
            env.domain.high[1],
        )
        for i, (name, dens) in enumerate(panels):
            ax = fig.add_subplot(1, len(panels), i + 1)
            img = grid.to_array(dens)
            if env.dim == 3:  # mean over the last axis
                img = img.mean(-1)
            ax.imshow(
                img.T, origin="lower", extent=ext, vmin=0, vmax=vmax, cmap="viridis"
            )
            ax.add_patch(
                Rectangle(
                    (region.low[0], region.low[1]),
                    region.lengths[0],
                    region.lengths[1],
                    fill=False,
                    color="tab:orange",
                    lw=1.5,
                )
            )
            ax.set_title(f"{name}, t = {env.time:.3f}" if i == 1 else name, fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
