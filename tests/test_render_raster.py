"""Raster rgb_array frames: agents where they are, walls, headings, sensing circles."""

import dataclasses
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401
from swarm_envs import coverage_v2
from swarm_envs.core import as_field
from swarm_envs.core.occupancy import OccupancyDomain
from swarm_envs.core.polygon import PolygonDomain
from swarm_envs.render import (
    GraphRasterRenderer,
    RasterRenderer,
    SwarmRenderer,
    raster_swarm,
)
from swarm_envs.render.raster import (
    ACTIVE,
    HEADING,
    PASSIVE,
    SENSING,
    VIRIDIS,
    WALL,
)

ID = "swarm_envs/Coverage-v2"


def _is(frame, colour):
    return (frame == np.asarray(colour, np.uint8)).all(-1)


def _expected_pixels(renderer, x, low=0.0, side=1.0):
    """Top-left pixel (row, col) of each agent's dot, computed from the panel."""
    c0, r0, w, h = renderer.field_rect
    col = np.floor(c0 + (x[:, 0] - low) * w / side).astype(int)
    row = np.floor(r0 + (low + side - x[:, 1]) * h / side).astype(int)
    return row, col


def test_frames_have_the_declared_shape_and_are_deterministic():
    frames = []
    for _ in range(2):
        env = gym.make(ID, n_agents=500, render_mode="rgb_array")
        env.reset(seed=3)
        for _ in range(5):
            env.step(env.action_space.high)
        frames.append(env.render())
        assert np.array_equal(env.render(), frames[-1])  # same state, same frame
        assert isinstance(env.unwrapped._renderer, RasterRenderer)
        env.close()
    assert frames[0].shape == (400, 720, 3) and frames[0].dtype == np.uint8
    assert frames[0].flags.writeable and np.array_equal(frames[0], frames[1])
    assert isinstance(env.unwrapped._renderer, type(None))  # closed


def test_agents_are_drawn_where_they_are_and_nowhere_else():
    x = np.array(
        [[0.2, 0.2], [0.8, 0.3], [0.5, 0.5], [0.31, 0.77], [0.9, 0.9]], np.float32
    )
    env = gym.make(ID, n_agents=len(x), field="constant", render_mode="rgb_array")
    env.reset(seed=0, options={"positions": x})
    frame = env.render()
    renderer = env.unwrapped._renderer
    assert isinstance(renderer, RasterRenderer)
    empty = renderer.draw(
        np.zeros((0, 2)),
        distances=env.unwrapped.task.history[0],
        floor=env.unwrapped.floor,
        max_steps=env.unwrapped.max_steps,
    )
    rows, cols = _expected_pixels(renderer, x.astype(np.float64))
    changed = (frame != empty).any(-1)
    for r, c in zip(rows, cols):
        assert _is(frame[r : r + 2, c : c + 2], ACTIVE).all()
        assert not _is(empty[r : r + 2, c : c + 2], ACTIVE).any()
    # Every changed pixel is part of one of the dots.
    near = np.zeros_like(changed)
    for r, c in zip(rows, cols):
        near[r : r + 2, c : c + 2] = True
    assert changed.sum() == 4 * len(x)
    assert not (changed & ~near).any()


def test_passive_agents_are_red_and_drawn_over_active_ones():
    field = as_field("constant", dim=2)
    x = np.array([[0.25, 0.25], [0.75, 0.75]])
    r = RasterRenderer(field)
    frame = r.draw(x, np.array([True, False]))
    rows, cols = _expected_pixels(r, x)
    assert _is(frame[rows[0], cols[0]], ACTIVE)
    assert _is(frame[rows[1], cols[1]], PASSIVE)
    assert _is(frame, PASSIVE).sum() == 4


def test_the_engine_place_puts_passive_agents_in_red():
    env = gym.make(ID, n_agents=2, field="constant", render_mode="rgb_array")
    env.reset(seed=0)
    task = env.unwrapped.task
    x = np.array([[[0.3, 0.6], [0.7, 0.2]]], np.float32)
    task.engine.place([0], x, np.array([[False, True]]))
    frame = env.render()
    rows, cols = _expected_pixels(env.unwrapped._renderer, x[0].astype(np.float64))
    assert _is(frame[rows[0], cols[0]], PASSIVE)
    assert _is(frame[rows[1], cols[1]], ACTIVE)


