"""The coverage task's science: defaults that converge, rewards, passive agents, bounds."""

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401
from swarm_envs import coverage_v0
from swarm_envs.core import Box, CoverageMetric, as_field
from swarm_envs.envs.coverage import CoverageTask
from swarm_envs.policies import DiffusionLaw


def test_default_episode_converges_to_the_floor():
    """The diffusion law on the defaults (case 1, 2-D, N = 3000) ends near the floor.

    Measured with 16 swarms: mean TV 0.482 at the start, 1.09–1.20 × floor at
    step 600 and 1.055 × floor in the stationary state (EM bias + 0.003).
    """
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=4)
    task = vec.unwrapped.task
    assert task.n_agents == 3000 and task.max_steps == 600
    # The step at the fastest point is small against the box (EM wall bias small).
    eps = np.sqrt(2 * task.dt) * task.d_max
    assert 0.03 <= eps <= 0.07
    law = DiffusionLaw.for_env(vec)
    const = np.zeros((4, 3000, 4), dtype=np.float32)
    const[..., 0] = task.d_max  # free diffusion at the bound: tends to uniform
    runs = {}
    for name in ("law", "const"):
        obs, info = vec.reset(seed=11)
        start = info["distance"].mean()
        for _ in range(task.max_steps):
            act = (
                law(obs.reshape(-1, 1)).reshape(4, 3000, -1) if name == "law" else const
            )
            obs, _, _, trunc, info = vec.step(act)
        assert trunc.all()
        runs[name] = info["distance"].mean()
    floor = info["floor"][0]
    assert start > 8 * floor
    assert runs["law"] < 1.35 * floor
    assert runs["law"] < 0.25 * runs["const"]  # uniform coverage is far from μ_F


def test_difference_reward_is_the_chi2_marginal():
    env = coverage_v0.parallel_env(n_agents=400, reward="difference", metric="chi2")
    obs, _ = env.reset(seed=0)
    law = DiffusionLaw.for_env(env)
    for _ in range(3):
        obs, rew, _, _, info = env.step(law.act(obs))
    metric = CoverageMetric(env.field, 8, "chi2")
    pos = env.positions
    q = metric.fractions(pos)
    cell = metric.grid.cell_index(pos)
    p = metric.target
    expect = -(q[cell] / p[cell] - 1)
    got = np.array([rew[a] for a in env.possible_agents])
    np.testing.assert_allclose(got, expect, rtol=1e-5)
    # Its mean is −χ², which is also the chosen metric here.
    assert got.mean() == pytest.approx(-info["agent_0"]["distance"], rel=1e-5)
    # And it is the marginal effect: moving agent i out of its cell changes χ² by
    # ≈ 2/N · (c_j/P_j − 1) to first order.
    i = int(np.argmax(got))
    chi2 = metric(pos)
    moved = pos.copy()
    moved[i] = [0.999, 0.999]
    grad = (chi2 - metric(moved)) * len(pos) / 2
    j_new = metric.grid.cell_index(moved[i : i + 1])[0]
    expect_grad = (q[cell[i]] / p[cell[i]] - 1) - (q[j_new] / p[j_new] - 1)
    assert grad == pytest.approx(expect_grad, abs=2 / len(pos) / p.min())


def test_team_rewards_and_improvement_telescopes():
    kw = {"n_agents": 200, "max_steps": 30}
    env = gym.make("swarm_envs/Coverage-v0", reward="improvement", **kw)
    _, info = env.reset(seed=4)
    start = info["distance"]
    total = 0.0
    for _ in range(30):
        _obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert isinstance(r, float)
        total += r
    assert trunc and not term
    assert total == pytest.approx(start - info["distance"], abs=1e-12)
    env = gym.make("swarm_envs/Coverage-v0", reward="difference", **kw)
    env.reset(seed=4)
    _, r, *_, info = env.step(env.action_space.sample())
    assert r == pytest.approx(float(np.mean(info["agent_rewards"])), rel=1e-5)


