"""Fuzzing the door (issue 27): every face and the CLI, inputs from the spaces and
just outside them.

Hypothesis draws actions (in the bounds, beyond them, wrong dtypes: bool, complex,
object, strings; wrong shapes; NaN/inf; lists), seeds and reset options (known and
unknown keys, values of any shape and dtype) and command lines. Each input must get
a clear error (``ValueError``/``TypeError``, which ``ResetNeeded``/``EpisodeOver``
are) with the env as it was (positions, step count, generator state), or a valid
result; and an oracle says which: finite real actions of the right shape are always
accepted (clipped), anything else always refused.
"""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import coverage_v0, graph_coverage_v0
from swarm_envs.testing import env_kind, state_of, step_env
from swarm_envs.wrappers import AgentVecEnv
from swarm_envs.wrappers.agent_slot_vector_env import AgentSlotVectorEnv

N = 4
BIG = {"n_agents": N, "max_steps": 10**6}
FUZZ = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

FACES = {
    "Env": lambda: gym.make("swarm_envs/Coverage-v0", **BIG).unwrapped,
    "VectorEnv": lambda: gym.make_vec("swarm_envs/Coverage-v1", num_envs=2, **BIG),
    "VectorEnv v2": lambda: gym.make_vec("swarm_envs/Coverage-v2", num_envs=2, **BIG),
    "VectorEnv flat": lambda: gym.make_vec(
        "swarm_envs/Coverage-v0", num_envs=2, flatten=True, **BIG
    ),
    "parallel": lambda: coverage_v0.parallel_env(**BIG),
    "AEC": lambda: coverage_v0.env(**BIG),
    "AgentVecEnv": lambda: AgentVecEnv(2, **BIG),
    "agent slots": lambda: AgentSlotVectorEnv(2, **BIG),
    "graph Env": lambda: gym.make("swarm_envs/GraphCoverage-v0", **BIG).unwrapped,
    "graph VectorEnv node": lambda: gym.make_vec(
        "swarm_envs/GraphCoverage-v1", num_envs=2, **BIG
    ),
    "graph parallel": lambda: graph_coverage_v0.parallel_env(**BIG),
    "graph AEC": lambda: graph_coverage_v0.env(**BIG),
}

CLEAR = (ValueError, TypeError)
DTYPES = [
    np.float32,
    np.float64,
    np.float16,
    np.int8,
    np.int64,
    np.uint8,
    np.bool_,
    np.complex64,
    np.complex128,
    object,
    "U3",
]


def _shape_and_bounds(env):
    """The per-step action's shape, bounds, and how many columns a row has."""
    kind = env_kind(env)
    if kind in ("parallel", "aec"):
        space = env.action_space(env.possible_agents[0])
    elif kind == "sb3":
        space = env.action_space
        return (env.num_envs, *space.shape), space.low, space.high, space.shape[-1]
    else:
        space = env.action_space
    return space.shape, space.low, space.high, space.shape[-1]


@st.composite
def arrays_around(draw, shape, low, high, m):
    """An action array: in the box, beyond it, or wrong (dtype, shape, NaN/inf)."""
    how = draw(st.sampled_from(["in", "beyond", "dtype", "shape", "nonfinite", "list"]))
    lo, hi = np.broadcast_to(low, shape), np.broadcast_to(high, shape)
    u = draw(hnp.arrays(np.float64, shape, elements=st.floats(0, 1)))
    a = (lo + u * (hi - lo)).astype(np.float32)
    if how == "beyond":
        scale = draw(st.sampled_from([2.0, 1e3, 1e30, -1e30]))
        return a * scale + scale
    if how == "dtype":
        dt = draw(st.sampled_from(DTYPES))
        return a.astype(dt) if dt not in ("U3",) else np.full(shape, "abc")
    if how == "shape":
        axis = draw(st.integers(0, len(shape) - 1))
        delta = draw(st.sampled_from([-1, 1]))
        new = list(shape)
        new[axis] = max(0, new[axis] + delta)
        extra = draw(st.sampled_from([(), (1,), (2,)]))
        return np.zeros((*new, *extra), np.float32)
    if how == "nonfinite":
        i = draw(st.integers(0, a.size - 1))
        b = a.astype(np.float64).ravel()
        b[i] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        return b.reshape(shape)
    return a.tolist()  # a nested list of floats: fine


def _cast(pair):
    a, dtype = pair
    with np.errstate(invalid="ignore"):
        return a.astype(dtype)


def _valid_array(a, shape, m):
    """The oracle: finite real numbers of the shape (or without the axis of m = 1)."""
    try:
        arr = np.asarray(a)
    except (ValueError, TypeError):
        return False
    shapes = {tuple(shape)} | ({tuple(shape[:-1])} if m == 1 else set())
    return (
        arr.dtype.kind in "iuf"
        and arr.shape in shapes
        and bool(np.isfinite(arr.astype(np.float64)).all())
    )


def _in_episode(env):
    kind = env_kind(env)
    if kind == "parallel":
        return bool(env.agents)
    if kind == "gym":
        return not bool(env.task.truncated[0])
    return True


def _check(env, call, valid):
    """``call`` succeeds iff ``valid``; a refusal is clear and changes nothing."""
    before = pickle.dumps(state_of(env))
    try:
        out = call()
    except CLEAR as e:
        assert not valid, f"a valid input was refused: {type(e).__name__}: {e}"
        assert pickle.dumps(state_of(env)) == before, "refused, but the env changed"
        return None
    assert valid is not False, "an invalid input was accepted"
    return out


