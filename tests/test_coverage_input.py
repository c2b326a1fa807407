"""Bad input raises ValueError naming the agent or field; finite excess is clipped."""

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401
from swarm_envs import coverage_v0
from swarm_envs.core import as_field
from swarm_envs.envs.coverage import CoverageEnv
from swarm_envs.wrappers import AgentVecEnv

KW = {"n_agents": 6, "max_steps": 20}


@pytest.fixture
def par():
    env = coverage_v0.parallel_env(**KW)
    env.reset(seed=0)
    return env


def _acts(env, value=0.1):
    return {a: np.full(4, value, dtype=np.float32) for a in env.agents}


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize(
    ("col", "name"), [(0, "diffusion"), (2, "drift"), (3, "switching")]
)
def test_parallel_nonfinite_names_agent_and_control(par, bad, col, name):
    acts = _acts(par)
    acts["agent_4"] = acts["agent_4"].copy()
    acts["agent_4"][col] = bad
    with pytest.raises(ValueError, match=rf"agent_4 .*{name}"):
        par.step(acts)


def test_parallel_wrong_shape_missing_unknown(par):
    acts = _acts(par)
    acts["agent_2"] = np.zeros(3)
    with pytest.raises(ValueError, match=r"agent_2 has shape \(3,\)"):
        par.step(acts)
    acts = _acts(par)
    acts["agent_1"] = "fast"
    with pytest.raises(ValueError, match="agent_1 must be numeric"):
        par.step(acts)
    acts = _acts(par)
    del acts["agent_5"]
    with pytest.raises(ValueError, match=r"missing agent.*agent_5"):
        par.step(acts)
    acts = _acts(par)
    acts["agent_77"] = np.zeros(4)
    with pytest.raises(ValueError, match=r"unknown agent.*agent_77"):
        par.step(acts)
    with pytest.raises(ValueError, match="dict"):
        par.step([np.zeros(4)] * 6)
    with pytest.raises(ValueError, match="unknown agent 'bob'"):
        par.action_space("bob")
    with pytest.raises(ValueError, match="unknown agent 'agent_6'"):
        par.observation_space("agent_6")


def test_aec_nonfinite_names_agent():
    # Refused when agent_3 acts (not later, when the env steps): nothing is stored,
    # and agent_3 can act again.
    env = coverage_v0.env(**KW)
    env.reset(seed=0)
    for i, agent in enumerate(env.agent_iter(6)):
        if i == 3:
            with pytest.raises(ValueError, match="agent_3 contains nan in diffusion"):
                env.step(np.full(4, np.nan, dtype=np.float32))
            assert env.agent_selection == agent
        env.step(np.full(4, 0.1, dtype=np.float32))


def test_gym_and_vector_bad_actions():
    env = gym.make("swarm_envs/Coverage-v0", **KW)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(6, 4\).*got \(6, 3\)"):
        env.step(np.zeros((6, 3)))
    a = np.zeros((6, 4))
    a[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"agent 2 contains nan in drift\[0\]"):
        env.step(a)
    with pytest.raises(ValueError, match="numeric"):
        env.step(np.full((6, 4), "x"))
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, **KW)
    vec.reset(seed=0)
    a = np.zeros((2, 6, 4))
    a[1, 4, 3] = np.inf
    with pytest.raises(
        ValueError, match=r"agent 4 of swarm 1 contains inf in switching"
    ):
        vec.step(a)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((6, 4)))
    with pytest.raises(ValueError, match="one integer"):
        vec.reset(seed=[1, 2])


def test_agent_vec_bad_actions():
    env = AgentVecEnv(2, **KW)
    env.reset()
    a = np.zeros((12, 4), dtype=np.float32)
    a[7, 0] = np.nan
    env.step_async(a)
    with pytest.raises(ValueError, match=r"slot 7 \(agent 1 of swarm 1\).*diffusion"):
        env.step_wait()
    env.step_async(np.zeros((6, 4)))
    with pytest.raises(ValueError, match=r"shape \(12, 4\)"):
        env.step_wait()
    with pytest.raises(ValueError, match="out of range"):
        env.get_attr("dim", indices=[12])