def test_the_field_is_the_background_in_viridis():
    field = as_field("case1")
    r = RasterRenderer(field)
    frame = r.draw(np.zeros((0, 2)))
    c0, r0, w, h = r.field_rect
    panel = frame[r0 : r0 + h, c0 : c0 + w].reshape(-1, 3)
    in_lut = (panel[:, None, :] == VIRIDIS[None, ::8, :]).all(-1).any(-1)
    assert in_lut.mean() > 0.02  # (the table sampled every 8th entry)
    # The brightest colour is where F is largest.
    xs = (np.arange(w) + 0.5) / w
    ys = 1.0 - (np.arange(h) + 0.5) / h
    gy, gx = np.meshgrid(ys, xs, indexing="ij")
    f = field.value(np.stack([gx, gy], -1))
    i = np.unravel_index(np.argmax(f), f.shape)
    assert np.array_equal(frame[r0 + i[0], c0 + i[1]], VIRIDIS[255])
    j = np.unravel_index(np.argmin(f), f.shape)
    assert np.array_equal(frame[r0 + j[0], c0 + j[1]], VIRIDIS[0])


def test_viridis_matches_matplotlib():
    mpl = pytest.importorskip("matplotlib")
    ref = np.round(255 * mpl.colormaps["viridis"](np.linspace(0, 1, 256))[:, :3])
    assert np.abs(VIRIDIS.astype(int) - ref.astype(int)).max() <= 5


def _pixel(renderer, x1, x2):
    rows, cols = _expected_pixels(renderer, np.array([[x1, x2]]))
    return rows[0], cols[0]


