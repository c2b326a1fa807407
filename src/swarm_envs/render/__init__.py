"""All drawing: env frames, graph frames and the figures of the CLI and notebooks.

matplotlib (the ``render`` extra) is imported only when something is drawn, never at
``import swarm_envs``.

* :mod:`swarm_envs.render.swarm`: :class:`SwarmRenderer`, :func:`render_swarm`
  (box coverage frames);
* :mod:`swarm_envs.render.graph`: :class:`GraphRenderer`, :func:`render_graph`,
  :func:`convergence_figure` (graph coverage);
* :mod:`swarm_envs.render.plots`: :func:`density_snapshots` (the paper's Fig. 1),
  :func:`distance_curves` (benchmark curves).
"""

from swarm_envs.render.graph import (
    GraphRenderer,
    convergence_figure,
    graph_layout,
    render_graph,
)
from swarm_envs.render.plots import (
    density_snapshots,
    distance_curves,
    require_matplotlib,
)
from swarm_envs.render.swarm import SwarmRenderer, render_swarm

__all__ = [
    "GraphRenderer",
    "SwarmRenderer",
    "convergence_figure",
    "density_snapshots",
    "distance_curves",
    "graph_layout",
    "render_graph",
    "render_swarm",
    "require_matplotlib",
]
