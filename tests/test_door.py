"""The contract's door: the same bad input gets the same error on every face.

Issue 27: actions (dtype, shape, finiteness, bounds), reset options (keys, kinds)
and seeds, episode state (step before reset, step after the end, in every autoreset
mode), with the same exception types and messages everywhere, the RLlib agent-slot
env included; a refused call leaves the env as it was. Also the checker other
people run on their own configs, ``swarm_envs.testing.check_door``, and the
PettingZoo face's observation rows without reference counting (issue 24).
"""

import inspect
import pickle

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import EpisodeOver, ResetNeeded, coverage_v0, graph_coverage_v0
from swarm_envs.envs import parallel_env
from swarm_envs.testing import DoorError, check_door, state_of, step_env
from swarm_envs.wrappers import AgentVecEnv
from swarm_envs.wrappers.agent_slot_vector_env import AgentSlotVectorEnv

K = {"n_agents": 6, "max_steps": 3}


def _faces(task="coverage"):
    """Every face of a task, fresh: (name, env)."""
    gid = (
        "swarm_envs/Coverage-v0"
        if task == "coverage"
        else "swarm_envs/GraphCoverage-v0"
    )
    mod = coverage_v0 if task == "coverage" else graph_coverage_v0
    faces = [
        ("Env", gym.make(gid, **K).unwrapped),
        ("VectorEnv", gym.make_vec(gid, num_envs=2, **K)),
        ("parallel", mod.parallel_env(**K)),
        ("AEC", mod.env(**K)),
        ("AgentVecEnv", AgentVecEnv(2, task=task, **K)),
    ]
    if task == "coverage":
        faces.append(("agent slots", AgentSlotVectorEnv(2, **K)))
    return faces


def _good(env):
    name = type(env).__name__
    if hasattr(env, "possible_agents") and not hasattr(env, "agent_selection"):
        return {a: env.action_space(a).sample() for a in env.possible_agents}
    if "AEC" in name or hasattr(env, "agent_selection"):
        return env.action_space("agent_0").sample()
    if isinstance(env, AgentVecEnv):
        return np.zeros((env.num_envs, env.action_space.shape[0]), np.float32)
    return env.action_space.sample()


def _with_dtype(good, dtype):
    if isinstance(good, dict):
        return {a: np.asarray(v).astype(dtype) for a, v in good.items()}
    return np.asarray(good).astype(dtype)


def _reset(env, **kw):
    if isinstance(env, AgentVecEnv):
        return env.reset()
    return env.reset(**kw)


def _error(call):
    try:
        call()
    except Exception as e:
        return type(e), str(e)
    return None, None


@pytest.mark.parametrize("task", ["coverage", "graph_coverage"])
def test_step_before_reset_is_the_same_error_everywhere(task):
    errors = {n: _error(lambda e=e: step_env(e, _good(e))) for n, e in _faces(task)}
    for name, (kind, msg) in errors.items():
        assert kind is ResetNeeded, name
        assert msg == "step() called before reset(); call reset() first", name


@pytest.mark.parametrize("task", ["coverage", "graph_coverage"])
@pytest.mark.parametrize(
    ("dtype", "words"),
    [(bool, "booleans (dtype bool)"), (np.complex128, "complex numbers")],
)
def test_boolean_and_complex_actions_are_refused_everywhere(task, dtype, words):
    for name, env in _faces(task):
        _reset(env, seed=0)
        before = state_of(env)
        bad = _with_dtype(_good(env), dtype)
        with pytest.raises(TypeError, match="must be numeric") as err:
            step_env(env, bad)
        assert words in str(err.value), name
        assert isinstance(err.value, ValueError), name  # (ArgumentTypeError)
        assert pickle.dumps(before) == pickle.dumps(state_of(env)), name


def test_reset_option_errors_are_the_same_everywhere():
    for name, env in _faces():
        if isinstance(env, AgentVecEnv):
            continue  # (SB3's reset takes no options)
        with pytest.raises(TypeError, match="reset options must be a dict, got list"):
            env.reset(seed=0, options=[{"positions": 1}])
        with pytest.raises(TypeError, match="did you mean 'positions'") as e:
            env.reset(seed=0, options={"position": np.zeros((6, 2))})
        assert isinstance(e.value, ValueError), name
        for seed in (-3, 1.5, "7", [1, 2]):
            with pytest.raises(ValueError, match="seed must be one integer ≥ 0"):
                env.reset(seed=seed)