def test_passive_agents_stand_still_and_return_at_rate_k():
    n, k, dt = 20000, 10.0, 0.002
    env = gym.make(
        "swarm_envs/Coverage-v0",
        n_agents=n,
        controls=("diffusion", "switching"),
        observations=("field", "state"),
        k=k,
        dt=dt,
        h_max=1e4,
    )
    obs, _ = env.reset(seed=0)
    task = env.unwrapped.task
    # One step with a huge H makes ~all agents passive (p = 1 − e^{−20}).
    obs, *_ = env.step(np.tile([0.5, 1e4], (n, 1)))
    passive = ~env.unwrapped.active
    assert passive.mean() > 0.999
    np.testing.assert_array_equal(obs[:, 1], env.unwrapped.active)  # "state" feature
    before = env.unwrapped.positions
    obs, *_ = env.step(np.tile([1.0, 0.0], (n, 1)))
    after = env.unwrapped.positions
    np.testing.assert_array_equal(after[passive], before[passive])
    # Passive → active with probability 1 − exp(−k dt) per step.
    back = (env.unwrapped.active & passive).sum()
    p = -np.expm1(-k * dt)
    m = passive.sum()
    assert abs(back - m * p) < 5 * np.sqrt(m * p * (1 - p))
    assert task.steps[0] == 2


@pytest.mark.parametrize(
    ("field", "dim"),
    [
        ("case1", 1),
        ("case1", 2),
        ("case1", 3),
        ("constant", 2),
        ("gaussian_mixture", 2),
    ],
)
def test_observations_always_in_their_space(field, dim):
    env = coverage_v0.parallel_env(
        n_agents=300,
        field=field,
        dim=dim,
        observations=("field", "gradient", "state", "time"),
        max_steps=15,
        init="uniform",
    )
    obs, _ = env.reset(seed=0)
    space = env.observation_space("agent_0")
    rng = np.random.default_rng(0)
    lo, hi = env.action_space("agent_0").low, env.action_space("agent_0").high
    while env.agents:
        assert all(o in space for o in obs.values())
        assert all(o.dtype == np.float32 for o in obs.values())
        acts = {a: rng.uniform(lo - 1, hi + 1).astype(np.float32) for a in env.agents}
        obs, *_ = env.step(acts)
    o = np.stack(list(obs.values()))
    assert o[0, -1] == 1.0  # t/T at the last step


def test_field_observation_is_the_field_value():
    env = coverage_v0.parallel_env(n_agents=500, observations=("field", "gradient"))
    obs, _ = env.reset(seed=2)
    o = np.stack([obs[a] for a in env.possible_agents])
    field = env.field
    # Nearest cell of a 1024² table: error ≤ max|∇F| · h/√2 (h = 1/1024).
    gmax = np.abs(field.table(1024).gradients).max()
    np.testing.assert_allclose(o[:, 0], field.value(env.positions), atol=gmax / 1024)
    assert np.corrcoef(o[:, 1], field.gradient(env.positions)[:, 0])[0, 1] > 0.99


def test_field_kinds_and_metrics():
    values = np.outer(np.linspace(1, 2, 9), np.linspace(1, 3, 5))
    for field in (values, as_field("quadratic", dim=1), lambda x: 1 + x[..., 0] ** 2):
        dim = 1 if callable(field) else None
        env = coverage_v0.parallel_env(n_agents=50, field=field, dim=dim, max_steps=3)
        _obs, _ = env.reset(seed=0)
        env.step({a: env.action_space(a).high for a in env.agents})
    # 2-D Wasserstein needs POT, whose import alone takes seconds: left to core tests.
    cases = [(m, d) for m in ("hellinger", "l2", "kl", "chi2") for d in (1, 2)]
    for metric, dim in [*cases, ("wasserstein", 1)]:
        task = CoverageTask(n_agents=200, dim=dim, metric=metric, field="sin")
        task.reset(np.random.default_rng(0))
        expect = CoverageMetric(task.field, task.metric_grid, metric)(task.positions)
        np.testing.assert_allclose(task.distance, expect, rtol=1e-9)
        assert task.floor > 0


def test_metric_grid_and_uniform_init():
    env = gym.make(
        "swarm_envs/Coverage-v0", n_agents=4000, metric_grid=(4, 5), init="uniform"
    )
    _, info = env.reset(seed=0)
    metric = CoverageMetric(env.unwrapped.field, (4, 5), "tv")
    assert info["floor"] == pytest.approx(metric.floor(4000))
    assert info["distance"] == pytest.approx(float(metric(env.unwrapped.positions)))
    pos = env.unwrapped.positions
    # A uniform start fills the square (quadrant counts ≈ N/4).
    quad = np.histogram2d(pos[:, 0], pos[:, 1], bins=2, range=[[0, 1], [0, 1]])[0]
    assert np.all(np.abs(quad - 1000) < 5 * np.sqrt(1000 * 0.75))
    gauss = gym.make("swarm_envs/Coverage-v0", n_agents=4000, init_std=0.05)
    gauss.reset(seed=0)
    np.testing.assert_allclose(gauss.unwrapped.positions.std(0), 0.05, rtol=0.05)
    np.testing.assert_allclose(gauss.unwrapped.positions.mean(0), 0.5, atol=0.005)


