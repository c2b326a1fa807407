"""Graph coverage env faces: ecosystem checkers, physics, determinism, bad input."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import matplotlib
import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, render_test

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import graph_coverage_v0
from swarm_envs.core import tv_floor
from swarm_envs.core.graph import GraphMeanField, held_rate_kernel, node_values
from swarm_envs.envs.graph_coverage import GraphCoverageEnv, GraphCoverageParallelEnv
from swarm_envs.policies import GraphDiffusionLaw

matplotlib.use("Agg")

SMALL = {"n_agents": 20, "max_steps": 25, "observations": ("field", "degree", "time")}
ENV_ID = "swarm_envs/GraphCoverage-v0"


def chi2_ok(counts: np.ndarray, p: np.ndarray) -> bool:
    """Pearson χ² under its null mean + 5 sd (cells with N p < 1e-9 must be empty)."""
    e = counts.sum() * p
    keep = e > 1e-9
    assert counts[~keep].sum() == 0
    dof = int(keep.sum()) - 1
    stat = ((counts[keep] - e[keep]) ** 2 / e[keep]).sum()
    return bool(stat < dof + 5 * np.sqrt(2 * dof))


# ---------------------------------------------------------------- checkers
def test_pettingzoo_api_checkers_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(graph_coverage_v0.parallel_env(**SMALL), num_cycles=60)
        api_test(graph_coverage_v0.env(**SMALL), num_cycles=60)
        parallel_api_test(
            graph_coverage_v0.parallel_env(
                graph="geometric", reward="difference", **SMALL
            ),
            num_cycles=30,
        )


def test_pettingzoo_render_test():
    render_test(
        lambda render_mode=None: graph_coverage_v0.env(render_mode=render_mode, **SMALL)
    )


@pytest.mark.parametrize("action_mode", ["agent", "node"])
def test_gymnasium_check_env_warnings_as_errors(action_mode):
    for env_id in (ENV_ID, ENV_ID.replace("-v0", "-v1")):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            # Gymnasium's notice that a newer version of the id exists (v1).
            warnings.filterwarnings("ignore", message=".*is out of date.*")
            env = gym.make(
                env_id, render_mode="rgb_array", action_mode=action_mode, **SMALL
            )
            check_env(env.unwrapped)
            env.close()


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(ENV_ID, **SMALL).unwrapped, warn=True)
    # Only SB3's style advice on a swarm-shaped (N, k) observation and a physical
    # [0, r_max] action box; the agent-slot adapter presents a flat, normalised face.
    for w in caught:
        msg = str(w.message)
        if "is out of date" in msg:  # Gymnasium: a newer version (v1) of the id exists
            continue
        assert "unconventional shape" in msg or "symmetric and normalized" in msg, msg


def test_make_without_import_and_registration_entry():
    env = gym.make("swarm_envs:swarm_envs/GraphCoverage-v0", **SMALL)
    assert isinstance(env.unwrapped, GraphCoverageEnv)
    obs, info = env.reset(seed=0)
    assert obs.shape == (20, 3) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert set(info) >= {"distance", "floor"}


# ------------------------------------------------------------------ physics
@pytest.mark.parametrize(
    ("graph", "action_mode"),
    [("grid", "agent"), ("grid", "node"), ("geometric", "agent")],
)
def test_long_law_runs_reach_the_sampling_floor(graph, action_mode):
    env = gym.make(
        ENV_ID, graph=graph, n_agents=1000, max_steps=1400, action_mode=action_mode
    )
    law = GraphDiffusionLaw.for_env(env)
    obs, info = env.reset(seed=11)
    assert info["distance"] > 0.9  # all agents start on one node
    tail = []
    for k in range(1400):
        obs, reward, terminated, truncated, info = env.step(law(obs))
        assert reward == -info["distance"] and not terminated
        if k >= 1200:
            tail.append(info["distance"])
    assert truncated
    floor = info["floor"]
    assert floor == pytest.approx(tv_floor(env.unwrapped.target, 1000))
    assert np.mean(tail) < 1.5 * floor, (np.mean(tail), floor)


def test_env_particles_follow_the_mean_field():
    """Node mode is exact: exp(t Q) p0; agent mode follows the held-rate kernel."""
    n = 6000
    base = {"graph": "grid", "graph_options": {"shape": 6}, "n_agents": n, "dt": 0.75}
    start = {"nodes": np.full(n, 7)}
    env_node = GraphCoverageEnv(action_mode="node", **base)
    env_agent = GraphCoverageEnv(action_mode="agent", **base)
    law = GraphDiffusionLaw.for_env(env_node)
    g = env_node.graph
    rates = law.node_rates(g, env_node.field_values)
    assert rates.max() == pytest.approx(env_node.r_max)
    p0 = np.eye(g.n_nodes)[7]
    steps = 6
    p_exact = GraphMeanField.diffusion(g, rates).evolve(p0, [steps * 0.75])[0]
    p_held = np.linalg.matrix_power(held_rate_kernel(g, rates, 0.75), steps) @ p0
    for env, p, other in ((env_node, p_exact, p_held), (env_agent, p_held, p_exact)):
        obs, _ = env.reset(seed=2, options=start)
        for _ in range(steps):
            obs, *_ = env.step(law(obs))
        counts = np.bincount(env.positions, minlength=g.n_nodes)
        assert chi2_ok(counts, p)
        assert not chi2_ok(counts, other)


def test_law_for_env_reads_layout_and_bound():
    env = graph_coverage_v0.parallel_env(
        graph="grid",
        field="gaussian_mixture",
        n_agents=50,
        r_max=3.0,
        observations=("time", "field"),
    )
    law = GraphDiffusionLaw.for_env(env)
    f = env.field_values
    assert law.c == pytest.approx(3.0 * f.min())
    assert law.observations == ("time", "field")
    obs, _ = env.reset(seed=0)
    acts = law.act(obs)
    assert set(acts) == set(env.agents)
    nodes = env.positions
    assert nodes.shape == (50,) and nodes.dtype.kind == "i"
    a0 = acts["agent_0"]
    assert a0.shape == (1,) and a0[0] == pytest.approx(law.c / f[nodes[0]], rel=1e-6)
    assert obs["agent_3"][1] == np.float32(f[nodes[3]])
    assert env.active.all() and env.state().sum() == pytest.approx(1.0)
    assert all(o[0] == 0.0 for o in obs.values())  # time t / T at reset
    obs, *_ = env.step(acts)
    assert obs["agent_0"][0] == np.float32(1 / env.max_steps)
    # The AEC face reaches the same base env.
    aec = graph_coverage_v0.env(n_agents=5)
    assert GraphDiffusionLaw.for_env(aec).c == pytest.approx(
        aec.unwrapped.field_values.min()
    )


def test_difference_reward_is_the_chi2_marginal():
    env = graph_coverage_v0.parallel_env(
        n_agents=300, reward="difference", init="uniform"
    )
    obs, _ = env.reset(seed=4)
    _, rew, *_ = env.step(GraphDiffusionLaw.for_env(env).act(obs))
    q = env.state().astype(np.float64)
    p = env.target
    nodes = env.positions
    r = np.array([rew[a] for a in env.agents])
    np.testing.assert_allclose(r, -(q[nodes] / p[nodes] - 1.0), rtol=1e-5)
    chi2 = ((q - p) ** 2 / p).sum()
    assert r.mean() == pytest.approx(-chi2, rel=1e-4)
    gym_env = GraphCoverageEnv(n_agents=300, reward="difference")
    gym_env.reset(seed=0)
    _, shared, *_, info = gym_env.step(np.ones((300, 1)))
    assert info["agent_rewards"].shape == (300,) and shared == -info["distance"]


def test_graph_inputs_networkx_and_matrix():
    g = nx.karate_club_graph()
    f = np.linspace(1.0, 2.0, g.number_of_nodes())
    env = GraphCoverageEnv(
        graph=g, field=f, n_agents=100, observations=("field", "degree")
    )
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[:, 0], f[env.positions].astype(np.float32))
    adj = sp.csr_matrix(nx.to_scipy_sparse_array(g, weight=None))
    env2 = GraphCoverageEnv(graph=adj, field=f, n_agents=100)
    assert env2.graph.n_nodes == 34 and not env2.graph.weighted
    # Degree observations are the weighted degree of the node.
    np.testing.assert_allclose(obs[:, 1], env.graph.strength[env.positions])
    env3 = GraphCoverageEnv(
        graph="geometric",
        graph_options={"n_nodes": 30, "radius": 0.4},
        field=lambda x: 1.0 + x[:, 0],
        n_agents=10,
    )
    np.testing.assert_allclose(env3.field_values, 1.0 + env3.graph.positions[:, 0])


# -------------------------------------------------------------- determinism
def _rollout(make, seed, steps=200):
    env = make()
    env.action_space.seed(seed)
    env.reset(seed=seed)
    hist = []
    for _ in range(steps):
        env.step(env.action_space.sample())
        hist.append(env.unwrapped.positions.copy())
    return np.array(hist)


def _rollout_parallel(seed, steps=150):
    env = graph_coverage_v0.parallel_env(n_agents=40, graph="geometric", max_steps=500)
    law = GraphDiffusionLaw.for_env(env)
    obs, _ = env.reset(seed=seed)
    hist = []
    for _ in range(steps):
        obs, rew, *_ = env.step(law.act(obs))
        hist.append((env.positions.copy(), rew["agent_0"]))
    return hist


def test_determinism_over_many_steps():
    def make():
        return gym.make(ENV_ID, n_agents=64, max_steps=500)

    a, b, c = _rollout(make, 3), _rollout(make, 3), _rollout(make, 4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    p1, p2, p3 = _rollout_parallel(7), _rollout_parallel(7), _rollout_parallel(8)
    assert all(
        np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(p1, p2, strict=True)
    )
    assert any(not np.array_equal(x[0], y[0]) for x, y in zip(p1, p3, strict=True))
    # Resetting with the same seed replays the same episode on the same env.
    env = graph_coverage_v0.parallel_env(n_agents=10)
    env.reset(seed=1)
    first = env.positions.copy()
    env.step({a: np.array([1.0]) for a in env.agents})
    env.reset(seed=1)
    np.testing.assert_array_equal(env.positions, first)


def test_pickle_roundtrip():
    env = GraphCoverageEnv(n_agents=30)
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    act = np.full((30, 1), 0.5, dtype=np.float32)
    o1 = env.step(act)[0]
    o2 = clone.step(act)[0]
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(env.positions, clone.positions)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"graph": np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]]), "field": [1, 1, 1]},
            "disconnected",
        ),
        ({"field": np.ones(7)}, r"shape \(7,\) but the graph has 100 nodes"),
        ({"field": lambda x: x[:, 0] - 0.5}, "strictly positive.*minimum"),
        (
            {"graph": nx.path_graph(4), "field": "case1"},
            "needs a graph embedded in a box",
        ),
        ({"n_agents": 0}, "n_agents"),
        ({"n_agents": 2.5}, "n_agents"),
        ({"r_max": -1.0}, "r_max"),
        ({"dt": float("nan")}, "dt"),
        ({"max_steps": 0}, "max_steps"),
        ({"metric": "emd"}, "unknown metric"),
        ({"observations": ("field", "gradient")}, "unknown observation 'gradient'"),
        ({"observations": ()}, "at least one"),
        ({"init": "corner"}, "init must be"),
        ({"init": np.ones(3)}, "init probabilities"),
        ({"action_mode": "swarm"}, "action_mode"),
        ({"reward": "team"}, "reward must be"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"graph": "grid", "graph_options": {"rows": 3}}, "bad options"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GraphCoverageEnv(**kwargs)


def test_bad_actions_and_agents():
    env = GraphCoverageEnv(n_agents=8)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.full((8, 1), np.nan))
    with pytest.raises(ValueError, match=r"shape \(8, 1\)"):
        env.step(np.ones((7, 1)))
    with pytest.raises(ValueError, match="numeric"):
        env.step(np.array([["a"]] * 8))
    with pytest.raises(ValueError, match="options\\['nodes'\\]"):
        env.reset(options={"nodes": np.full(8, 100)})
    # Finite out-of-range actions are clipped to [0, r_max].
    a, b = GraphCoverageEnv(n_agents=50), GraphCoverageEnv(n_agents=50)
    a.reset(seed=5)
    b.reset(seed=5)
    a.step(np.full((50, 1), 7.0))
    b.step(np.full((50, 1), a.r_max))
    np.testing.assert_array_equal(a.positions, b.positions)
    a.step(np.full((50, 1), -3.0))
    assert a.task.swarm.last_jumps == 0

    par = graph_coverage_v0.parallel_env(n_agents=3, max_steps=2)
    par.reset(seed=0)
    ok = {f"agent_{i}": np.array([0.5], np.float32) for i in range(3)}
    with pytest.raises(ValueError, match="unknown agent id"):
        par.step({**ok, "agent_9": np.array([0.5])})
    with pytest.raises(ValueError, match="missing agent"):
        par.step({k: v for k, v in ok.items() if k != "agent_1"})
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        par.step({**ok, "agent_0": np.array([0.5, 0.5])})
    with pytest.raises(ValueError, match="unknown agent 'robot_0'"):
        par.observation_space("robot_0")
    par.step(ok)
    _, _, _, trunc, _ = par.step(ok)
    assert all(trunc.values()) and par.agents == []
    with pytest.raises(ValueError, match="episode is over"):
        par.step(ok)


def test_law_bad_input():
    law = GraphDiffusionLaw(1.0, observations=("degree", "field"))
    with pytest.raises(ValueError, match=r"shape \(n, 2\)"):
        law(np.ones((3, 1)))
    with pytest.raises(ValueError, match="> 0"):
        law(np.array([[4.0, 0.0]]))
    with pytest.raises(ValueError, match="NaN"):
        law(np.array([[4.0, np.nan]]))
    with pytest.raises(ValueError, match="needs the 'field'"):
        GraphDiffusionLaw(1.0, observations=("degree",))
    with pytest.raises(ValueError, match="c must be > 0"):
        GraphDiffusionLaw(0.0)
    with pytest.raises(ValueError, match="not a swarm_envs env"):
        GraphDiffusionLaw.for_env(object())
    np.testing.assert_allclose(law(np.array([4.0, 0.5])), [2.0])


# ------------------------------------------------------------------- render
def test_render_frames():
    env = GraphCoverageEnv(n_agents=200, graph="geometric", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.step(np.ones((200, 1)))
    assert not np.array_equal(frame, env.render())  # the occupancy changed
    env.close()
    human = GraphCoverageEnv(n_agents=10, render_mode="human")
    human.reset(seed=0)
    assert human.render() is None
    human.close()
    env_nx = GraphCoverageEnv(
        graph=nx.cycle_graph(6),
        field=np.arange(1.0, 7.0),
        n_agents=10,
        render_mode="rgb_array",
    )
    env_nx.reset(seed=0)
    assert env_nx.render().shape[2] == 3  # no positions: spectral layout


def test_convergence_figure():
    from swarm_envs.core.graph import lattice_graph
    from swarm_envs.render.graph import convergence_figure

    g = lattice_graph((4, 4))
    fig = convergence_figure(
        g, np.linspace(1.0, 3.0, 16), n_agents=200, t_max=30.0, n_points=7
    )
    lines = fig.axes[0].get_lines()
    law, particles, mh = (ln.get_ydata() for ln in lines[:3])
    assert law[0] > 0.5 and law[-1] < 0.3 * law[0]  # the law's mean field converges
    assert mh[-1] < law[-1]  # Metropolis–Hastings (neighbour values) is faster
    assert len(particles) == 7


def test_node_field_matches_box_field_on_grid():
    env = GraphCoverageEnv(field="case1", graph="grid", graph_options={"shape": 12})
    np.testing.assert_array_equal(env.field_values, node_values(env.graph, "case1"))
    assert isinstance(env, GraphCoverageEnv) and not isinstance(
        env, GraphCoverageParallelEnv
    )
