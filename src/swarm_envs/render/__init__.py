"""All drawing: env frames, graph frames and the figures of the CLI and notebooks.

matplotlib (the ``render`` extra) is imported only when something is drawn, never at
``import swarm_envs``.

* :mod:`swarm_envs.render.raster`: :class:`RasterRenderer`, :func:`raster_swarm`,
  :class:`GraphRasterRenderer` (the ``rgb_array`` frames of the coverage and graph
  coverage faces in numpy, a few ms each; no matplotlib);
* :mod:`swarm_envs.render.swarm`: :class:`SwarmRenderer`, :func:`render_swarm`
  (coverage frames and figures with matplotlib; ``human`` mode),
  :func:`coverage_renderer` (which one a face uses);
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
from swarm_envs.render.raster import GraphRasterRenderer, RasterRenderer, raster_swarm
from swarm_envs.render.swarm import (
    RENDER_BACKENDS,
    SwarmRenderer,
    check_render_backend,
    coverage_renderer,
    render_swarm,
)

__all__ = [
    "RENDER_BACKENDS",
    "GraphRasterRenderer",
    "GraphRenderer",
    "RasterRenderer",
    "SwarmRenderer",
    "check_render_backend",
    "convergence_figure",
    "coverage_renderer",
    "density_snapshots",
    "distance_curves",
    "graph_layout",
    "raster_swarm",
    "render_graph",
    "render_swarm",
    "require_matplotlib",
]
