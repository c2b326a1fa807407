"""The task contract: configs, layouts, one behaviour on every face, bad input at the door."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarm_envs
from swarm_envs import (
    CoverageConfig,
    EpisodeOver,
    FieldEstimationConfig,
    GraphCoverageConfig,
    ResetNeeded,
    coverage_v0,
    graph_coverage_v0,
)
from swarm_envs.core import Box, CoverageMetric, ScalarField, as_field
from swarm_envs.core.layout import Layout
from swarm_envs.policies import DiffusionLaw, GraphDiffusionLaw
from swarm_envs.tasks import CoverageTask, make_task
from swarm_envs.tasks.graph_coverage import GraphCoverageTask
from swarm_envs.wrappers import AgentVecEnv

SMALL = {"n_agents": 30}


# ----------------------------------------------------------------- configs
def test_config_replace_round_trip_and_equality():
    cfg = CoverageConfig(n_agents=500, controls=("diffusion",))
    assert cfg.replace(dt=0.001).dt == 0.001 and cfg.dt == 0.002
    d = cfg.to_dict()
    assert d["controls"] == ["diffusion"] and isinstance(d["controls"], list)
    assert CoverageConfig.from_dict(d) == cfg
    assert cfg != cfg.replace(n_agents=501)
    with pytest.raises(AttributeError):
        cfg.n_agents = 3  # frozen


@pytest.mark.parametrize(
    "cls", [CoverageConfig, GraphCoverageConfig, FieldEstimationConfig]
)
def test_misspelt_keyword_fails_at_once_with_a_hint(cls):
    with pytest.raises(TypeError, match="did you mean 'n_agents'"):
        cls.make(n_agent=10)
    with pytest.raises(TypeError, match="n_agentz"):
        cls().replace(n_agentz=10)
    with pytest.raises(TypeError):
        cls.from_dict({"n_agentz": 10})


def test_every_face_takes_config_or_keywords_alike():
    cfg = CoverageConfig(n_agents=40, controls=("diffusion",), dt=0.001)
    faces = [
        gym.make("swarm_envs/Coverage-v0", config=cfg).unwrapped,
        gym.make(
            "swarm_envs/Coverage-v0", n_agents=40, controls=("diffusion",), dt=0.001
        ).unwrapped,
        coverage_v0.parallel_env(config=cfg),
        gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, config=cfg),
        AgentVecEnv(2, config=cfg),
    ]
    for f in faces:
        assert f.config == cfg or f.config == cfg.replace(reward=f.config.reward)
        assert f.n_agents == 40 and f.dt == 0.001
    # keywords override a config
    env = coverage_v0.parallel_env(config=cfg, n_agents=12)
    assert env.n_agents == 12 and env.config.dt == 0.001


def test_cli_options_are_generated_from_the_config():
    import argparse

    from swarm_envs.cli import add_config_options, config_kwargs_from_args

    p = argparse.ArgumentParser()
    add_config_options(p, CoverageConfig)
    args = p.parse_args(["--n-agents", "12", "--controls", "diffusion", "drift"])
    assert config_kwargs_from_args(args) == {
        "n_agents": 12,
        "controls": ("diffusion", "drift"),
    }
    assert "agents per swarm" in p.format_help()
    with pytest.raises(SystemExit):  # refused when parsed (argparse exits with 2)
        p.parse_args(["--n-agents", "0"])
    # what needs several options is checked when they are put together
    args = p.parse_args(["--domain-options", "door_width=0.1"])
    with pytest.raises(ValueError, match="domain_options given without a domain"):
        config_kwargs_from_args(args)


# ------------------------------------------------------------------ layout
def test_layout_columns_split_assemble_and_normalisation():
    lay = Layout(
        ("switching", "drift", "diffusion"),
        2,
        bounds={"diffusion": (0, 1), "drift": (-3, 3), "switching": (0, 10)},
    )
    assert lay.size == 4 and lay.labels == (
        "switching",
        "drift[0]",
        "drift[1]",
        "diffusion",
    )
    x = lay.assemble({"drift": np.ones((5, 2)), "diffusion": 0.5}, (5,))
    parts = lay.split(x)
    assert parts["drift"].shape == (5, 2) and np.all(parts["switching"] == 0)
    u = lay.normalize(x)
    np.testing.assert_allclose(lay.denormalize(u), x, atol=1e-6)
    np.testing.assert_allclose(u[:, 0], -1.0)
    with pytest.raises(ValueError, match="columns"):
        lay.split(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="unknown"):
        Layout(("speed",), 2)


def test_layout_is_shared_by_task_law_and_spaces():
    env = gym.make_vec(
        "swarm_envs/Coverage-v0", num_envs=2, **SMALL, observations=("time", "field")
    )
    law = DiffusionLaw.for_env(env)
    assert law.obs_layout.names == env.task.obs_layout.names
    np.testing.assert_array_equal(
        env.single_action_space.low[0], env.task.act_layout.low
    )


# --------------------------------------------------- the same on every face
def _single_faces():
    return [
        gym.make("swarm_envs/Coverage-v0", **SMALL, max_steps=2).unwrapped,
        gym.make("swarm_envs/GraphCoverage-v0", **SMALL, max_steps=2).unwrapped,
        coverage_v0.parallel_env(**SMALL, max_steps=2),
        graph_coverage_v0.parallel_env(**SMALL, max_steps=2),
    ]


def _act(env):
    if hasattr(env, "possible_agents"):
        return {
            a: env.action_space(a).sample() for a in env.agents or env.possible_agents
        }
    return env.action_space.sample()


@pytest.mark.parametrize("i", range(4))
def test_step_before_reset_and_after_the_end_say_which(i):
    env = _single_faces()[i]
    with pytest.raises(ResetNeeded, match="before reset"):
        env.step(_act(env))
    env.reset(seed=0)
    env.step(_act(env))
    env.step(_act(env))
    with pytest.raises(EpisodeOver, match="episode is over"):
        env.step(_act(env))
    assert issubclass(ResetNeeded, RuntimeError) and issubclass(
        EpisodeOver, RuntimeError
    )


def test_batched_faces_refuse_to_step_before_reset():
    for env in (
        gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, **SMALL),
        gym.make_vec("swarm_envs/GraphCoverage-v0", num_envs=2, **SMALL),
    ):
        with pytest.raises(ResetNeeded):
            env.step(env.action_space.sample())
    venv = AgentVecEnv(1, **SMALL)
    with pytest.raises(ResetNeeded):
        venv.step(np.zeros((30, 3), np.float32))


@pytest.mark.parametrize("i", range(4))
def test_same_info_keys_and_positions_semantics(i):
    env = _single_faces()[i]
    out = env.reset(seed=1)
    info = out[1]
    if isinstance(info, dict) and "agent_0" in info:
        info = info["agent_0"]
    assert {"distance", "floor", "step", "time"} <= set(info)
    p = env.positions
    p[...] = 0  # a copy: the swarm is untouched
    assert not np.all(env.positions == 0)
    assert env.positions.shape[0] == 30 and env.active.shape == (30,)


@pytest.mark.parametrize("task", ["coverage", "graph_coverage"])
def test_reward_names_are_shared(task):
    for reward in ("distance", "improvement", "difference"):
        t = make_task(task, 2, n_agents=20, reward=reward)
        rng = np.random.default_rng(0)
        t.reset(rng)
        a = t.check_actions(np.full((2, t.n_rows, t.action_size), 0.5, np.float32))
        t.step(rng, a)
        assert t.team_rewards().shape == (2,)
        r = t.agent_rewards()
        assert r.shape == (2, t.n_rows)
        if reward == "distance":
            np.testing.assert_allclose(r, -t.distance[:, None] * np.ones_like(r))


def test_graph_gets_vector_env_agentvecenv_and_pettingzoo_id():
    import pettingzoo

    vec = gym.make_vec("swarm_envs/GraphCoverage-v0", num_envs=3, n_agents=25)
    obs, infos = vec.reset(seed=0)
    assert obs.shape == (3, 25, 1) and infos["distance"].shape == (3,)
    law = GraphDiffusionLaw.for_env(vec)
    obs, r, _term, _trunc, infos = vec.step(law(obs))
    assert law(obs).shape == (3, 25, 1) and r.shape == (3,)
    venv = AgentVecEnv(2, task="graph_coverage", n_agents=25)
    o = venv.reset()
    assert o.shape == (50, 1)
    _, rew, _done, _ = venv.step(np.zeros((50, 1), np.float32))
    assert rew.shape == (50,)
    par = pettingzoo.utils.env.ParallelEnv
    env = graph_coverage_v0.parallel_env(n_agents=5)
    assert isinstance(env, par)
    from pettingzoo import parallel_registry

    assert "swarm_envs/graph_coverage-v0" in parallel_registry


def test_vector_law_maps_batches_and_graph_law_refuses_box_env():
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=3, **SMALL)
    obs, _ = vec.reset(seed=0)
    law = DiffusionLaw.for_env(vec)
    act = law(obs)
    assert act.shape == (3, 30, 4)
    np.testing.assert_array_equal(act.reshape(-1, 4), law(obs.reshape(-1, 1)))
    with pytest.raises(TypeError, match="GraphDiffusionLaw"):
        DiffusionLaw.for_env(gym.make("swarm_envs/GraphCoverage-v0"))
    with pytest.raises(TypeError, match="DiffusionLaw"):
        GraphDiffusionLaw.for_env(vec)
    with pytest.raises(TypeError, match="not a swarm_envs env"):
        DiffusionLaw.for_env(gym.make("CartPole-v1"))


# ------------------------------------------------------------ vector modes
@pytest.mark.parametrize("mode", ["next_step", "same_step", "disabled"])
def test_autoreset_modes(mode):
    env = gym.make_vec(
        "swarm_envs/Coverage-v0", num_envs=2, **SMALL, max_steps=2, autoreset_mode=mode
    )
    assert env.autoreset_mode.value == mode.replace("_", "-") or env.autoreset_mode.name
    assert env.metadata["autoreset_mode"] == env.autoreset_mode
    env.reset(seed=0)
    a = env.action_space.sample()
    env.step(a)
    _, r, _, trunc, infos = env.step(a)
    assert trunc.all()
    if mode == "same_step":
        assert infos["_final_obs"].all() and env.task.steps.tolist() == [0, 0]
        assert infos["final_obs"][0].shape == (30, 1)
    elif mode == "next_step":
        _obs, r, _term, trunc, infos = env.step(a)
        assert np.all(r == 0) and env.task.steps.tolist() == [0, 0]
    else:
        env.reset(options={"reset_mask": np.array([True, False])})
        assert env.task.steps.tolist() == [0, 2]


def test_flatten_gives_flat_spaces_and_the_same_trajectory():
    flat = gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, **SMALL, flatten=True)
    full = gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, **SMALL)
    assert flat.single_observation_space.shape == (30,)
    assert flat.single_action_space.shape == (120,)
    o1, _ = flat.reset(seed=4)
    o2, _ = full.reset(seed=4)
    np.testing.assert_array_equal(o1, o2.reshape(2, -1))
    a = full.action_space.sample()
    o1, r1, *_ = flat.step(a.reshape(2, -1))
    o2, r2, *_ = full.step(a)
    np.testing.assert_array_equal(o1, o2.reshape(2, -1))
    np.testing.assert_array_equal(r1, r2)


def test_vector_env_passes_gymnasium_checker_modes():
    from gymnasium.utils.env_checker import check_env

    check_env(
        gym.make("swarm_envs/Coverage-v0", **SMALL).unwrapped, skip_render_check=True
    )
    check_env(
        gym.make("swarm_envs/GraphCoverage-v0", **SMALL).unwrapped,
        skip_render_check=True,
    )


def test_tasks_pickle_and_continue():
    t = CoverageTask(2, n_agents=20)
    g = GraphCoverageTask(2, n_agents=20)
    for task in (t, g):
        rng = np.random.default_rng(3)
        task.reset(rng)
        copy = pickle.loads(pickle.dumps(task))
        a = np.full((2, task.n_rows, task.action_size), 0.3, np.float32)
        r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
        task.step(r1, task.check_actions(a))
        copy.step(r2, copy.check_actions(a))
        np.testing.assert_array_equal(task.positions, copy.positions)


# ------------------------------------------------------- bad input at the door
def _cov(**kw):
    return gym.make("swarm_envs/Coverage-v0", **SMALL, **kw).unwrapped


BAD_COVERAGE = [
    ({"dim": True}, "dim must be 1, 2 or 3"),
    ({"dim": 0}, "dim must be 1, 2 or 3"),
    ({"metric_grid": (2.5, 3.7)}, "metric_grid.*integer"),
    ({"metric_grid": (4, 4, 4)}, "metric_grid .* 2 entries"),
    ({"d_max": 1e6}, "step is too large"),
    ({"dt": 1e9, "controls": ("diffusion",)}, "step is too large"),
    ({"v_max": 1e9}, "step is too large"),
    ({"field": np.full((4, 4), 1e39)}, "float32"),
    ({"field": np.full((4, 4), 1e-40)}, "float32"),
    ({"field": 5.0}, "scalar"),
    ({"field": lambda x: [1.0] * len(x)}, "numpy array"),
    ({"field": "caseone"}, "unknown field preset"),
    ({"init_std": 100.0}, "init_std"),
    ({"init_std": float("nan")}, "init_std must be finite"),
    ({"k": -1.0}, "k must be"),
    ({"reward": "team"}, "unknown reward 'team'"),
    ({"controls": ()}, "at least one"),
    ({"observations": ("field", "field")}, "duplicates"),
]


@pytest.mark.parametrize(("kw", "match"), BAD_COVERAGE)
def test_bad_coverage_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        _cov(**kw)


def test_non_integer_agent_count_is_refused():
    with pytest.raises(ValueError, match="n_agents must be an integer"):
        gym.make("swarm_envs/Coverage-v0", n_agents=2.0)


def test_box_far_from_the_origin_is_refused():
    far = ScalarField(Box((1e6, 1e6), (1e6 + 1, 1e6 + 1)), lambda x: 1 + 0 * x[..., 0])
    with pytest.raises(ValueError, match="too far from the origin"):
        _cov(field=far)
    near = ScalarField(Box((10.0, 10.0), (11.0, 11.0)), lambda x: 1 + 0 * x[..., 0])
    _cov(field=near).reset(seed=0)  # an ordinary offset box is fine


def test_bad_reset_options():
    env = _cov()
    with pytest.raises(TypeError, match="did you mean 'positions'"):
        env.reset(options={"position": np.zeros((30, 2))})
    with pytest.raises(TypeError, match="must be a dict"):
        env.reset(options=[("positions", None)])
    g = gym.make("swarm_envs/GraphCoverage-v0", **SMALL).unwrapped
    with pytest.raises(TypeError, match="nodes"):
        g.reset(options={"node": 0})
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, **SMALL)
    with pytest.raises(TypeError):
        vec.reset(options={"reset_masks": None})


def test_bad_metric_input():
    m = CoverageMetric(as_field("case1"), 8)
    with pytest.raises(ValueError, match="lie in"):
        m(np.full((10, 2), 3.0))
    with pytest.raises(ValueError, match=r"\(\.\.\., N, 2\)"):
        m(np.full((10, 3), 0.5))
    with pytest.raises(ValueError, match="no agent"):
        m(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="NaN"):
        m(np.full((4, 2), np.nan))


BAD_ESTIMATION = [
    ({"observed": "left"}, "string"),
    ({"observed": (0.1, 0.2, 0.3)}, "pair"),
    ({"cell_width": 1e-9}, "observed cells"),
    ({"t1": 1.0, "t2": 0.5}, "t2 must be > t1"),
    ({"grid": 1}, "grid must be"),
    ({"dt": 1e-12}, "too many"),
]


@pytest.mark.parametrize(("kw", "match"), BAD_ESTIMATION)
def test_bad_estimation_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make("swarm_envs/FieldEstimation-v0", **kw)


def test_bad_graph_parameters():
    with pytest.raises(ValueError, match="unknown action_mode"):
        gym.make("swarm_envs/GraphCoverage-v0", action_mode="nodes")
    with pytest.raises(ValueError, match="action_mode must be 'agent'"):
        graph_coverage_v0.parallel_env(action_mode="node")
    with pytest.raises(TypeError, match="scalar"):
        gym.make("swarm_envs/GraphCoverage-v0", field=2.0)
    # the old reward name still means the shared reward
    env = gym.make("swarm_envs/GraphCoverage-v0", reward="shared").unwrapped
    assert env.config.reward == "distance"


def test_bad_actions_say_the_same_on_every_face():
    faces = [
        (_cov(), lambda e: np.full(e.action_space.shape, np.nan)),
        (
            gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, **SMALL),
            lambda e: np.full(e.action_space.shape, np.nan),
        ),
        (
            coverage_v0.parallel_env(**SMALL),
            lambda e: {a: np.full(4, np.nan) for a in e.possible_agents},
        ),
    ]
    for env, bad in faces:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(bad(env))
        with pytest.raises(ValueError, match="shape"):
            env.step(
                np.zeros((3, 3))
                if not hasattr(env, "agents")
                else {a: np.zeros(2) for a in env.agents}
            )


# ------------------------------------------------------------- hypothesis
config_strategy = st.fixed_dictionaries(
    {},
    optional={
        "n_agents": st.one_of(st.integers(-2, 60), st.floats(0, 60), st.booleans()),
        "dim": st.one_of(st.none(), st.integers(-1, 4), st.booleans()),
        "field": st.sampled_from(
            ["case1", "sin", "gaussian_mixture", "constant", "nope"]
        ),
        "controls": st.lists(
            st.sampled_from(["diffusion", "drift", "switching", "warp"]), max_size=4
        ),
        "observations": st.lists(
            st.sampled_from(["field", "gradient", "state", "time", "smell"]), max_size=4
        ),
        "d_max": st.one_of(st.floats(-1, 1e5), st.just(float("nan")), st.just(np.inf)),
        "v_max": st.one_of(st.floats(-1, 1e5), st.just(float("nan"))),
        "h_max": st.floats(-1, 1e4),
        "k": st.floats(-1, 1e3),
        "dt": st.floats(-1e-3, 10.0),
        "max_steps": st.integers(-1, 60),
        "metric": st.sampled_from(["tv", "l2", "hellinger", "kl", "chi2", "w1", "zz"]),
        "metric_grid": st.one_of(
            st.none(),
            st.integers(-1, 20),
            st.tuples(st.integers(1, 9), st.integers(1, 9)),
        ),
        "reward": st.sampled_from(["distance", "improvement", "difference", "nope"]),
        "init": st.sampled_from(["gaussian", "uniform", "corner"]),
        "init_std": st.floats(-0.1, 5.0),
    },
)


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(kw=config_strategy, seed=st.integers(0, 2**16))
def test_random_configs_build_valid_envs_or_raise(kw, seed):
    try:
        env = gym.make("swarm_envs/Coverage-v0", **kw).unwrapped
    except (ValueError, TypeError):
        return
    space = env.observation_space
    obs, _ = env.reset(seed=seed)
    assert space.contains(obs)
    env.action_space.seed(seed)
    for _ in range(50):
        if env.task.truncated[0]:
            obs, _ = env.reset()
        obs, r, _term, _trunc, info = env.step(env.action_space.sample())
        assert space.contains(obs), (kw, obs.min(0), obs.max(0))
        assert np.isfinite(r) and np.isfinite(info["distance"])
        assert env.task.domain.contains(env.positions).all()


def _module_imports():
    """Module-level imports between swarm_envs modules, from the source (AST)."""
    import ast
    from pathlib import Path

    root = Path(swarm_envs.__file__).parent
    graph, external = {}, {}
    for path in root.rglob("*.py"):
        rel = path.relative_to(root.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        name = ".".join(parts)
        tree = ast.parse(path.read_text())
        deps, ext = set(), set()
        for (
            node
        ) in tree.body:  # module level only: lazy imports inside functions are fine
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                mods = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for m in mods:
                (deps if m.startswith("swarm_envs") else ext).add(m)
        graph[name] = deps
        external[name] = ext
    graph = {k: {d for d in v if d in graph and d != k} for k, v in graph.items()}
    return graph, external


def test_core_and_tasks_import_no_framework():
    _, external = _module_imports()
    for name, ext in external.items():
        if name.startswith(("swarm_envs.core", "swarm_envs.tasks")):
            bad = {m for m in ext if m.split(".")[0] in ("gymnasium", "pettingzoo")}
            assert not bad, f"{name} imports {bad}"


def test_no_import_cycle():
    graph, _ = _module_imports()
    state: dict[str, int] = {}

    def visit(n, stack):
        state[n] = 1
        for d in graph[n]:
            if state.get(d) == 1:
                raise AssertionError(f"import cycle: {' -> '.join([*stack, n, d])}")
            if d not in state:
                visit(d, [*stack, n])
        state[n] = 2

    for n in graph:
        if n not in state:
            visit(n, [])
    assert swarm_envs.__version__


def test_shipped_policy_records_are_valid_configs():
    from swarm_envs.policies import available_policies, load_policy

    for name in available_policies():
        pol = load_policy(name)
        cfg = pol.config
        env = gym.make("swarm_envs/Coverage-v0", config=cfg.replace(n_agents=20))
        assert pol.for_env(env) is not None


def test_load_policy_takes_a_path_too(tmp_path):
    from swarm_envs.policies import available_policies, load_policy

    pol = load_policy(available_policies()[0])
    path = tmp_path / "p.npz"
    pol.save(path)
    again = load_policy(str(path))
    obs = np.linspace(0.02, 0.3, pol.obs_size * 5).reshape(5, pol.obs_size)
    np.testing.assert_array_equal(again(obs), pol(obs))
    with pytest.raises(ValueError, match="no policy file"):
        load_policy(tmp_path / "missing.npz")
