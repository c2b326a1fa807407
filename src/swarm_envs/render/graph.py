"""Drawing a swarm on a graph: nodes coloured by f, sized by occupancy (matplotlib).

matplotlib is the optional extra ``render``; it is imported only when a frame is
drawn. Frames for ``render_mode="rgb_array"`` are drawn on an off-screen Agg canvas
(no pyplot state); ``"human"`` keeps one pyplot window per renderer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.graph import Graph
from swarm_envs.render.backend import import_matplotlib

__all__ = ["GraphRenderer", "convergence_figure", "graph_layout", "render_graph"]


def graph_layout(graph: Graph) -> NDArray[np.float64]:
    """2-D drawing coordinates of the nodes, (n, 2).

    The node positions when the graph has them (1-D positions are drawn on a line,
    3-D ones projected on the first two axes); otherwise a spectral layout from the
    Laplacian eigenvectors of the second and third smallest eigenvalues.
    """
    if graph.positions is not None:
        p = graph.positions
        if p.shape[1] == 1:
            return np.column_stack([p[:, 0], np.zeros(len(p))])
        return np.asarray(p[:, :2], dtype=np.float64)
    lap = graph.laplacian().toarray()
    if graph.n_nodes == 2:
        return np.array([[0.0, 0.0], [1.0, 0.0]])
    _, vecs = np.linalg.eigh(lap)
    return vecs[:, 1:3].copy()


def render_graph(
    graph: Graph,
    values: ArrayLike,
    counts: ArrayLike,
    title: str | None = None,
    ax: Any = None,
    layout: NDArray | None = None,
    size: float = 400.0,
) -> Any:
    """Draw the graph on a matplotlib axes: edges, nodes coloured by f, sized by count.

    Args:
        graph: The graph.
        values: f on the nodes (n,).
        counts: Agents on each node (n,) (any non-negative numbers, e.g. fractions).
        title: Axes title.
        ax: Axes to draw on; a new figure is made when None.
        layout: Node coordinates (n, 2); :func:`graph_layout` by default.
        size: Marker area (points²) of a node holding the most agents.

    Returns:
        The axes.
    """
    matplotlib = import_matplotlib()
    from matplotlib.collections import LineCollection

    if ax is None:
        from matplotlib.figure import Figure

        ax = Figure(figsize=(4.8, 4.0), dpi=80).add_subplot()
    xy = graph_layout(graph) if layout is None else np.asarray(layout)
    v = np.asarray(values, dtype=np.float64)
    c = np.asarray(counts, dtype=np.float64)
    coo = graph.adjacency.tocoo()
    upper = coo.row < coo.col
    segs = np.stack([xy[coo.row[upper]], xy[coo.col[upper]]], axis=1)
    ax.add_collection(
        LineCollection(list(segs), colors="0.75", linewidths=0.6, zorder=1)
    )
    peak = c.max() if c.size and c.max() > 0 else 1.0
    sizes = 6.0 + size * c / peak
    sc = ax.scatter(
        xy[:, 0],
        xy[:, 1],
        s=sizes,
        c=v,
        cmap=matplotlib.colormaps["viridis"],
        edgecolors="k",
        linewidths=0.3,
        zorder=2,
    )
    ax.figure.colorbar(sc, ax=ax, label="f(node)", fraction=0.046, pad=0.04)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    return ax


class GraphRenderer:
    """Renders frames of a graph env in ``"rgb_array"`` or ``"human"`` mode.

    Args:
        graph: The graph.
        values: f on the nodes.
        mode: ``"rgb_array"`` or ``"human"``.
        fps: Frames per second in ``"human"`` mode.
    """

    def __init__(self, graph: Graph, values: ArrayLike, mode: str, fps: float = 10.0):
        if mode not in ("rgb_array", "human"):
            raise ValueError(
                f"render mode must be 'rgb_array' or 'human', got {mode!r}"
            )
        self.graph = graph
        self.values = np.asarray(values, dtype=np.float64)
        self.mode = mode
        self.fps = fps
        self.layout = graph_layout(graph)
        self._fig: Any = None

    def frame(
        self, counts: ArrayLike, title: str | None = None
    ) -> NDArray[np.uint8] | None:
        """Draw one frame: an (H, W, 3) uint8 array, or None in ``"human"`` mode."""
        import_matplotlib()
        if self.mode == "rgb_array":
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=(4.8, 4.0), dpi=80)
            canvas = FigureCanvasAgg(fig)
            render_graph(
                self.graph, self.values, counts, title, fig.add_subplot(), self.layout
            )
            fig.tight_layout()
            canvas.draw()
            return np.asarray(canvas.buffer_rgba())[..., :3].copy()
        import matplotlib.pyplot as plt

        if self._fig is None or not plt.fignum_exists(self._fig.number):
            self._fig = plt.figure(figsize=(4.8, 4.0), dpi=100)
        self._fig.clf()
        render_graph(
            self.graph, self.values, counts, title, self._fig.add_subplot(), self.layout
        )
        self._fig.tight_layout()
        if _interactive_backend():
            plt.pause(1.0 / self.fps)
        else:
            self._fig.canvas.draw()
        return None

    def close(self) -> None:
        """Close the ``"human"`` window, if any."""
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None


def _interactive_backend() -> bool:
    import matplotlib

    backend = matplotlib.get_backend().lower()
    return not any(
        backend.startswith(b)
        for b in (
            "agg",
            "pdf",
            "ps",
            "svg",
            "cairo",
            "pgf",
            "template",
            "module://matplotlib_inline",
        )
    )


def convergence_figure(
    graph: Graph,
    values: ArrayLike,
    n_agents: int = 1000,
    r_max: float = 1.0,
    t_max: float = 400.0,
    n_points: int = 41,
    seed: int = 0,
) -> Any:
    """TV to f / Σf against time: the local law vs Metropolis–Hastings, one panel.

    Plots the exact mean fields (``expm_multiply``) of the diffusion law
    r = r_max · min f / f and of the Metropolis–Hastings walk with proposal rate
    r_max (same bound on every rate), a particle run of the law (exact jumps with
    the node rate table), all from one start node (node 0), and the TV sampling
    floor of ``n_agents`` agents.

    Args:
        graph: The graph.
        values: f on the nodes.
        n_agents: Particles of the law's run.
        r_max: Rate bound of both walks.
        t_max: Time span.
        n_points: Output times.
        seed: Seed of the particle run.

    Returns:
        A matplotlib ``Figure``.
    """
    import_matplotlib()
    from matplotlib.figure import Figure

    from swarm_envs.core.graph import GraphMeanField, GraphSwarm, node_values
    from swarm_envs.core.metrics import tv_floor

    f = node_values(graph, values)
    p = f / f.sum()
    rates = r_max * f.min() / f
    law = GraphMeanField.diffusion(graph, rates)
    mh = GraphMeanField.metropolis(graph, f, r_max)
    ts = np.linspace(0.0, t_max, n_points)
    p0 = np.zeros(graph.n_nodes)
    p0[0] = 1.0
    tv_law = 0.5 * np.abs(law.evolve(p0, ts) - p).sum(1)
    tv_mh = 0.5 * np.abs(mh.evolve(p0, ts) - p).sum(1)
    rng = np.random.default_rng(seed)
    swarm = GraphSwarm(graph, np.zeros(n_agents, dtype=np.intp))
    tv_particles = [0.5 * np.abs(swarm.fractions()[0] - p).sum()]
    for dt in np.diff(ts):
        swarm.step(rng, float(dt), node_rates=rates)
        tv_particles.append(0.5 * np.abs(swarm.fractions()[0] - p).sum())
    fig = Figure(figsize=(5.2, 3.4), dpi=90)
    ax = fig.add_subplot()
    ax.semilogy(
        ts, tv_law, label=f"law r = c/f, mean field (gap {law.spectral_gap():.3g})"
    )
    ax.semilogy(ts, tv_particles, ".", ms=4, label=f"law, {n_agents} agents")
    ax.semilogy(
        ts, tv_mh, "--", label=f"Metropolis–Hastings (gap {mh.spectral_gap():.3g})"
    )
    ax.axhline(
        tv_floor(p, n_agents),
        color="0.5",
        lw=0.8,
        ls=":",
        label=f"sampling floor, N = {n_agents}",
    )
    ax.set_xlabel(f"time (units of 1 / r_max, r_max = {r_max:g})")
    ax.set_ylabel("TV to f / Σf")
    ax.set_ylim(1e-3, 1.2)
    ax.set_title(f"{graph.name}: every rate ≤ r_max", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