def test_the_agent_slot_env_keeps_the_contract():
    env = AgentSlotVectorEnv(2, **K)
    a = np.zeros((12, 4), np.float32)
    with pytest.raises(ResetNeeded):
        env.step(a)  # (it used to step all agents at the centre)
    with pytest.raises(TypeError, match="did you mean 'positions'"):
        env.reset(seed=0, options={"positons": np.full((6, 2), 0.5)})
    with pytest.raises(TypeError, match="must be a dict"):
        env.reset(seed=0, options=[1])  # (it raised AttributeError)
    env.reset(seed=0, options={"positions": np.full((6, 2), 0.25)})
    np.testing.assert_array_equal(env.positions, 0.25)
    with pytest.raises(TypeError, match="booleans"):
        env.step(a.astype(bool))
    b = a.copy()
    b[7, 2] = np.nan
    with pytest.raises(ValueError, match=r"slot 7 \(agent 1 of swarm 1\).*drift"):
        env.step(b)
    check_door(lambda: AgentSlotVectorEnv(2, **K))


@pytest.mark.parametrize("task", ["Coverage", "GraphCoverage"])
def test_disabled_autoreset_refuses_to_step_an_ended_swarm(task):
    env = gym.make_vec(
        f"swarm_envs/{task}-v0", num_envs=2, autoreset_mode="disabled", **K
    )
    env.reset(seed=0)
    a = env.action_space.sample()
    for _ in range(3):
        env.step(a)
    before = state_of(env)
    with pytest.raises(
        EpisodeOver, match=r"the episode is over for swarm\(s\) \[0, 1\]"
    ):
        env.step(a)
    assert pickle.dumps(before) == pickle.dumps(state_of(env))
    env.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(EpisodeOver, match=r"swarm\(s\) \[1\]"):
        env.step(a)
    env.reset(options={"reset_mask": np.array([False, True])})
    env.step(a)  # every swarm runs again
    with pytest.raises(TypeError, match="reset_mask"):
        env.reset(options={"reset_mask": [1, 0]})


def test_episode_over_on_the_pettingzoo_faces():
    env = coverage_v0.env(**K)
    env.reset(seed=0)
    for _ in range(3 * 6):
        env.step(np.zeros(4, np.float32))
    with pytest.raises(EpisodeOver, match="step\\(None\\) to remove it"):
        env.step(np.zeros(4, np.float32))  # (upstream: an empty AssertionError)
    for _ in env.agent_iter():
        env.step(None)
    with pytest.raises(EpisodeOver, match="the episode is over"):
        env.step(None)  # (upstream only warns)


def test_a_refused_reset_leaves_the_generator_as_it_was():
    env = gym.make("swarm_envs/Coverage-v0", **K).unwrapped
    ref = gym.make("swarm_envs/Coverage-v0", **K).unwrapped
    env.reset(seed=3)
    ref.reset(seed=3)
    a = np.full((6, 4), 0.5, np.float32)
    env.step(a)
    ref.step(a)
    with pytest.raises(ValueError, match="positions"):
        env.reset(seed=99, options={"positions": np.full((6, 2), np.nan)})
    with pytest.raises(ValueError, match="must lie in"):
        env.reset(options={"positions": np.full((6, 2), 7.0)})
    out, ref_out = env.step(a), ref.step(a)  # the episode goes on as if untouched
    np.testing.assert_array_equal(out[0], ref_out[0])
    np.testing.assert_array_equal(env.positions, ref.positions)


def test_aec_refuses_an_action_when_its_agent_acts():
    env = graph_coverage_v0.env(**K)
    env.reset(seed=0)
    env.step(np.ones(1, np.float32))
    agent = env.agent_selection
    with pytest.raises(TypeError, match=f"action of {agent} must be numeric"):
        env.step(np.array([True]))
    assert env.agent_selection == agent  # nothing stored, nothing advanced
    with pytest.raises(ValueError, match=rf"action of {agent} has shape \(2,\)"):
        env.step(np.ones(2, np.float32))


