"""Every coverage face is a shell over one simulator: same seed + actions → same run."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401
from swarm_envs import coverage_v0
from swarm_envs.core import CoverageMetric
from swarm_envs.policies import AdvectionDiffusionLaw, DiffusionLaw, ReactionLaw
from swarm_envs.testing import determinism_test
from swarm_envs.wrappers import AgentVecEnv

N = 10
KW = {"n_agents": N, "max_steps": 40}

FACES = {
    "parallel": lambda **kw: coverage_v0.parallel_env(**{**KW, **kw}),
    "aec": lambda **kw: coverage_v0.env(**{**KW, **kw}),
    "gym": lambda **kw: gym.make("swarm_envs/Coverage-v0", **{**KW, **kw}),
    "vector": lambda **kw: gym.make_vec(
        "swarm_envs/Coverage-v0", num_envs=2, **{**KW, **kw}
    ),
    "agent_vec": lambda **kw: AgentVecEnv(2, **{**KW, **kw}),
}


@pytest.mark.parametrize("face", list(FACES))
def test_multi_step_determinism(face):
    # 100 steps cross two episode ends (max_steps = 40); seed 43 must differ.
    kw = {"observations": ("field", "state", "time")}
    determinism_test(lambda: FACES[face](**kw), n_steps=100, seed=42)


def _quarter_actions(rng, steps, n, m):
    """Normalised actions on a grid of quarters: their physical values are exact."""
    return rng.integers(-4, 5, size=(steps, n, m)).astype(np.float32) / 4


def _physical(u, env):
    lo, hi = env.task.act_low, env.task.act_high
    return (lo + (u + 1) * (hi - lo) / 2).astype(np.float32)


@pytest.mark.parametrize("reward", ["distance", "difference", "improvement"])
def test_faces_give_identical_trajectories(reward):
    kw = {
        **KW,
        "reward": reward,
        "observations": ("field", "gradient", "state", "time"),
    }
    par = coverage_v0.parallel_env(**kw)
    single = gym.make("swarm_envs/Coverage-v0", **kw)
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=1, **kw)
    agent = AgentVecEnv(1, version=0, **kw)  # the v0 faces above (default: v2)
    u = _quarter_actions(np.random.default_rng(3), 25, N, 4)
    phys = _physical(u, par)

    obs_p, _ = par.reset(seed=7)
    obs_s, _ = single.reset(seed=7)
    obs_v, _ = vec.reset(seed=7)
    agent.seed(7)
    obs_a = agent.reset()
    first = np.stack([obs_p[a] for a in par.agents])
    for other in (obs_s, obs_v[0], obs_a):
        np.testing.assert_array_equal(first, other)

    for t in range(len(u)):
        acts = dict(zip(par.agents, phys[t]))
        o_p, r_p, *_, i_p = par.step(acts)
        o_s, r_s, _, _, i_s = single.step(phys[t])
        o_v, r_v, _, _, i_v = vec.step(phys[t][None])
        agent.step_async(u[t])
        o_a, r_a, _, i_a = agent.step_wait()
        pos = par.positions
        np.testing.assert_array_equal(pos, single.unwrapped.positions)
        np.testing.assert_array_equal(pos, vec.unwrapped.positions[0])
        np.testing.assert_array_equal(pos, agent.positions[0])
        o_p = np.stack([o_p[a] for a in par.possible_agents])
        for other in (o_s, o_v[0], o_a):
            np.testing.assert_array_equal(o_p, other)
        r_p = np.array([r_p[a] for a in par.possible_agents])
        if reward == "difference":
            np.testing.assert_allclose(r_p, i_s["agent_rewards"], rtol=1e-6)
            np.testing.assert_allclose(r_p, r_a, rtol=1e-6)
            np.testing.assert_allclose(r_s, r_v[0])
        else:
            np.testing.assert_allclose(r_p, r_s, rtol=1e-12)
            np.testing.assert_allclose(r_p, r_v[0], rtol=1e-12)
            np.testing.assert_allclose(r_p, r_a, rtol=1e-6)
        d = i_p["agent_0"]["distance"]
        assert d == i_s["distance"] == i_v["distance"][0] == i_a[0]["distance"]


def test_vector_swarms_are_independent():
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=3, **KW)
    vec.reset(seed=0)
    for _ in range(5):
        vec.step(vec.action_space.sample())
    pos = vec.unwrapped.positions
    assert pos.shape == (3, N, 2)
    assert not np.array_equal(pos[0], pos[1]) and not np.array_equal(pos[1], pos[2])


@pytest.mark.parametrize("face", list(FACES))
def test_infos_positions_active_and_laws_on_every_face(face):
    env = FACES[face](observations=("field", "gradient"))
    if face == "agent_vec":
        env.seed(0)
        obs = env.reset()
        infos = env.reset_infos
    elif face == "aec":
        env.reset(seed=0)
        obs = None
        infos = env.infos
    else:
        obs, infos = env.reset(seed=0)
    if face == "gym":  # Gymnasium 1.x wrappers do not forward attributes
        pos, active = env.get_wrapper_attr("positions"), env.unwrapped.active
    else:
        pos, active = env.positions, env.active
    b = 2 if face in ("vector", "agent_vec") else 1
    assert pos.shape == ((b, N, 2) if b > 1 else (N, 2))
    assert active.shape == pos.shape[:-1] and active.dtype == bool and active.all()
    # distance and floor are in the infos and agree with an independent metric.
    metric = CoverageMetric(env.unwrapped.field, 8, "tv")
    expect = metric(pos.reshape(b, N, 2)).ravel()
    if face in ("parallel", "aec"):
        info = infos["agent_0"]
        got = [info["distance"]]
    elif face == "gym":
        info = infos
        got = [info["distance"]]
    elif face == "vector":
        info = {"floor": infos["floor"][0]}
        got = infos["distance"]
    else:
        info = infos[0]
        got = [infos[0]["distance"], infos[N]["distance"]]
    np.testing.assert_allclose(got, expect, rtol=1e-12)
    assert info["floor"] == pytest.approx(metric.floor(N))
    # The analytic laws build for every face (through wrappers too).
    laws = [
        DiffusionLaw.for_env(env),
        AdvectionDiffusionLaw.for_env(env),
        ReactionLaw.for_env(env),
    ]
    field = env.unwrapped.field
    assert laws[0].c == pytest.approx(1.0 * np.sqrt(field.min))
    assert laws[1].controls == ("diffusion", "drift", "switching")
    if face == "parallel":
        for law in laws:
            acts = law.act(obs)
            assert all(acts[a] in env.action_space(a) for a in env.agents)
            env.step(acts)


def test_law_runs_on_agent_vec_env_through_normalisation():
    env = AgentVecEnv(1, **KW, version=0, reward="distance")  # coverage_v0 below
    par = coverage_v0.parallel_env(**KW)
    law = DiffusionLaw.for_env(env)  # emits AgentVecEnv's normalised actions
    law_par = DiffusionLaw.for_env(par)  # physical actions
    assert law.c == law_par.c
    env.seed(5)
    obs = env.reset()
    par_obs, _ = par.reset(seed=5)
    for _ in range(5):
        u = law(obs)
        assert np.all(np.abs(u) <= 1)
        phys = law_par(obs)
        np.testing.assert_allclose(env.physical_actions(u), phys, atol=1e-6)
        np.testing.assert_allclose(env.normalize_actions(phys), u, atol=1e-6)
        env.step_async(u)
        obs, _rew, *_ = env.step_wait()
        par_obs, _par_rew, *_ = par.step(law_par.act(par_obs))
        np.testing.assert_allclose(env.positions[0], par.positions, atol=1e-5)


@pytest.mark.parametrize("face", list(FACES))
def test_pickle_and_deepcopy_continue_identically(face):
    env = FACES[face]()
    rng = np.random.default_rng(0)
    if face == "agent_vec":
        env.seed(1)
        env.reset()
    else:
        env.reset(seed=1)

    def act():
        if face == "parallel":
            return {a: env.action_space(a).low for a in env.agents}
        if face == "aec":
            return env.action_space(env.agent_selection).high / 2
        if face == "agent_vec":
            return rng.uniform(-1, 1, (env.num_envs, 4)).astype(np.float32)
        return env.action_space.high / 2

    def step(e, a):
        if face == "agent_vec":
            e.step_async(a)
            return e.step_wait()
        return e.step(a)

    for _ in range(3):
        step(env, act())
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    for _ in range(4):
        a = act()
        step(env, a)
        for c in clones:
            step(c, a)
            np.testing.assert_array_equal(
                c.unwrapped.positions, env.unwrapped.positions
            )
    for e in [env, *clones]:
        e.close()


@pytest.mark.parametrize("face", list(FACES))
def test_close_twice(face):
    env = FACES[face](render_mode="rgb_array")
    if face == "agent_vec":
        env.reset()
    else:
        env.reset(seed=0)
    frame = env.render()
    if face == "vector":
        frame = frame[0]
    assert frame.dtype == np.uint8 and frame.ndim == 3
    env.close()
    env.close()
