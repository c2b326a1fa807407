"""Occupancy and polygon domains: reflection, containment, sampling, grids, bad input."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_envs.core import (
    Box,
    FreeCellGrid,
    OccupancyDomain,
    PolygonDomain,
    as_domain,
    as_field,
    maze_domain,
    obstacles_domain,
    rooms_domain,
)

SQUARE = [(0, 0), (1, 0), (1, 1), (0, 1)]
TRIANGLE = [(0.2, 0.2), (0.45, 0.25), (0.3, 0.5)]
DIAMOND = [(0.7, 0.5), (0.85, 0.65), (0.7, 0.8), (0.55, 0.65)]


def small_domains():
    return {
        "rooms": rooms_domain(0.25, resolution=16),
        "obstacles": obstacles_domain(5, 0.12, seed=3, resolution=16),
        "maze": maze_domain(3, seed=1, cell_pixels=5),
        "polygon": PolygonDomain(SQUARE, [TRIANGLE, DIAMOND], resolution=64),
        "rooms3d": rooms_domain(0.25, resolution=8, dim=3),
    }


DOMAINS = small_domains()


def em_walk(dom, x, rng, diffusion, dt, drift=None, steps=1, max_bounces=None):
    """Reflected Euler–Maruyama: X ← reflect(X, X + a dt + sqrt(2 dt) D Z)."""
    for _ in range(steps):
        end = x + np.sqrt(2 * dt) * diffusion * rng.standard_normal(x.shape)
        if drift is not None:
            end = end + np.asarray(drift) * dt
        x = dom.reflect_segment(x, end.astype(x.dtype), max_bounces=max_bounces)
    return x


# ------------------------------------------------------------------ interface
@pytest.mark.parametrize("name", sorted(DOMAINS))
def test_interface(name):
    dom = DOMAINS[name]
    assert dom.is_box is False and Box.is_box is True
    assert dom.low.shape == dom.high.shape == dom.lengths.shape == (dom.dim,)
    assert bool(dom.contains(dom.center))
    rng = np.random.default_rng(0)
    x = dom.sample_uniform(rng, (3, 50))
    assert x.shape == (3, 50, dom.dim) and dom.contains(x).all()
    g = dom.sample_gaussian(rng, (2, 40), std=0.2)
    assert g.shape == (2, 40, dom.dim) and dom.contains(g).all()
    grid = dom.grid(4)
    assert isinstance(grid, FreeCellGrid)
    assert grid.free_volume.sum() == pytest.approx(dom.volume, rel=2e-2)
    assert dom.check_points(x).shape == x.shape


def test_occupancy_free_volumes_are_exact():
    free = np.ones((6, 6), dtype=bool)
    free[2:4, 1:5] = False
    dom = OccupancyDomain(free)
    g = dom.grid(3)  # each grid cell is 2 × 2 occupancy cells
    vol = g.to_array(g.volume_fraction)
    np.testing.assert_allclose(vol, [[1, 1, 1], [0.5, 0, 0.5], [1, 1, 1]])
    g5 = dom.grid(5)  # not aligned: exact overlaps
    assert g5.free_volume.sum() == pytest.approx(dom.volume, abs=1e-14)
    assert dom.volume == pytest.approx(28 / 36)


def test_contains_and_cells_agree_across_dtypes_for_reflected_ends():
    dom = DOMAINS["obstacles"]
    rng = np.random.default_rng(5)
    for dtype in (np.float32, np.float64):
        x = dom.sample_uniform(rng, 20_000).astype(dtype)
        y = em_walk(dom, x, rng, 1.0, 0.01, steps=3)
        assert y.dtype == dtype
        assert dom.contains(y).all()
        assert dom.contains(y.astype(np.float64)).all()


def test_known_reflections():
    free = np.ones((4, 4), dtype=bool)
    free[2, :] = False  # a wall over x ∈ [0.5, 0.75]
    free[2, 3] = True  # with a door at the top, y ∈ [0.75, 1]
    dom = OccupancyDomain(free)
    # Straight into the wall: mirrored at x = 0.5.
    y = dom.reflect_segment(np.array([[0.3, 0.2]]), np.array([[0.6, 0.2]]))
    np.testing.assert_allclose(y, [[0.4, 0.2]])
    # Into a corner of the box, at 45°: both components reversed.
    y = dom.reflect_segment(np.array([[0.3, 0.3]]), np.array([[-0.1, -0.1]]))
    np.testing.assert_allclose(y, [[0.1, 0.1]])
    # Through the door: no reflection.
    y = dom.reflect_segment(np.array([[0.3, 0.9]]), np.array([[0.9, 0.9]]))
    np.testing.assert_allclose(y, [[0.9, 0.9]])
    # Many bounces in one step in a corridor of the box (x ∈ [0, 0.5]): a fold.
    y = dom.reflect_segment(np.array([[0.1, 0.3]]), np.array([[0.1 + 5.2, 0.3]]))
    np.testing.assert_allclose(y, [[0.3, 0.3]], atol=1e-12)
    # Polygon: a 45° edge sends a vertical step sideways.
    tri = PolygonDomain([(0, 0), (1, 0), (0, 1)])
    y = tri.reflect_segment(np.array([[0.2, 0.5]]), np.array([[0.2, 0.9]]))
    np.testing.assert_allclose(y, [[0.1, 0.8]], atol=1e-12)


def test_one_bounce_option_truncates():
    dom = rooms_domain(0.25, resolution=16)
    x = np.array([[0.1, 0.1]])
    far = np.array([[0.1 + 3.7, 0.1]])
    exact = dom.reflect_segment(x, far)
    one = dom.reflect_segment(x, far, max_bounces=1)
    assert not np.allclose(exact, one)
    assert dom.contains(one).all()


# ----------------------------------------------------------------- hypothesis
@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    name=st.sampled_from(sorted(DOMAINS)),
    diffusion=st.floats(0.0, 1e3),
    dt=st.floats(1e-6, 10.0),
    drift=st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
    seed=st.integers(0, 2**32 - 1),
    float32=st.booleans(),
)
def test_never_inside_an_obstacle(name, diffusion, dt, drift, seed, float32):
    dom = DOMAINS[name]
    rng = np.random.default_rng(seed)
    dtype = np.float32 if float32 else np.float64
    x = dom.sample_uniform(rng, 6).astype(dtype)
    # Paths of length up to ~1e4 domain widths: cap the cost of the billiard by
    # scaling D and the drift so the longest step is at most 300 widths.
    a = np.asarray(drift[: dom.dim])
    length = np.sqrt(2 * dt) * diffusion * 4 + np.abs(a).max() * dt
    scale = min(1.0, 300.0 / length) if length > 0 else 1.0
    y = em_walk(dom, x, rng, diffusion * scale, dt, drift=a * scale, steps=2)
    assert y.dtype == dtype
    assert dom.contains(y).all()
    assert np.isfinite(y).all()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rooms", "obstacles", "maze", "polygon", "rooms3d"])
def test_longest_steps_stay_inside(name):
    # The extreme corner of the hypothesis range, unscaled: D = 1e3, dt = 10 (steps
    # of ~4500 widths, tens of thousands of bounces), a drift of 1e3.
    dom = DOMAINS[name]
    rng = np.random.default_rng(0)
    x = dom.sample_uniform(rng, 3)
    y = em_walk(dom, x, rng, 1e3, 10.0, drift=np.full(dom.dim, 1e3))
    assert dom.contains(y).all()


def segment_hits_box(p, q, lo, hi):
    """Whether segments p → q (n, 2) meet the open box (lo, hi) (Liang–Barsky)."""
    t0 = np.zeros(p.shape[0])
    t1 = np.ones(p.shape[0])
    d = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        for a in range(2):
            ta = (lo[a] - p[:, a]) / d[:, a]
            tb = (hi[a] - p[:, a]) / d[:, a]
            near, far = np.minimum(ta, tb), np.maximum(ta, tb)
            par = d[:, a] == 0
            inside = (p[:, a] > lo[a]) & (p[:, a] < hi[a])
            near = np.where(par, np.where(inside, -np.inf, np.inf), near)
            far = np.where(par, np.where(inside, np.inf, -np.inf), far)
            t0, t1 = np.maximum(t0, near), np.minimum(t1, far)
    return t0 < t1


def test_reflection_only_where_the_straight_step_meets_a_wall():
    free = np.ones((8, 8), dtype=bool)
    free[4, :6] = False
    dom = OccupancyDomain(free)
    rng = np.random.default_rng(2)
    x = dom.sample_uniform(rng, 4000)
    end = x + 0.3 * rng.standard_normal(x.shape)
    y = dom.reflect_segment(x, end)
    moved = ~np.isclose(y, end, rtol=0, atol=1e-12).all(1)
    meets = ~Box.unit(2).contains(end)
    for i, j in np.argwhere(~free):
        meets |= segment_hits_box(
            x, end, np.array([i, j]) / 8, np.array([i + 1, j + 1]) / 8
        )
    np.testing.assert_array_equal(moved, meets)
    assert 0.2 < meets.mean() < 0.9


# ------------------------------------------------------------------ bad input
def test_no_free_cell():
    with pytest.raises(ValueError, match="no free cell"):
        OccupancyDomain(np.zeros((4, 4), dtype=bool))


def test_disconnected_pieces_are_named():
    free = np.ones((8, 8), dtype=bool)
    free[4, :] = False
    free[0, 0] = False
    with pytest.raises(ValueError, match=r"2 disconnected pieces.*piece 1.*piece 2"):
        OccupancyDomain(free)
    with pytest.raises(ValueError, match="below one cell"):
        rooms_domain(door_width=0.01, resolution=8)


def test_occupancy_types():
    with pytest.raises(TypeError, match="boolean"):
        OccupancyDomain(np.full((4, 4), 0.5))
    with pytest.raises(ValueError, match="axes"):
        OccupancyDomain(np.ones((2, 2, 2, 2), dtype=bool))
    OccupancyDomain(np.ones((3, 3), dtype=np.int8))  # 0/1 integers are fine


def test_self_intersecting_polygon():
    with pytest.raises(ValueError, match="must not cross"):
        PolygonDomain([(0, 0), (1, 1), (1, 0), (0, 1)])
    with pytest.raises(ValueError, match="must not cross"):  # hole through the wall
        PolygonDomain(SQUARE, [[(0.5, 0.5), (1.5, 0.5), (0.5, 0.8)]])
    with pytest.raises(ValueError, match="must not cross"):  # holes touching
        PolygonDomain(SQUARE, [TRIANGLE, [(0.45, 0.25), (0.6, 0.3), (0.5, 0.4)]])
    with pytest.raises(ValueError, match="outside"):
        PolygonDomain(SQUARE, [[(2, 2), (3, 2), (2, 3)]])
    with pytest.raises(ValueError, match="vertices"):
        PolygonDomain([(0, 0), (1, 0)])


def test_field_must_be_positive_on_free_space():
    box = Box.unit(2)
    field = as_field("case1", box)
    dom = rooms_domain(0.25, resolution=16)
    fmin, where, fmax = dom.check_field(field)
    assert fmin > 0 and fmax > fmin and bool(dom.contains(where))

    class Negative:
        name = "negative-in-room"

        def value(self, x):
            return np.where(x[..., 0] < 0.3, -1.0, 1.0)

    with pytest.raises(ValueError, match=r"minimum there is -1.*x = \["):
        dom.check_field(Negative())

    class Blocked:  # negative only inside the wall: fine on the free space
        name = "negative-in-wall"

        def value(self, x):
            inside_wall = (np.abs(x[..., 0] - 0.5) < 0.05) & (x[..., 1] < 0.3)
            return np.where(inside_wall, -1.0, 1.0)

    assert dom.check_field(Blocked())[0] == 1.0


def test_sampler_cannot_place_agents():
    dom = rooms_domain(0.25, resolution=16)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="free point"):
        dom.sample_gaussian(rng, 10, mean=[0.5, 0.1])  # in the wall
    with pytest.raises(ValueError, match="could not place"):
        dom.sample_gaussian(rng, 10, std=1e4)
    with pytest.raises(ValueError, match="std"):
        dom.sample_gaussian(rng, 10, std=0.0)
    poly = DOMAINS["polygon"]
    with pytest.raises(ValueError, match="free point"):
        poly.sample_gaussian(rng, 10, mean=[0.3, 0.3])  # in the triangle


def test_start_in_obstacle_is_rejected():
    dom = rooms_domain(0.25, resolution=16)
    with pytest.raises(ValueError, match="blocked cell"):
        dom.reflect_segment(np.array([[0.5, 0.1]]), np.array([[0.9, 0.1]]))


def test_as_domain():
    box = Box([0, 0], [2, 1])
    assert as_domain(None, box) is box
    dom = as_domain("rooms", box, door_width=0.25, resolution=16)
    assert isinstance(dom, OccupancyDomain) and dom.box == box
    assert dom.meta["door_width"] == 0.25
    free = np.ones((4, 2), dtype=bool)
    assert as_domain(free, box).box == box
    assert isinstance(as_domain([SQUARE, TRIANGLE]), PolygonDomain)
    assert isinstance(as_domain({"outer": SQUARE, "holes": [TRIANGLE]}), PolygonDomain)
    with pytest.raises(ValueError, match="unknown domain preset"):
        as_domain("kitchen")
    with pytest.raises(TypeError):
        as_domain(3.5)


def test_presets_are_seeded_and_connected():
    a = obstacles_domain(8, 0.08, seed=4)
    b = obstacles_domain(8, 0.08, seed=4)
    c = obstacles_domain(8, 0.08, seed=5)
    assert a == b and a != c
    m1, m2 = maze_domain(5, seed=2), maze_domain(5, seed=2)
    assert m1 == m2 and m1 != maze_domain(5, seed=3)
    # A perfect maze: walls, yet one connected free space (the constructor checks).
    assert 0.6 < m1.free_fraction < 0.95


@pytest.mark.parametrize("name", ["rooms", "obstacles", "maze", "rooms3d"])
def test_wall_filters_agree(name):
    # The per-cell window table (with the fold at the box walls) and the plain
    # Chebyshev + summed-area filter (used when the table would be too large) give
    # the same ends up to round-off, for short and long steps.
    dom = small_domains()[name]  # a fresh copy: its filter is switched below
    window = dom._win
    assert window >= 1
    rng = np.random.default_rng(8)
    x = dom.sample_uniform(rng, 20_000)
    for rms in (0.02, 0.2, 2.0):
        end = x + rms * rng.standard_normal(x.shape)
        fast = dom.reflect_segment(x, end)
        dom._win = 0
        plain = dom.reflect_segment(x, end)
        dom._win = window
        np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-12)
        assert dom.contains(fast).all() and dom.contains(plain).all()