@pytest.mark.parametrize("name", list(FACES))
def test_fuzz_actions(name):
    env = FACES[name]()
    kind = env_kind(env)
    if kind == "sb3":
        env.seed(0)
        env.reset()
    else:
        env.reset(seed=0)
    shape, low, high, m = _shape_and_bounds(env)
    if kind == "parallel":
        row = (shape, low, high, m)
        strat = st.lists(
            arrays_around(*row) | st.floats(allow_nan=True) | st.booleans(),
            min_size=N,
            max_size=N,
        )
    else:
        strat = arrays_around(shape, low, high, m)

    @FUZZ
    @given(action=strat)
    def run(action):
        if not _in_episode(env):
            env.reset()
        if kind == "parallel":
            act = dict(zip(env.possible_agents, action))
            valid = all(
                _valid_array(v, shape, m) or (m == 1 and _valid_array([v], shape, m))
                for v in act.values()
            )
            valid = valid and all(
                not isinstance(v, bool | np.bool_) for v in act.values()
            )
        else:
            act, valid = action, _valid_array(action, shape, m)
        out = _check(env, lambda: step_env(env, act), valid)
        if out is not None and kind in ("gym", "vector"):
            assert env.observation_space.contains(out[0])

    run()


@pytest.mark.parametrize(
    "name",
    ["Env", "VectorEnv", "parallel", "agent slots", "graph Env", "graph parallel"],
)
def test_fuzz_reset(name):
    env = FACES[name]()
    env.reset(seed=0)
    known = list(env.task.reset_options) + (["reset_mask"] if "Vector" in name else [])
    values = (
        st.tuples(
            hnp.arrays(
                np.float64,
                hnp.array_shapes(min_dims=0, max_dims=3, max_side=N + 1),
                elements=st.sampled_from([0.5, np.nan, 1e9, 0.0, 0.25]),
            ),
            st.sampled_from(
                [np.float32, np.float64, np.int64, np.bool_, np.complex128]
            ),
        ).map(_cast)
        | st.none()
        | st.text(max_size=3)
        | st.integers(-3, 3)
    )
    options = (
        st.dictionaries(
            st.sampled_from([*known, "bogus", "position", "Positions"]),
            values,
            max_size=2,
        )
        | st.none()
        | st.lists(st.integers(), max_size=2)
        | st.text(max_size=2)
    )
    seeds = st.none() | st.integers(-5, 2**40) | st.floats() | st.text(max_size=2)

    @FUZZ
    @given(seed=seeds, options=options)
    def run(seed, options):
        valid = None  # no oracle for option values: a clear error or a valid reset
        if not isinstance(options, dict | type(None)):
            valid = False
        elif options and any(k not in known for k in options):
            valid = False
        elif seed is not None and not (isinstance(seed, int) and seed >= 0):
            valid = False
        out = _check(env, lambda: env.reset(seed=seed, options=options), valid)
        if out is not None and "parallel" not in name:
            assert env.observation_space.contains(out[0])

    run()


def test_fuzz_estimation_actions():
    env = gym.make(
        "swarm_envs/FieldEstimation-v0", n_agents=N, n_snapshots=50, t1=0.01, t2=0.02
    ).unwrapped
    env.reset(seed=0)
    shape = env.action_space.shape

    @FUZZ
    @given(action=arrays_around(shape, 0.0, 1.0, shape[-1]))
    def run(action):
        if env.task.done or env.task.last_snapshot:
            env.reset()
        _check(env, lambda: env.step(action), _valid_array(action, shape, 0))

    run()


# --------------------------------------------------------------------- the CLI
OPTIONS = {
    "--seed": st.integers(-5, 5).map(str) | st.just("x"),
    "--seeds": st.integers(-1, 3).map(str) | st.just("1.5"),
    "--n-agents": st.integers(-1, 10).map(str) | st.just("abc"),
    "--dt": st.sampled_from(["nan", "inf", "-1", "0.001", "x"]),
    "--threads": st.sampled_from(["0", "1", "2000", "two"]),
    "--domain": st.sampled_from(["room", "rooms", "maze", "5"]),
    "--domain-options": st.sampled_from(
        ["{bad", "door_width=0.1", '{"door_width": 0.1}', "x", "seed=-1"]
    ),
    "--metric": st.sampled_from(["tv", "emd"]),
    "--field": st.sampled_from(["case1", "nope", "random:3", "random:x"]),
    "--metric-grid": st.sampled_from(["0", "8", "a"]),
    "--out": st.sampled_from(["OUT_FILE", "OUT_DIR"]),
    "--policies": st.sampled_from(["nope", "diffusion law", "missing.npz"]),
    "--fields": st.sampled_from(["random:0", "random:2", "case1,nope"]),
}


def test_fuzz_cli(tmp_path, capsys):
    from swarm_envs.cli import _parser, config_kwargs_from_args

    afile = tmp_path / "afile"
    afile.write_text("")

    @FUZZ
    @given(
        opts=st.dictionaries(
            st.sampled_from(list(OPTIONS)), st.just(None), min_size=1, max_size=4
        ),
        data=st.data(),
    )
    def run(opts, data):
        argv = ["benchmark"]
        for opt in opts:
            v = data.draw(OPTIONS[opt])
            v = {"OUT_FILE": str(afile), "OUT_DIR": str(tmp_path / "o")}.get(v, v)
            argv += [opt, v]
        try:
            args = _parser().parse_args(argv)
        except SystemExit as e:
            err = capsys.readouterr().err
            assert e.code == 2 and "swarm-envs: error: " in err, (argv, err)
            assert "Traceback" not in err
            return
        try:
            config_kwargs_from_args(args)
        except CLEAR:
            return  # main() prints these as "swarm-envs: error: ..." (test_cli)

    run()
