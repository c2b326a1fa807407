"""The simulator core: numpy and scipy only, no gymnasium or pettingzoo imports.

Fields and domains → swarm step → metrics → mean field. Everything above (policies,
envs, wrappers) is built on these pieces.
"""

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.domain_presets import (
    DOMAIN_PRESETS,
    as_domain,
    domain_for_field,
    maze_domain,
    obstacles_domain,
    rooms_domain,
)
from swarm_envs.core.fields import (
    FieldTable,
    GriddedField,
    ScalarField,
    as_field,
    case1_field,
    case2_field,
    constant_field,
    gaussian_mixture_field,
    preset_names,
    quadratic_field,
    sin_field,
)
from swarm_envs.core.free_grid import FreeCellGrid
from swarm_envs.core.mean_field import MeanField
from swarm_envs.core.metrics import METRICS, CoverageMetric, cell_distance, tv_floor
from swarm_envs.core.occupancy import OccupancyDomain
from swarm_envs.core.polygon import PolygonDomain
from swarm_envs.core.swarm import Swarm

__all__ = [
    "DOMAIN_PRESETS",
    "METRICS",
    "Box",
    "CellGrid",
    "CoverageMetric",
    "FieldTable",
    "FreeCellGrid",
    "GriddedField",
    "MeanField",
    "OccupancyDomain",
    "PolygonDomain",
    "ScalarField",
    "Swarm",
    "as_domain",
    "as_field",
    "case1_field",
    "case2_field",
    "cell_distance",
    "constant_field",
    "domain_for_field",
    "gaussian_mixture_field",
    "maze_domain",
    "obstacles_domain",
    "preset_names",
    "quadratic_field",
    "rooms_domain",
    "sin_field",
    "tv_floor",
]
