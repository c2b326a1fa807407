"""Preset domains (two rooms and a door, seeded obstacles, a seeded maze); as_domain.

:func:`as_domain` turns any accepted ``domain=`` value into a domain object. All presets are occupancy arrays over a box (see :mod:`swarm_envs.core.occupancy`), so
their walls are exactly the faces of blocked cells and their reflection is exact.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from swarm_envs.core.domain import Box
from swarm_envs.core.occupancy import OccupancyDomain
from swarm_envs.core.polygon import PolygonDomain
from swarm_envs.core.validate import ArgumentTypeError, check_float, check_int

__all__ = [
    "DOMAIN_PRESETS",
    "Domain",
    "as_domain",
    "domain_for_field",
    "maze_domain",
    "obstacles_domain",
    "rooms_domain",
]

#: Anything a swarm can live in.
Domain = Box | OccupancyDomain | PolygonDomain


def _box(dim: int, low: ArrayLike | None, high: ArrayLike | None) -> Box:
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3 for this preset, got {dim!r}")
    return Box(
        np.zeros(dim) if low is None else low, np.ones(dim) if high is None else high
    )


def _check_resolution(resolution: int) -> int:
    return check_int("resolution", resolution, 8, 1024)


def _check_fraction(name: str, value: Any, high: float) -> float:
    """A number in (0, high) (the door's width, a disc's radius)."""
    v = check_float(name, value)
    if not v < high:
        raise ValueError(f"{name} must be in (0, {high:g}), got {value!r}")
    return v


def rooms_domain(
    door_width: float = 0.2,
    resolution: int = 64,
    wall_cells: int = 2,
    dim: int = 2,
    low: ArrayLike | None = None,
    high: ArrayLike | None = None,
) -> OccupancyDomain:
    """Two rooms side by side, split by a wall at mid-x with one centred door.

    Args:
        door_width: Width of the door (in 3-D: side of a square door), as a
            fraction of the box's side across the door; rounded to whole cells (the
            domain's ``meta["door_width"]`` holds the value used).
        resolution: Cells per axis of the occupancy array.
        wall_cells: Thickness of the wall in cells.
        dim: 2 or 3.
        low: Lower corner of the box (default 0).
        high: Upper corner (default 1).

    Raises:
        ValueError: If the door is less than one cell or wider than the wall.
    """
    box = _box(dim, low, high)
    n = _check_resolution(resolution)
    wall_cells = check_int("wall_cells", wall_cells, 1, n // 4)
    door_width = _check_fraction("door_width", door_width, 1.0)
    k = round(float(door_width) * n)
    if k < 1:
        raise ValueError(
            f"door_width {door_width} is below one cell at resolution {n} "
            f"(1/{n} = {1 / n:.4g}); use a finer resolution"
        )
    free = np.ones((n,) * dim, dtype=bool)
    w0 = n // 2 - wall_cells // 2
    free[w0 : w0 + wall_cells] = False
    d0 = (n - k) // 2
    door = (slice(w0, w0 + wall_cells),) + (slice(d0, d0 + k),) * (dim - 1)
    free[door] = True
    dom = OccupancyDomain(free, box.low, box.high, name=f"rooms(door={k / n:.4g})")
    dom.meta.update(preset="rooms", door_width=k / n, door_cells=k, resolution=n)
    return dom


def obstacles_domain(
    n_obstacles: int = 8,
    radius: float = 0.08,
    seed: int = 0,
    resolution: int = 64,
    dim: int = 2,
    low: ArrayLike | None = None,
    high: ArrayLike | None = None,
) -> OccupancyDomain:
    """A box with seeded disc (3-D: ball) obstacles, rasterised on an occupancy array.

    Centres are drawn uniformly in the box; a disc that would split the free space in
    two, or cover the box centre, is redrawn (at most 100 tries per disc), so the same
    seed always gives the same connected domain.

    Args:
        n_obstacles: Number of discs.
        radius: Disc radius as a fraction of the box's shortest side.
        seed: Seed of the centres.
        resolution: Cells per axis; a cell is blocked if its centre is in a disc.
        dim: 2 or 3.
        low: Lower corner of the box (default 0).
        high: Upper corner (default 1).
    """
    box = _box(dim, low, high)
    n = _check_resolution(resolution)
    n_obstacles = check_int("n_obstacles", n_obstacles, 0, 1000)
    radius = _check_fraction("radius", radius, 0.5)
    seed = check_int("seed", seed, 0)
    rng = np.random.default_rng(seed)
    axes = [(np.arange(n) + 0.5) / n for _ in range(dim)]
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1)  # unit coordinates
    free = np.ones((n,) * dim, dtype=bool)
    mid = (n // 2,) * dim
    placed = 0
    for _ in range(100 * max(1, n_obstacles)):
        if placed == n_obstacles:
            break
        c = rng.random(dim)
        disc = ((mesh - c) ** 2).sum(-1) < radius**2
        trial = free & ~disc
        if not trial[mid] or not trial.any():
            continue
        if ndimage.label(trial)[1] != 1:
            continue
        free = trial
        placed += 1
    if placed < n_obstacles:
        raise ValueError(
            f"could place only {placed} of {n_obstacles} discs of radius {radius} "
            "without splitting the free space; use fewer or smaller discs"
        )
    dom = OccupancyDomain(
        free,
        box.low,
        box.high,
        name=f"obstacles({n_obstacles}, r={radius}, seed={seed})",
    )
    dom.meta.update(
        preset="obstacles",
        n_obstacles=n_obstacles,
        radius=radius,
        seed=seed,
        resolution=n,
    )
    return dom


def maze_domain(
    cells: int = 6,
    seed: int = 0,
    cell_pixels: int = 8,
    low: ArrayLike | None = None,
    high: ArrayLike | None = None,
) -> OccupancyDomain:
    """A seeded perfect maze (one path between any two points) on ``cells²`` rooms.

    Generated by a randomised depth-first search (recursive backtracker). Walls are
    one occupancy cell thick; corridors are ``cell_pixels − 1`` cells wide.

    Args:
        cells: Maze rooms per axis (≥ 2).
        seed: Seed of the maze.
        cell_pixels: Occupancy cells per maze room and axis (≥ 3).
        low: Lower corner of the box (default 0).
        high: Upper corner (default 1).
    """
    box = _box(2, low, high)
    cells = check_int("cells", cells, 2, 64)
    cell_pixels = check_int("cell_pixels", cell_pixels, 3, 64)
    seed = check_int("seed", seed, 0)
    rng = np.random.default_rng(seed)
    # open_x[i, j]: passage between rooms (i, j) and (i + 1, j); open_y likewise.
    open_x = np.zeros((cells - 1, cells), dtype=bool)
    open_y = np.zeros((cells, cells - 1), dtype=bool)
    seen = np.zeros((cells, cells), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    while stack:  # the generator's own loop, over maze rooms (setup only)
        i, j = stack[-1]
        nbrs = [
            (a, b)
            for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
            if 0 <= a < cells and 0 <= b < cells and not seen[a, b]
        ]
        if not nbrs:
            stack.pop()
            continue
        a, b = nbrs[int(rng.integers(len(nbrs)))]
        if a != i:
            open_x[min(a, i), j] = True
        else:
            open_y[i, min(b, j)] = True
        seen[a, b] = True
        stack.append((a, b))
    k = cell_pixels
    n = cells * k
    free = np.ones((n, n), dtype=bool)
    for i in range(1, cells):  # wall posts and closed walls (setup only)
        free[i * k, k::k] = False  # wall posts (none on the box's faces)
        for j in range(cells):
            if not open_x[i - 1, j]:
                free[i * k, j * k : (j + 1) * k] = False
    for j in range(1, cells):
        free[k::k, j * k] = False
        for i in range(cells):
            if not open_y[i, j - 1]:
                free[i * k : (i + 1) * k, j * k] = False
    dom = OccupancyDomain(free, box.low, box.high, name=f"maze({cells}, seed={seed})")
    dom.meta.update(preset="maze", cells=cells, seed=seed, cell_pixels=k)
    return dom


#: The named presets: each takes its own keyword parameters (and ``low``/``high``).
DOMAIN_PRESETS: dict[str, Callable[..., OccupancyDomain]] = {
    "rooms": rooms_domain,
    "obstacles": obstacles_domain,
    "maze": maze_domain,
}


def as_domain(
    spec: Any,
    box: Box | None = None,
    **kwargs: Any,
) -> Domain:
    """Turn a ``domain=`` value into a domain.

    Args:
        spec: A ``Box``, ``OccupancyDomain`` or ``PolygonDomain`` (returned as is);
            None (the ``box``); a boolean occupancy array over ``box`` (True = free,
            first axis x); a preset name (``"rooms"``, ``"obstacles"``, ``"maze"``;
            ``kwargs`` go to it); a sequence of polygons ``[outer, hole, ...]`` or a
            dict ``{"outer": ..., "holes": [...]}`` (2-D).
        box: The box an occupancy array or preset covers (default the unit box of
            the array's dimension, or the unit square).
        **kwargs: Preset parameters (e.g. ``door_width=0.1``).

    Raises:
        ValueError: On an unknown preset name or unusable value.
        TypeError: On a value of an unsupported type.
    """
    if spec is None:
        if box is None:
            raise ValueError("domain=None needs a box")
        return box
    if isinstance(spec, Box | OccupancyDomain | PolygonDomain):
        if kwargs:
            raise ValueError(f"preset parameters {sorted(kwargs)} need a preset name")
        return spec
    if isinstance(spec, str):
        if spec == "box":
            return box if box is not None else Box.unit(2)
        if spec not in DOMAIN_PRESETS:
            raise ValueError(
                f"unknown domain preset {spec!r}; known: {['box', *DOMAIN_PRESETS]}"
            )
        if box is not None:
            kwargs.setdefault("low", box.low)
            kwargs.setdefault("high", box.high)
            if spec != "maze":
                kwargs.setdefault("dim", box.dim)
        try:
            return DOMAIN_PRESETS[spec](**kwargs)
        except TypeError as e:
            if "unexpected keyword" not in str(e):
                raise
            from swarm_envs.core.validate import check_keys

            check_keys(
                f"parameter(s) of the {spec!r} preset",
                kwargs,
                inspect.signature(DOMAIN_PRESETS[spec]).parameters,
            )
            raise  # pragma: no cover - check_keys raised
    if isinstance(spec, Mapping):
        return PolygonDomain(spec["outer"], spec.get("holes", ()), **kwargs)
    arr = np.asarray(spec) if not isinstance(spec, list | tuple) else None
    if arr is not None and (
        arr.dtype == np.bool_
        or (arr.dtype.kind in "iu" and arr.size and np.isin(arr, (0, 1)).all())
    ):
        low = None if box is None else box.low
        high = None if box is None else box.high
        return OccupancyDomain(arr, low, high, **kwargs)
    if isinstance(spec, list | tuple) and len(spec) >= 1:
        rings: Sequence[NDArray] = [np.asarray(r, dtype=np.float64) for r in spec]
        if rings[0].ndim == 2 and rings[0].shape[-1] == 2:
            return PolygonDomain(rings[0], rings[1:], **kwargs)
    raise ArgumentTypeError(
        "domain must be a Box, an occupancy array (booleans or 0/1 integers), "
        f"polygons [outer, *holes], or a preset name; got {type(spec).__name__}"
    )


def domain_for_field(
    spec: Any, field: Any, options: Mapping[str, Any] | None = None
) -> Domain:
    """The free space of a task's ``domain=`` / ``domain_options=`` on a field.

    ``spec`` None gives the field's box; anything else goes to :func:`as_domain` over
    that box, and a domain with walls must have F > 0 on its free space.

    Args:
        spec: The ``domain`` setting (see :func:`as_domain`).
        field: The task's field (its ``domain`` is the box).
        options: The ``domain_options`` setting (preset parameters), or None.

    Raises:
        ValueError: ``options`` without a domain, an unusable domain, or a field that
            is not positive on the free space.
    """
    box = field.domain
    if spec is None:
        if options:
            raise ValueError("domain_options given without a domain")
        return box
    domain = as_domain(spec, box, **dict(options or {}))
    if not isinstance(domain, Box):  # (only a Box has is_box True)
        domain.check_field(field)  # F > 0 on the free space
    return domain
