"""The stepping engine: one boundary, its own streams, the same bits on every backend."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from swarm_envs.core import Box, OccupancyDomain
from swarm_envs.core.domain import CellGrid
from swarm_envs.core.dynamics import Diffusive
from swarm_envs.core.engine import (
    ActionBounds,
    Engine,
    NonFiniteActions,
    fast_available,
    grid_lookup,
    use_backend,
)
from swarm_envs.core.engine.walls import reflect_box
from toy_dynamics import Hop

BACKENDS = ["numpy"] + (["numba"] if fast_available() else [])

#: (name, columns, low, high) of the diffusive controls in 1, 2, 3 dimensions.
LIMITS = {"diffusion": (0.0, 1.0), "drift": (-30.0, 30.0), "switching": (0.0, 100.0)}


def _layout(dim: int, controls: tuple[str, ...]) -> tuple[dict[str, int], ActionBounds]:
    cols: dict[str, int] = {}
    low: list[float] = []
    high: list[float] = []
    for name in controls:
        cols[name] = len(low)
        width = dim if name == "drift" else 1
        low += [LIMITS[name][0]] * width
        high += [LIMITS[name][1]] * width
    return cols, ActionBounds.from_limits(np.array(low), np.array(high))


def _engine(
    dim: int = 2,
    b: int = 2,
    n: int = 700,
    k: float = 10.0,
    threads: int = 1,
    chunk: int = 256,
    domain: object | None = None,
    gather: bool = True,
    metric: int = 4,
) -> Engine:
    box = Box.unit(dim) if domain is None else domain
    eng = Engine(Diffusive(k=k), box, b, n, threads=threads, chunk_size=chunk)
    eng.seed(np.random.default_rng(7))
    grid_box = box if isinstance(box, Box) else box.bounding_box  # type: ignore[attr-defined]
    table = CellGrid(grid_box, 64 if dim < 3 else 16)
    values = np.linspace(0.1, 2.0, table.n_cells, dtype=np.float32)
    eng.set_lookup(
        grid_lookup(table, CellGrid(grid_box, metric), values if gather else None)
    )
    start = np.random.default_rng(3).uniform(0.3, 0.7, size=(b, n, dim))
    if domain is not None:
        start = np.random.default_rng(3).uniform(0.05, 0.3, size=(b, n, dim))
    eng.place(np.arange(b), start)
    return eng


def _run(
    eng: Engine,
    backend: str,
    controls: tuple[str, ...],
    steps: int = 6,
    dt: float = 0.002,
    normalized: bool = False,
    scale: float = 1.0,
) -> dict[str, np.ndarray]:
    cols, bounds = _layout(eng.dim, controls)
    if normalized:
        bounds = bounds._replace(normalized=True)
    rng = np.random.default_rng(11)
    m = len(bounds.low)
    with use_backend(backend):
        for _ in range(steps):
            a = rng.uniform(-1.5, 1.5, size=(eng.n_swarms * eng.n_agents, m))
            if not normalized:
                a = a * scale * np.maximum(bounds.high, 1.0)
            eng.step(a.astype(np.float32), cols, bounds, dt)
    return {
        "x": eng.positions.copy(),
        "active": eng.active.copy(),
        "cells": eng.cells.copy(),
        "counts": eng.counts.copy(),
        "gathered": None if eng.gathered is None else eng.gathered.copy(),
    }


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    for key in a:
        if a[key] is None:
            assert b[key] is None
            continue
        assert a[key].tobytes() == b[key].tobytes(), key


CASES = [
    (1, ("diffusion",)),
    (2, ("diffusion", "drift", "switching")),
    (2, ("drift",)),
    (3, ("switching", "diffusion", "drift")),
]


@pytest.mark.parametrize(("dim", "controls"), CASES)
@pytest.mark.parametrize("normalized", [False, True])
def test_backends_give_the_same_bits(dim, controls, normalized):
    ref = _run(_engine(dim), "numpy", controls, normalized=normalized)
    assert ref["x"].std() > 0  # (the agents moved)
    for backend in BACKENDS[1:]:
        for threads, chunk in ((1, 256), (2, 100), (4, 4096)):
            eng = _engine(dim, threads=threads, chunk=chunk)
            _same(ref, _run(eng, backend, controls, normalized=normalized))


@pytest.mark.parametrize("metric", [4, 5, 64])
def test_lookups_on_any_metric_grid_give_the_same_bits(metric):
    # 64 table cells per axis: metric grids that nest in it (4, 64) or not (5).
    ref = _run(_engine(2, metric=metric), "numpy", ("diffusion",))
    for backend in BACKENDS[1:]:
        _same(ref, _run(_engine(2, metric=metric), backend, ("diffusion",)))
    grid = CellGrid(Box.unit(2), metric)
    assert (
        ref["cells"][1]
        == grid.cell_index(ref["x"].astype(np.float64))
        + np.arange(2)[:, None] * metric**2
    ).mean() > 0.99


def test_long_moves_fold_the_same_on_every_backend():
    # Steps of tens of box sides: the exact fold, on every backend.
    ref = _run(_engine(2, k=0.0), "numpy", ("diffusion",), dt=50.0)
    assert (ref["x"] >= 0).all() and (ref["x"] <= 1).all()
    for backend in BACKENDS[1:]:
        _same(ref, _run(_engine(2, k=0.0), backend, ("diffusion",), dt=50.0))


def test_trajectory_independent_of_threads_and_chunks_and_seeded():
    ref = _run(_engine(2, threads=1, chunk=10**6), BACKENDS[-1], ("diffusion",))
    _same(ref, _run(_engine(2, threads=2, chunk=33), BACKENDS[-1], ("diffusion",)))
    other = _engine(2)
    other.seed(np.random.default_rng(8))
    other.place(np.arange(2), np.random.default_rng(3).uniform(0.3, 0.7, (2, 700, 2)))
    assert not np.array_equal(ref["x"], _run(other, BACKENDS[-1], ("diffusion",))["x"])


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_nan_action_moves_nothing(backend):
    eng = _engine(2, threads=2, chunk=100)
    _run(eng, backend, ("diffusion", "drift"), steps=2)
    before = (eng.positions.copy(), eng.active.copy(), eng.counts.copy(), eng.steps)
    a = np.full((eng.n_swarms * eng.n_agents, 3), 0.5, dtype=np.float32)
    a[1234, 1] = np.nan
    cols, bounds = _layout(2, ("diffusion", "drift"))
    with use_backend(backend), pytest.raises(NonFiniteActions, match="nothing moved"):
        eng.step(a, cols, bounds, 0.002)
    assert np.array_equal(eng.positions, before[0])
    assert np.array_equal(eng.active, before[1])
    assert np.array_equal(eng.counts, before[2])
    assert eng.steps == before[3]


def test_lookup_counts_and_cells_agree():
    eng = _engine(2, gather=True)
    _run(eng, BACKENDS[-1], ("diffusion",))
    assert eng.counts.sum(axis=1).tolist() == [700, 700]
    metric = CellGrid(Box.unit(2), 4).cell_index(eng.positions.astype(np.float64))
    # (the engine's float64 floor agrees with CellGrid away from cell edges)
    offsets = np.arange(2)[:, None] * 16  # (the flat (B, cells) histogram's)
    assert (eng.cells[1] == metric + offsets).mean() > 0.999
    table = np.linspace(0.1, 2.0, 64 * 64, dtype=np.float32)
    assert np.array_equal(eng.gathered, table[eng.cells[0]])


def test_place_checks_after_float32_conversion():
    box = Box(np.zeros(2), np.full(2, 1.0 + 1e-9))
    eng = Engine(Diffusive(), box, 1, 2)
    # 1 + 1e-9 rounds to 1.0 in float32, which is in the (float32) box: accepted
    eng.place([0], [[1.0 + 5e-10, 0.5], [0.5, 0.5]])
    assert eng.positions[0, 0, 0] == np.float32(1.0)
    with pytest.raises(ValueError, match="as float32"):
        eng.place([0], [[1.0 + 1e-6, 0.5], [0.5, 0.5]])
    with pytest.raises(ValueError, match="NaN"):
        eng.place([0], [[np.nan, 0.5], [0.5, 0.5]])
    with pytest.raises(ValueError, match="shape"):
        eng.place([0], np.zeros((3, 2)))
    assert eng.positions[0, 0, 0] == np.float32(1.0)  # (refused: unchanged)


def test_reflect_box_is_specular_and_exact():
    box = Box([0.0, -1.0], [1.0, 2.0])
    from swarm_envs.core.engine import BoxWalls

    walls = BoxWalls.of(box)
    y = np.array([-0.25, 1.25, 0.5, 3.25, -2.75])
    assert reflect_box(y, walls, 0).tolist() == [0.25, 0.75, 0.5, 0.75, 0.75]
    # the fold agrees with Box.reflect (the exact reflected path) on long moves
    rng = np.random.default_rng(0)
    pts = rng.uniform(-20, 20, size=(1000, 2))
    ours = np.stack([reflect_box(pts[:, a].copy(), walls, a) for a in range(2)], -1)
    assert np.allclose(ours, box.reflect(pts), atol=1e-6)


def test_non_box_domains_step_on_the_reference_with_the_same_bits():
    free = np.ones((8, 8), dtype=bool)
    free[3:5, 2:6] = False
    dom = OccupancyDomain(free)
    runs = []
    for backend in BACKENDS:
        eng = _engine(2, domain=dom, n=300)
        runs.append(_run(eng, backend, ("diffusion", "drift")))
        assert dom.contains(eng.positions).all()
    for r in runs[1:]:
        _same(runs[0], r)


def test_engine_pickles_mid_run():
    eng = _engine(2)
    _run(eng, BACKENDS[-1], ("diffusion",), steps=2)
    twin = pickle.loads(pickle.dumps(eng))
    _same(
        _run(eng, BACKENDS[-1], ("diffusion",), steps=2),
        _run(twin, BACKENDS[-1], ("diffusion",), steps=2),
    )


def test_diffusion_leaves_the_uniform_law_invariant():
    # Constant D on a box: the uniform law is stationary; 40 000 agents stay
    # uniform on 4×4 cells to within the sampling noise.
    eng = _engine(2, b=1, n=40_000, k=0.0)
    eng.place([0], np.random.default_rng(5).uniform(0, 1, size=(40_000, 2)))
    _run(eng, BACKENDS[-1], ("diffusion",), steps=40, dt=0.01, scale=0.0)
    frac = eng.counts[0] / 40_000
    assert np.abs(frac - 1 / 16).max() < 5 * np.sqrt(1 / 16 / 40_000)


def test_switching_rates_match_exponential_times():
    # All agents passive-returning at rate k and switching off at rate H: the
    # stationary active fraction is k / (k + H).
    eng = _engine(1, b=1, n=50_000, k=5.0, gather=False)
    cols, bounds = _layout(1, ("diffusion", "switching"))
    a = np.zeros((50_000, 2), dtype=np.float32)
    a[:, 1] = 15.0
    with use_backend(BACKENDS[-1]):
        for _ in range(200):
            eng.step(a, cols, bounds, 0.01)
    assert abs(eng.active.mean() - 0.25) < 5 * np.sqrt(0.25 * 0.75 / 50_000) + 0.01


def test_a_toy_model_steps_through_the_engine():
    eng = Engine(Hop(), Box.unit(2), 1, 500)
    eng.seed(np.random.default_rng(0))
    eng.place([0], np.full((500, 2), 0.5))
    cols, bounds = _layout(2, ("diffusion",))
    for _ in range(5):
        eng.step(np.ones((500, 1), dtype=np.float32), cols, bounds, 0.01)
    x = eng.positions[0]
    assert x.std() > 0.01 and np.abs(x - 0.5).max() <= 5 * 0.5 * 0.1 + 1e-6