def test_walls_of_presets_are_grey_and_free_space_is_not():
    env = gym.make(ID, n_agents=20, domain="rooms", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    r = env.unwrapped._renderer
    dom = env.unwrapped.domain
    c0, r0, w, h = r.field_rect
    xs = (np.arange(w) + 0.5) / w
    ys = 1.0 - (np.arange(h) + 0.5) / h
    gy, gx = np.meshgrid(ys, xs, indexing="ij")
    free = dom.contains(np.stack([gx, gy], -1))
    grey = _is(frame[r0 : r0 + h, c0 : c0 + w], WALL)
    assert (~free).sum() > 100
    assert grey[~free].all()
    assert not grey[free].any()


def test_occupancy_and_polygon_walls_are_drawn():
    free = np.ones((10, 10), bool)
    free[2:4, 5:8] = False  # a block at x in [0.2, 0.4), y in [0.5, 0.8)
    r = RasterRenderer(as_field("constant"), domain=OccupancyDomain(free))
    frame = r.draw(np.zeros((0, 2)))
    assert _is(frame[_pixel(r, 0.3, 0.65)], WALL)
    assert not _is(frame[_pixel(r, 0.6, 0.65)], WALL)
    square = np.array([[0.1, 0.1], [0.9, 0.1], [0.9, 0.9], [0.1, 0.9]])
    hole = np.array([[0.4, 0.4], [0.6, 0.4], [0.6, 0.6], [0.4, 0.6]])
    poly = PolygonDomain(square, [hole])
    r = RasterRenderer(as_field("constant"), domain=poly)
    frame = r.draw(np.zeros((0, 2)))
    assert _is(frame[_pixel(r, 0.05, 0.5)], WALL)  # outside the outer ring
    assert _is(frame[_pixel(r, 0.5, 0.5)], WALL)  # in the hole
    assert not _is(frame[_pixel(r, 0.25, 0.5)], WALL)


def test_heading_arrows_point_along_the_headings(monkeypatch):
    env = gym.make(ID, n_agents=2, field="constant", render_mode="rgb_array")
    x = np.array([[0.3, 0.5], [0.7, 0.5]], np.float32)
    env.reset(seed=0, options={"positions": x})
    task = env.unwrapped.task
    plain = env.render()
    assert not _is(plain, HEADING).any()  # no headings on this task
    calls = []

    def headings(swarm=0):
        calls.append(swarm)
        return np.array([[1.0, 0.0], [0.0, 1.0]], np.float32)  # +x, +y

    monkeypatch.setattr(task, "headings", headings, raising=False)
    frame = env.render()
    assert calls == [0]
    rows, cols = _expected_pixels(env.unwrapped._renderer, x.astype(np.float64))
    arrow = _is(frame, HEADING)
    # Agent 0 points right: pixels 3-6 columns right of its dot, none to its left.
    assert arrow[rows[0], cols[0] + 3 : cols[0] + 7].any()
    assert not arrow[rows[0] - 3 : rows[0] + 4, cols[0] - 7 : cols[0]].any()
    # Agent 1 points up (+x₂): pixels above it (smaller rows), none below.
    assert arrow[rows[1] - 7 : rows[1] - 2, cols[1]].any()
    assert not arrow[rows[1] + 2 : rows[1] + 9, cols[1] - 3 : cols[1] + 4].any()
    # A provider that returns None draws nothing.
    monkeypatch.setattr(task, "headings", lambda swarm=0: None, raising=False)
    assert np.array_equal(env.render(), plain)


def test_headings_of_the_wrong_shape_are_refused():
    r = RasterRenderer(as_field("constant"))
    with pytest.raises(ValueError, match=r"headings must have shape \(3, 2\)"):
        r.draw(np.full((3, 2), 0.5), headings=np.ones((2, 2)))


def _set_sensing_radius(monkeypatch, task, value):
    """Patch the instance attribute, or the class's (a property there)."""
    if "sensing_radius" in vars(task):
        monkeypatch.setattr(task, "sensing_radius", value)
    else:
        monkeypatch.setattr(type(task), "sensing_radius", value, raising=False)


def test_sensing_circles_on_request(monkeypatch):
    env = gym.make(ID, n_agents=1, field="constant", render_mode="rgb_array")
    x = np.array([[0.5, 0.5]], np.float32)
    env.reset(seed=0, options={"positions": x})
    task = env.unwrapped.task
    _set_sensing_radius(monkeypatch, task, 0.1)
    plain = env.render()
    assert not _is(plain, SENSING).any()  # radius known, but not asked for
    if "render_sensing" in {f.name for f in dataclasses.fields(task.config)}:
        cfg = dataclasses.replace(task.config, render_sensing=True)
        monkeypatch.setattr(task, "config", cfg)
    else:  # (a config without the field yet)
        monkeypatch.setattr(type(task.config), "render_sensing", True, raising=False)
    frame = env.render()
    ring = np.argwhere(_is(frame, SENSING))
    r = env.unwrapped._renderer
    row, col = _expected_pixels(r, x.astype(np.float64))
    r_px = 0.1 * r.field_rect[2]
    dist = np.hypot(ring[:, 0] + 0.5 - (row[0] + 1), ring[:, 1] + 0.5 - (col[0] + 1))
    assert len(ring) > 2 * np.pi * r_px * 0.7
    assert np.abs(dist - r_px).max() < 2.0
    _set_sensing_radius(monkeypatch, task, None)
    assert not _is(env.render(), SENSING).any()


@pytest.mark.parametrize("dim", [1, 3])
def test_1d_and_3d_frames_show_the_agents(dim):
    field = as_field("case1", dim=dim)
    r = RasterRenderer(field)
    x = np.full((50, dim), 0.5)
    empty = r.draw(np.zeros((0, dim)))
    frame = r.draw(x)
    assert frame.shape == (400, 720, 3)
    assert (frame != empty).any(-1).sum() > 3
    if dim == 3:
        row, col = _expected_pixels(r, x[:1, :2])
        assert _is(frame[row[0], col[0]], ACTIVE)


def test_render_backend_option():
    env = gym.make(
        ID, n_agents=50, render_mode="rgb_array", render_backend="matplotlib"
    )
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(env.unwrapped._renderer, SwarmRenderer)
    assert frame.dtype == np.uint8 and frame.ndim == 3
    env.close()
    with pytest.raises(ValueError, match="render_backend"):
        gym.make(ID, render_mode="rgb_array", render_backend="cairo")
    with pytest.raises(ValueError, match="rgb_array frames only"):
        gym.make(ID, render_mode="human", render_backend="raster")
    with pytest.raises(ValueError, match="rgb_array frames only"):
        gym.make(
            "swarm_envs/GraphCoverage-v1", render_mode="human", render_backend="raster"
        )
    # Every face takes it as an attribute before the first frame.
    penv = coverage_v2.parallel_env(n_agents=20, render_mode="rgb_array")
    penv.reset(seed=0)
    penv.unwrapped.render_backend = "matplotlib"
    penv.render()
    assert isinstance(penv.unwrapped._renderer, SwarmRenderer)


def test_vector_and_parallel_faces_render_raster_frames():
    venv = gym.make_vec(ID, num_envs=2, n_agents=100, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and not np.array_equal(frames[0], frames[1])
    assert isinstance(venv.unwrapped._renderer, RasterRenderer)
    penv = coverage_v2.parallel_env(n_agents=100, render_mode="rgb_array")
    penv.reset(seed=0)
    assert penv.render().shape == (400, 720, 3)
    assert isinstance(penv.unwrapped._renderer, RasterRenderer)


def test_a_rendering_env_pickles():
    env = gym.make(ID, n_agents=50, render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    frame = env.render()
    twin = pickle.loads(pickle.dumps(env))
    assert np.array_equal(twin.render(), frame)


def test_raster_swarm_checks_its_input():
    field = as_field("case1")
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        raster_swarm(field, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="active"):
        raster_swarm(field, np.zeros((5, 2)), np.ones(4, bool))
    with pytest.raises(ValueError, match="size"):
        RasterRenderer(field, size=(32, 400))
    with pytest.raises(ValueError, match="rgb_array"):
        RasterRenderer(field, render_mode="human")


def test_rgb_array_frames_do_not_import_matplotlib():
    code = (
        "import sys, gymnasium as gym, swarm_envs\n"
        "env = gym.make('swarm_envs/Coverage-v2', n_agents=50, domain='rooms',"
        " render_mode='rgb_array')\n"
        "env.reset(seed=0); env.step(env.action_space.high)\n"
        "assert env.render().shape == (400, 720, 3)\n"
        "print('matplotlib' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"


def test_agent_vec_env_frames_and_its_render_backend():
    from swarm_envs.wrappers import AgentVecEnv

    venv = AgentVecEnv(2, n_agents=40, render_mode="rgb_array", version=2)
    venv.reset()
    frames = venv.get_images()
    assert len(frames) == 2 and frames[0].shape == (400, 720, 3)
    assert isinstance(venv._renderer, RasterRenderer)
    venv.close()
    other = AgentVecEnv(1, n_agents=40, render_mode="rgb_array", version=2)
    other.render_backend = "matplotlib"
    other.reset()
    other.render("rgb_array")
    assert isinstance(other._renderer, SwarmRenderer)


def test_a_task_without_backends_refuses_one(monkeypatch):
    from swarm_envs.tasks import CoverageTask

    monkeypatch.setattr(CoverageTask, "render_backends", ())
    with pytest.raises(ValueError, match="only its own renderer"):
        gym.make(ID, render_mode="rgb_array", render_backend="raster")


def test_graph_frames_draw_nodes_by_occupancy():
    env = gym.make(
        "swarm_envs/GraphCoverage-v1",
        n_agents=300,
        graph="grid",
        render_mode="rgb_array",
    )
    env.reset(seed=0)
    frame = env.render()
    r = env.unwrapped._renderer
    assert isinstance(r, GraphRasterRenderer)
    assert frame.shape == (320, 384, 3) and frame.dtype == np.uint8
    assert np.array_equal(env.render(), frame)
    n = env.unwrapped.task.graph.n_nodes
    counts = np.zeros(n)
    counts[7] = 10.0
    img = r.frame(counts)
    c, row = r.node_pixels[7]
    colour = r._colours[7]
    # The occupied node is a disc of radius 9 in its colour; an empty one 1.5 px.
    assert _is(img[row - 8 : row + 9, c], colour).sum() >= 15
    c0, r0 = r.node_pixels[0]
    assert _is(img[r0 - 1 : r0 + 2, c0], r._colours[0]).all()
    assert _is(img[r0 - 4 : r0 + 5, c0 - 4 : c0 + 5], r._colours[0]).sum() <= 9
    with pytest.raises(ValueError, match="counts must have shape"):
        r.frame(np.zeros(n + 1))
    m = gym.make(
        "swarm_envs/GraphCoverage-v1",
        n_agents=30,
        graph="grid",
        render_mode="rgb_array",
        render_backend="matplotlib",
    )
    m.reset(seed=0)
    assert m.render().ndim == 3
    assert not isinstance(m.unwrapped._renderer, GraphRasterRenderer)


def test_3d_walls_are_grey_where_every_slice_is_blocked():
    free = np.ones((6, 6, 6), bool)
    free[0, 0, :] = False  # a pillar through every slice: grey
    free[3, 3, :3] = False  # blocked in half the slices: drawn as free
    r = RasterRenderer(as_field("constant", dim=3), domain=OccupancyDomain(free))
    frame = r.draw(np.zeros((0, 3)))
    assert _is(frame[_pixel(r, 0.08, 0.08)], WALL)
    assert not _is(frame[_pixel(r, 0.58, 0.58)], WALL)
    assert not _is(frame[_pixel(r, 0.4, 0.8)], WALL)
