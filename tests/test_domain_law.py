"""Reflection is exact in law: free Brownian steps keep (and tend to) the uniform law."""

import numpy as np
import pytest
from scipy import stats

from swarm_envs.core import PolygonDomain, maze_domain, obstacles_domain, rooms_domain


def em_walk(dom, x, rng, diffusion, dt, steps=1, max_bounces=None):
    """Reflected Euler–Maruyama with constant D and no drift."""
    for _ in range(steps):
        end = x + np.sqrt(2 * dt) * diffusion * rng.standard_normal(x.shape)
        x = dom.reflect_segment(x, end, max_bounces=max_bounces)
    return x


def uniform_pvalue(dom, x, cells=8):
    """Chi-square p-value of positions against the uniform law on the free space."""
    grid = dom.grid(cells)
    expected = grid.free_volume / grid.free_volume.sum() * x.shape[0]
    counts = grid.counts(x)
    keep = expected > 0
    assert counts[~keep].sum() == 0  # never in a fully blocked cell
    return stats.chisquare(counts[keep], expected[keep]).pvalue


# Billiard flow preserves the uniform law of position × direction, and a Gaussian
# step has a uniform direction independent of its length, so one exactly reflected
# step of any length maps uniform points to uniform points.
@pytest.mark.parametrize(
    "dom",
    [
        obstacles_domain(10, 0.1, seed=2, resolution=32),
        maze_domain(4, seed=0, cell_pixels=6),
        rooms_domain(0.125, resolution=32),
    ],
    ids=["obstacles", "maze", "rooms"],
)
@pytest.mark.parametrize("rms", [0.05, 0.4, 3.0])
def test_uniform_law_is_invariant_for_any_step(dom, rms):
    rng = np.random.default_rng(11)
    x = dom.sample_uniform(rng, 100_000)
    y = em_walk(dom, x, rng, rms / np.sqrt(2.0), 1.0)
    assert dom.contains(y).all()
    assert uniform_pvalue(dom, y) > 1e-4


def test_one_bounce_approximation_fails_where_it_matters():
    # Steps of RMS 0.4 in a maze meet several walls; stopping at the second wall
    # piles agents up along the walls and fails the test the exact scheme passes.
    dom = maze_domain(4, seed=0, cell_pixels=6)
    rng = np.random.default_rng(11)
    x = dom.sample_uniform(rng, 100_000)
    y = em_walk(dom, x, rng, 0.4 / np.sqrt(2.0), 1.0, max_bounces=1)
    assert dom.contains(y).all()
    assert uniform_pvalue(dom, y) < 1e-10
    # Same draws, exact: passes.
    rng = np.random.default_rng(11)
    x = dom.sample_uniform(rng, 100_000)
    assert uniform_pvalue(dom, em_walk(dom, x, rng, 0.4 / np.sqrt(2.0), 1.0)) > 1e-4


def test_brownian_motion_from_a_point_tends_to_uniform():
    # Start every agent at one point of one room; long and short steps mix.
    dom = obstacles_domain(10, 0.1, seed=2, resolution=32)
    rng = np.random.default_rng(3)
    n = 50_000
    x = np.tile(dom.center, (n, 1))
    y = em_walk(dom, x, rng, 1.0, 0.02, steps=120)  # RMS 0.2 per axis and step
    assert uniform_pvalue(dom, y) > 1e-4
    # After one step it is far from uniform: the test has power.
    assert uniform_pvalue(dom, em_walk(dom, x, rng, 1.0, 0.002)) < 1e-10


def test_polygon_reflection_is_exact_in_law():
    # Exact uniform samples (rejection from the bounding box) against one long
    # reflected step from them: a two-sample test on a grid, which needs no cell
    # areas (the polygon's free volumes are only as exact as its raster).
    square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    holes = [
        [(0.2, 0.2), (0.45, 0.25), (0.3, 0.5)],
        [(0.7, 0.5), (0.85, 0.65), (0.7, 0.8), (0.55, 0.65)],
        [(0.15, 0.7), (0.4, 0.65), (0.35, 0.9)],
    ]
    dom = PolygonDomain(square, holes)
    rng = np.random.default_rng(4)
    n = 60_000
    grid = dom.grid(6)
    ref = grid.counts(dom.sample_uniform(rng, n))
    for rms, mb, expect_pass in [(0.5, None, True), (0.5, 1, False)]:
        x = dom.sample_uniform(rng, n)
        y = em_walk(dom, x, rng, rms / np.sqrt(2), 1.0, max_bounces=mb)
        assert dom.contains(y).all()
        got = grid.counts(y)
        keep = (ref + got) > 0
        p = stats.chi2_contingency(np.stack([ref[keep], got[keep]])).pvalue
        assert (p > 1e-4) if expect_pass else (p < 1e-10), (rms, mb, p)
