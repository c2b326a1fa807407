"""Env id versions (v0 kept, v1 faithful at every N) and the domain= keyword on the faces."""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401
from swarm_envs import CoverageConfig, coverage_v0, coverage_v1
from swarm_envs.core.swarm import stationary_dt
from swarm_envs.policies import DiffusionLaw

warnings.filterwarnings("ignore", message=".*is out of date.*")


def _env(env_id="swarm_envs/Coverage-v1", **kw):
    return gym.make(env_id, **kw).unwrapped


def test_v1_follows_the_faithful_dt_rule_and_v0_keeps_its_defaults():
    small, big = _env(n_agents=3000), _env(n_agents=100_000)
    assert small.dt == 0.002 and small.max_steps == 600
    assert big.dt == pytest.approx(stationary_dt(big.floor, 1.0)) and big.dt < 0.001
    assert big.max_steps == round(1.2 / big.dt)
    old = _env("swarm_envs/Coverage-v0", n_agents=100_000)
    assert (
        old.dt == 0.002 and old.max_steps == 600 and old.task.swarm.streams == "single"
    )
    assert big.task.swarm.streams == "chunked"
    # an explicit dt wins over the rule
    assert _env(n_agents=100_000, dt=0.001).dt == 0.001
    assert coverage_v1.parallel_env(n_agents=10).metadata["name"] == "coverage_v1"
    assert coverage_v0.parallel_env(n_agents=10).task.version == 0
    assert CoverageConfig.defaults(1).dt is None
    with pytest.raises(ValueError, match="versions"):
        CoverageConfig.defaults(7)


def test_v1_trajectories_do_not_depend_on_threads():
    runs = []
    for threads in (1, 2):
        env = gym.make_vec(
            "swarm_envs/Coverage-v1", num_envs=2, n_agents=20_000, threads=threads
        )
        law = DiffusionLaw.for_env(env)
        obs, _ = env.reset(seed=5)
        for _ in range(3):
            obs, *_ = env.step(law(obs))
        runs.append(env.positions)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_graph_v1_defaults_to_the_exact_node_mode():
    assert _env("swarm_envs/GraphCoverage-v1").task.action_mode == "node"
    assert _env("swarm_envs/GraphCoverage-v0").task.action_mode == "agent"


@pytest.mark.parametrize("domain", ["rooms", "obstacles", "maze"])
def test_domain_presets_keep_agents_in_free_space_on_every_face(domain):
    env = _env(n_agents=500, domain=domain)
    law = DiffusionLaw.for_env(env)
    obs, info = env.reset(seed=0)
    for _ in range(30):
        obs, _r, _term, _trunc, info = env.step(law(obs))
        assert env.observation_space.contains(obs)
    assert env.task.domain.contains(env.positions).all()
    assert np.isfinite(info["distance"]) and info["floor"] > 0
    target = env.task.target
    assert target.sum() == pytest.approx(1.0) and (target >= 0).all()
    vec = gym.make_vec(
        "swarm_envs/Coverage-v0", num_envs=2, n_agents=200, domain=domain
    )
    o, _ = vec.reset(seed=1)
    vec.step(DiffusionLaw.for_env(vec)(o))
    assert vec.task.domain.contains(vec.positions).all()
    par = coverage_v0.parallel_env(n_agents=50, domain=domain)
    o, _ = par.reset(seed=2)
    par.step(DiffusionLaw.for_env(par).act(o))
    assert par.task.domain.contains(par.positions).all()


def test_occupancy_array_and_polygon_domains_and_the_law_bound():
    free = np.ones((32, 32), bool)
    free[10:22, 10:22] = False  # a square obstacle
    env = _env(n_agents=400, domain=free)
    law = DiffusionLaw.for_env(env)
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        obs, *_ = env.step(law(obs))
    assert env.task.domain.contains(env.positions).all()
    f_min = env.task.domain.check_field(env.task.field)[0]
    assert law.c == pytest.approx(env.d_max * np.sqrt(f_min))
    assert np.all(env.task.target.reshape(8, 8)[3:5, 3:5] == 0)  # blocked cells
    outer = [(0, 0), (1, 0), (1, 1), (0, 1)]
    hole = [(0.4, 0.4), (0.6, 0.4), (0.6, 0.6), (0.4, 0.6)]
    poly = _env(n_agents=300, domain=[outer, hole])
    o, _ = poly.reset(seed=4)
    o, *_ = poly.step(DiffusionLaw.for_env(poly)(o))
    assert poly.task.domain.contains(poly.positions).all()


def test_domain_envs_pickle_and_render_walls():
    env = _env(n_agents=300, domain="rooms", render_mode="rgb_array")
    env.reset(seed=0)
    copy = pickle.loads(pickle.dumps(env))
    a = np.full(env.action_space.shape, 0.2, np.float32)
    env.step(a)
    copy.step(a)
    np.testing.assert_array_equal(env.positions, copy.positions)
    frame = env.render()
    grey = (np.abs(frame[..., 0].astype(int) - 89) <= 2) & (
        np.abs(frame[..., 1].astype(int) - 89) <= 2
    )
    assert grey.sum() > 500  # the wall between the rooms is drawn


def test_bad_domains():
    with pytest.raises(ValueError, match="unknown domain preset 'room'"):
        _env(domain="room")
    with pytest.raises(ValueError, match="free"):
        _env(domain=np.zeros((8, 8), bool))
    with pytest.raises(ValueError, match="domain_options given without a domain"):
        _env(domain_options={"door_width": 0.1})
    split = np.ones((16, 16), bool)
    split[:, 8] = False
    with pytest.raises(ValueError, match="piece"):
        _env(domain=split)


def test_free_cell_graph_of_a_domain():
    from swarm_envs.core.domain import Box
    from swarm_envs.core.domain_presets import as_domain
    from swarm_envs.core.graph import as_graph, free_cell_graph
    from swarm_envs.policies import GraphDiffusionLaw

    free = np.ones((8, 8), bool)
    free[2:6, 2:6] = False
    dom = as_domain(free, Box.unit(2))
    g = free_cell_graph(dom.grid(8))
    assert g.n_nodes == 48  # 64 cells less the 16 blocked
    assert dom.contains(g.positions).all()
    # every edge joins face neighbours, both free
    coo = g.adjacency.tocoo()
    d = np.abs(g.positions[coo.row] - g.positions[coo.col]).sum(1)
    np.testing.assert_allclose(d, 1 / 8)
    f = np.linspace(1, 2, g.n_nodes)
    mf = GraphDiffusionLaw.from_bounds(f, 1.0).mean_field(g, f)
    assert mf.residual(f / f.sum()) < 1e-12  # f / Σf is stationary on the free cells
    assert as_graph("free_cells", domain=free, shape=8).n_nodes == 48
    split = np.ones((8, 8), bool)
    split[:, 4] = False
    with pytest.raises(ValueError, match="piece"):
        as_graph("free_cells", domain=split, shape=8)