@pytest.mark.parametrize(
    "kw",
    [
        {"dim": 1},
        {"dim": 3},
        {"metric_grid": 10},
        {"field": as_field("case1", Box([0, 0], [2, 2]))},
        {"field": as_field("case1", Box([-1, 0], [0.5, 1]))},
    ],
)
def test_reported_distance_is_the_metric_of_the_positions(kw):
    """Whatever fast binning the step uses, it bins agents as CellGrid does."""
    vec = gym.make_vec("swarm_envs/Coverage-v0", num_envs=2, n_agents=3000, **kw)
    vec.reset(seed=0)
    task = vec.unwrapped.task
    metric = CoverageMetric(task.field, task.metric_grid, "tv")
    for _ in range(10):
        _, _, _, _, info = vec.step(vec.action_space.sample())
        np.testing.assert_array_equal(info["distance"], metric(vec.unwrapped.positions))


def test_reset_positions_are_checked_in_float32():
    """A float64 point one ulp inside the free space that rounds onto a wall in
    float32 is refused (the state holds float32): checked after the conversion."""
    task = CoverageTask(1, n_agents=4, domain="rooms")
    dom = task.domain
    free = dom.free
    ii, jj = np.nonzero(free[:-1] & ~free[1:])  # a free cell, a wall after it
    i, j = int(ii[0]), int(jj[0])
    edge = dom.low[0] + (i + 1) * dom.lengths[0] / free.shape[0]
    y = dom.low[1] + (j + 0.5) * dom.lengths[1] / free.shape[1]
    x64 = np.nextafter(edge, -np.inf)
    assert dom.contains([x64, y]) and not dom.contains(np.float32([x64, y]))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="must lie in"):
        task.reset(rng, positions=np.tile([x64, y], (4, 1)))
    with pytest.raises(ValueError, match="NaN or inf"):  # (1e39: inf in float32)
        task.reset(rng, positions=np.tile([1e39, y], (4, 1)))
    inside = np.tile([edge - 1e-3, y], (4, 1))
    task.reset(rng, positions=inside)
    np.testing.assert_array_equal(task.positions[0], inside.astype(np.float32))
    task.step(rng, task.check_actions(np.full((1, 4, 4), 0.5, np.float32)))


def test_a_non_finite_action_is_named_on_the_chunked_clip():
    """Above one chunk of agents the clip runs chunk by chunk: the error still
    names the agent and the control, before anything moved."""
    env = gym.make_vec("swarm_envs/Coverage-v1", num_envs=1, n_agents=30_000)
    env.reset(seed=0)
    before = env.unwrapped.positions
    act = np.full(env.action_space.shape, 0.5, dtype=np.float32)
    act[0, 20_001, 1] = np.inf
    with pytest.raises(ValueError, match=r"20001.*inf in drift\[0\]"):
        env.step(act)
    np.testing.assert_array_equal(env.unwrapped.positions, before)


@pytest.mark.parametrize(
    "kw, aligned",
    [
        ({}, True),
        ({"dim": 1, "field": "sin"}, True),
        ({"dim": 3, "field": "gaussian_mixture"}, False),  # (a 96³ table)
        ({"metric_grid": 5}, False),
        ({"metric_grid": (8, 4)}, False),
    ],
)
def test_the_aligned_lookup_gives_the_grids_cells(kw, aligned):
    """The integer lookup of power-of-two grids and the grids' own cell_index:
    the same table cells, metric cells and counts (cell edges, walls, B = 3)."""
    from swarm_envs.tasks.coverage_lookup import CellLookup

    task = CoverageTask(3, n_agents=5000, **kw)
    look = task._lookup
    assert look.aligned == aligned
    rng = np.random.default_rng(8)
    x = rng.random((3, 5000, task.dim)).astype(np.float32)
    x[:, :9, 0] = np.arange(9) / 8  # metric cell edges
    x[:, -1] = 1.0  # the upper wall
    general = CellLookup(look.table_grid, look.metric_grid, False, 3, 5000)
    for got, want in zip(look(x), general(x)):
        np.testing.assert_array_equal(got, want)