# ------------------------------------------------------------------- the checker
CHECKED = {
    "Env": lambda: gym.make("swarm_envs/Coverage-v0", **K),
    "VectorEnv next_step": lambda: gym.make_vec(
        "swarm_envs/Coverage-v0", num_envs=2, **K
    ),
    "VectorEnv same_step": lambda: gym.make_vec(
        "swarm_envs/Coverage-v1", num_envs=2, autoreset_mode="same_step", **K
    ),
    "VectorEnv disabled": lambda: gym.make_vec(
        "swarm_envs/Coverage-v0", num_envs=2, autoreset_mode="disabled", **K
    ),
    "VectorEnv flat, rooms": lambda: gym.make_vec(
        "swarm_envs/Coverage-v1", num_envs=2, flatten=True, domain="rooms", **K
    ),
    "parallel": lambda: coverage_v0.parallel_env(**K),
    "AEC": lambda: coverage_v0.env(**K),
    "AgentVecEnv": lambda: AgentVecEnv(2, **K),
    "v2 Env": lambda: gym.make("swarm_envs/Coverage-v2", **K),
    "v2 VectorEnv disabled, rooms": lambda: gym.make_vec(
        "swarm_envs/Coverage-v2",
        num_envs=2,
        autoreset_mode="disabled",
        domain="rooms",
        **K,
    ),
    "v2 AgentVecEnv": lambda: AgentVecEnv(2, version=2, **K),
    "graph Env": lambda: gym.make("swarm_envs/GraphCoverage-v0", **K),
    "graph VectorEnv node": lambda: gym.make_vec(
        "swarm_envs/GraphCoverage-v1", num_envs=2, **K
    ),
    "graph parallel": lambda: graph_coverage_v0.parallel_env(**K),
    "graph AEC": lambda: graph_coverage_v0.env(**K),
    "graph AgentVecEnv": lambda: AgentVecEnv(2, task="graph_coverage", **K),
    "estimation": lambda: gym.make(
        "swarm_envs/FieldEstimation-v0", n_agents=6, n_snapshots=2, t1=0.01, t2=0.02
    ),
    "identification": lambda: gym.make(
        "swarm_envs/FieldIdentification-v0", n_agents=6, n_snapshots=2
    ),
}


@pytest.mark.parametrize("name", list(CHECKED))
def test_check_door_passes_on_every_face(name):
    check_door(CHECKED[name])


class _LaxEnv(gym.Wrapper):
    """An env that casts whatever it gets (what check_door must catch)."""

    def step(self, action):
        return self.env.step(np.nan_to_num(np.asarray(action, dtype=np.float32)))


class _NoGuard(gym.Wrapper):
    """An env that draws from its generator before refusing an action."""

    def step(self, action):
        self.env.unwrapped.np_random.random()
        return self.env.step(action)


@pytest.mark.parametrize(
    ("wrapper", "match"),
    [(_LaxEnv, "accepted, but it should be refused"), (_NoGuard, "the env changed")],
)
def test_check_door_finds_a_broken_door(wrapper, match):
    with pytest.raises(DoorError, match=match):
        check_door(lambda: wrapper(gym.make("swarm_envs/Coverage-v0", **K).unwrapped))


# ------------------------------------------------ the dict face without refcounts
def test_the_dict_face_needs_no_reference_counts():
    assert "getrefcount" not in inspect.getsource(parallel_env)
    env = coverage_v0.parallel_env(n_agents=50, max_steps=20)
    obs, _ = env.reset(seed=0)
    held, copies = [], []
    for _ in range(6):
        act = {a: np.full(4, 0.3, np.float32) for a in env.agents}
        obs = env.step(act)[0]
        held.append(obs["agent_3"])  # one row, its dict dropped
        copies.append(obs["agent_3"].copy())
    for h, c in zip(held, copies):
        np.testing.assert_array_equal(h, c)  # rows handed out never change
    assert len({id(h) for h in held}) == len(held)


def test_the_dict_face_reads_any_action_dict_alike():
    # the fast path (one dtype, C-ordered rows) and the row-by-row one agree
    runs = []
    for kind in ("float32 rows", "float64 rows", "int rows", "lists", "strided"):
        env = coverage_v0.parallel_env(n_agents=8, max_steps=5)
        env.reset(seed=1)
        a = np.random.default_rng(0).uniform(0, 1, (8, 8)).astype(np.float32)
        rows = a[:, ::2]  # strided rows
        if kind == "float32 rows":
            acts = dict(zip(env.agents, np.ascontiguousarray(rows)))
        elif kind == "float64 rows":
            acts = dict(zip(env.agents, rows.astype(np.float64)))
        elif kind == "int rows":
            acts = dict(zip(env.agents, np.zeros((8, 4), np.int16)))
        elif kind == "lists":
            acts = dict(zip(env.agents, rows.tolist()))
        else:
            acts = dict(zip(env.agents, rows))
        env.step(acts)
        runs.append((kind, env.positions))
    ref = dict(runs)
    for kind in ("float64 rows", "lists", "strided"):
        np.testing.assert_array_equal(ref[kind], ref["float32 rows"])
    mixed = coverage_v0.parallel_env(n_agents=8, max_steps=5)
    mixed.reset(seed=1)
    acts = {a: np.zeros(4, np.float32) for a in mixed.agents}
    acts["agent_5"] = np.zeros(4, bool)  # one boolean row among floats
    with pytest.raises(TypeError, match="action of agent_5 must be numeric"):
        mixed.step(acts)
    acts["agent_5"] = np.zeros((4, 1), np.float32)
    with pytest.raises(ValueError, match=r"agent_5 has shape \(4, 1\)"):
        mixed.step(acts)