def test_finite_out_of_range_actions_are_clipped():
    """D = 50, a = ±1e30 (float64) and H = −3 act exactly as d_max, ±v_max and 0."""
    env = coverage_v0.parallel_env(**KW)
    ref = coverage_v0.parallel_env(**KW)
    env.reset(seed=3)
    ref.reset(seed=3)
    lo, hi = env.action_space("agent_0").low, env.action_space("agent_0").high
    for t in range(5):
        wild = np.array([50.0, 1e30 * (-1) ** t, -1e30, -3.0])
        tame = np.clip(wild, lo, hi).astype(np.float32)
        _o1, r1, *_ = env.step(dict.fromkeys(env.agents, wild))
        _o2, r2, *_ = ref.step(dict.fromkeys(ref.agents, tame))
        np.testing.assert_array_equal(env.positions, ref.positions)
        assert r1 == r2
    # AgentVecEnv: normalised actions beyond ±1 clip to ±1.
    a1, a2 = AgentVecEnv(1, **KW), AgentVecEnv(1, **KW)
    for e in (a1, a2):
        e.seed(0)
        e.reset()
    a1.step_async(np.full((6, 4), 7.0))
    a2.step_async(np.ones((6, 4)))
    a1.step_wait()
    a2.step_wait()
    np.testing.assert_array_equal(a1.positions, a2.positions)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"n_agents": 0}, "n_agents"),
        ({"n_agents": 2.5}, "n_agents"),
        ({"d_max": -1.0}, "d_max"),
        ({"v_max": np.nan}, "v_max"),
        ({"h_max": 0.0}, "h_max"),
        ({"k": -1.0}, "k"),
        ({"dt": 0.0}, "dt"),
        ({"max_steps": 0}, "max_steps"),
        ({"metric": "emd"}, "unknown metric"),
        ({"reward": "team"}, "unknown reward"),
        ({"init": "corner"}, "unknown init"),
        ({"init_std": 0.0}, "init_std"),
        ({"controls": ("diffusion", "jump")}, "unknown control 'jump'"),
        ({"controls": ()}, "controls must name"),
        ({"observations": ("field", "field")}, "duplicates"),
        ({"observations": ("colour",)}, "unknown observation"),
        ({"field": "nope"}, "unknown field preset"),
        ({"field": as_field("sin"), "dim": 1}, "disagrees"),
        ({"dim": 4}, "dim must be 1, 2 or 3"),
        ({"metric_grid": (8, 0)}, "metric_grid"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"field": {"a": 1}}, "field must be"),
    ],
)
def test_bad_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        CoverageEnv(n_agents=kw.pop("n_agents", 5), **kw)


def test_non_positive_field_array_names_minimum_and_place():
    values = np.ones((5, 5))
    values[1, 3] = -0.2
    with pytest.raises(ValueError, match=r"minimum is -0.2 at x = \[0.25, 0.75\]"):
        coverage_v0.parallel_env(n_agents=4, field=values)


def test_max_cycles_alias_conflict_and_bad_reset_positions():
    assert coverage_v0.parallel_env(n_agents=3, max_cycles=9).max_steps == 9
    with pytest.raises(ValueError, match="disagree"):
        coverage_v0.parallel_env(n_agents=3, max_cycles=9, max_steps=5)
    env = coverage_v0.parallel_env(n_agents=3)
    with pytest.raises(ValueError, match=r"positions must have shape \(3, 2\)"):
        env.reset(seed=0, options={"positions": np.zeros((4, 2))})
    with pytest.raises(ValueError, match="must lie in"):
        env.reset(seed=0, options={"positions": np.full((3, 2), 1.5)})
    with pytest.raises(ValueError, match="NaN"):
        env.reset(seed=0, options={"positions": np.full((3, 2), np.nan)})
    start = np.array([[0.1, 0.2], [0.3, 0.4], [0.9, 0.9]])
    env.reset(seed=0, options={"positions": start})
    np.testing.assert_allclose(env.positions, start, rtol=1e-7)
