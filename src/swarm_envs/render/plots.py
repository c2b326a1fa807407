"""Figures: density snapshots next to the field (the paper's Fig. 1/2), distance curves.

matplotlib is imported inside each function (the ``render`` extra), so importing this
module costs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.fields import ScalarField

__all__ = ["density_snapshots", "distance_curves", "require_matplotlib"]


def require_matplotlib():
    """Import matplotlib with the Agg backend, or raise a clear error."""
    try:
        import matplotlib

        if matplotlib.get_backend().lower() not in (
            "agg",
            "module://matplotlib_inline.backend_inline",
        ):
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "plotting needs matplotlib: pip install 'swarm-envs[render]'"
        ) from e
    return plt


def density_snapshots(
    field: ScalarField,
    snapshots: Sequence[tuple[float, NDArray]],
    path: str | Path | None = None,
    bins: int = 32,
    title: str | None = None,
):
    """Histograms of agent positions at several times, next to the normalised field.

    Args:
        field: The field (1-D or 2-D).
        snapshots: (time, positions (N, d)) pairs, typically three.
        path: Where to save a PNG (optional).
        bins: Histogram cells per axis.
        title: Figure title.

    Returns:
        The matplotlib figure.
    """
    plt = require_matplotlib()
    n = len(snapshots) + 1
    cols = 2 if n == 4 else n
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False
    )
    axes = axes.ravel()
    box = field.domain
    grid = box.grid(bins)
    target = field.cell_masses(grid) / grid.cell_volume
    if field.dim == 1:
        xs = grid.axis_centers(0)
        top = 1.15 * max(
            target.max(),
            *(
                np.histogram(x[:, 0], grid.edges(0), density=True)[0].max()
                for _, x in snapshots
            ),
        )
        for ax, (t, x) in zip(axes, snapshots):
            ax.hist(
                x[:, 0],
                grid.edges(0),
                density=True,
                color="tab:blue",
                alpha=0.7,
                label="agents",
            )
            ax.plot(xs, target, "k--", label="μ_F")
            ax.set(title=f"t = {t:.3g}", xlabel="x", ylabel="density", ylim=(0, top))
            ax.legend(fontsize=8)
        ax = axes[len(snapshots)]
        ax.plot(xs, field.value(xs[:, None]), "k")
        ax.set(title=f"field F ({field.name})", xlabel="x", ylabel="F(x)")
    elif field.dim == 2:
        ext = (box.low[0], box.high[0], box.low[1], box.high[1])
        hists = [
            grid.to_array(grid.counts(x[None])[0] / len(x) / grid.cell_volume)
            for _, x in snapshots
        ]
        # Shared colour scale set by μ_F (early, concentrated snapshots saturate).
        vmax = 1.6 * target.max()
        for ax, (t, _), h in zip(axes, snapshots, hists):
            im = ax.imshow(
                h.T, origin="lower", extent=ext, vmin=0, vmax=vmax, cmap="viridis"
            )
            ax.set(title=f"agent density, t = {t:.3g}", xlabel="x₁", ylabel="x₂")
            fig.colorbar(im, ax=ax, fraction=0.046)
        ax = axes[len(snapshots)]
        im = ax.imshow(
            grid.to_array(target).T,
            origin="lower",
            extent=ext,
            vmin=0,
            vmax=vmax,
            cmap="viridis",
        )
        ax.set(title=f"μ_F = F / ∫F ({field.name})", xlabel="x₁", ylabel="x₂")
        fig.colorbar(im, ax=ax, fraction=0.046)
    else:
        raise ValueError("density_snapshots draws 1-D and 2-D fields only")
    for ax in axes[n:]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=90)
    return fig


def distance_curves(
    times: NDArray,
    curves: dict[str, NDArray],
    floor: float | None = None,
    path: str | Path | None = None,
    ylabel: str = "distance to μ_F",
    xlabel: str = "time",
    bands: dict[str, NDArray] | None = None,
):
    """Distance to μ_F over time per label, on a log axis, with the sampling floor.

    Args:
        times: Shared time axis.
        curves: label -> values (same length as ``times``).
        floor: Sampling floor, drawn as a dashed line.
        path: Where to save a PNG (optional).
        ylabel: y-axis label (say which metric).
        xlabel: x-axis label.
        bands: label -> standard deviations to shade around each curve.

    Returns:
        The matplotlib figure.
    """
    plt = require_matplotlib()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for label, vals in curves.items():
        (line,) = ax.plot(times, vals, label=label)
        if bands and label in bands:
            ax.fill_between(
                times,
                vals - bands[label],
                vals + bands[label],
                color=line.get_color(),
                alpha=0.2,
            )
    if floor is not None:
        ax.axhline(floor, color="k", ls="--", lw=1, label="sampling floor")
    ax.set(xlabel=xlabel, ylabel=ylabel, yscale="log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=90)
    return fig
