"""Agents that sense each other: neighbour search, density features, collisions, laws."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401
from swarm_envs import CoverageConfig, coverage_v2
from swarm_envs.core.domain import Box
from swarm_envs.core.domain_presets import domain_for_field
from swarm_envs.core.engine import fast_available, use_backend
from swarm_envs.core.engine import neighbours as nb
from swarm_envs.core.engine.collisions import Collisions
from swarm_envs.core.fields import constant_field
from swarm_envs.core.layout import OBSERVATION_NAMES, Layout
from swarm_envs.core.sensing import neighbour_blocks
from swarm_envs.policies import (
    DensityDiffusionLaw,
    DensityDriftLaw,
    DensityFeedbackLaw,
    DiffusionLaw,
)
from swarm_envs.tasks.coverage import CoverageTask
from swarm_envs.wrappers import AgentVecEnv

SENSE = ("field", "gradient", "density", "density_gradient", "neighbours")
BACKENDS = ["numpy", "numba"] if fast_available() else ["numpy"]


def _domains():
    field = constant_field()
    occ = np.ones((8, 8), dtype=bool)
    occ[3:5, 2:6] = False
    square = [[0.1, 0.1], [0.9, 0.1], [0.9, 0.9], [0.1, 0.9]]
    hole = [[0.4, 0.4], [0.6, 0.4], [0.6, 0.6], [0.4, 0.6]]
    return {
        "box": field.domain,
        "occupancy": domain_for_field(occ, field, None),
        "polygon": domain_for_field([square, hole], field, None),
        "rooms": domain_for_field("rooms", field, None),
    }


# ------------------------------------------------------------------ layout
def test_layout_sized_name_and_old_layouts_unchanged():
    old = Layout(("field", "gradient", "state", "time"), 2)
    assert old.size == 5 and old.labels[1] == "gradient[0]"
    lay = Layout(
        ("field", "neighbours", "density"),
        2,
        OBSERVATION_NAMES,
        {"neighbours": ([-1, -1, 0] * 3, [1, 1, 1] * 3), "density": (0, 5)},
        widths={"neighbours": 9},
    )
    assert lay.size == 11 and lay.columns["neighbours"] == slice(1, 10)
    np.testing.assert_array_equal(lay.low[1:4], [-1, -1, 0])
    parts = lay.split(np.arange(22.0).reshape(2, 11))
    assert parts["neighbours"].shape == (2, 9) and parts["density"].shape == (2,)
    with pytest.raises(ValueError, match="neighbours"):
        Layout(("neighbours",), 2, OBSERVATION_NAMES)


# --------------------------------------------------------- neighbour search
@pytest.mark.parametrize("name", ["box", "occupancy", "polygon", "rooms"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_neighbours_equal_brute_force_on_every_domain(name, backend):
    dom = _domains()[name]
    rng = np.random.default_rng(len(name))
    x = dom.sample_uniform(rng, (3, 400)).astype(np.float32)
    x[0, 1] = x[0, 0]  # (a coincident pair)
    count, nearest = nb.brute_force(x, 0.09, 6)
    with use_backend(backend):
        got = nb.search(x, dom.low, dom.high, 0.09, 6, True, threads=2)
    np.testing.assert_array_equal(got.count, count)
    np.testing.assert_array_equal(got.nearest, nearest)
    ref = nb.search_reference(x, 0.09, 6)
    np.testing.assert_array_equal(got.ksum, ref.ksum)
    np.testing.assert_array_equal(got.gsum, ref.gsum)
    np.testing.assert_array_equal(got.offsets, ref.offsets)


@pytest.mark.parametrize("name", ["box", "rooms"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_k_nearest_alone_equal_brute_force(name, backend):
    # (without the sums the twin scans cells of side r/2: another code path)
    dom = _domains()[name]
    rng = np.random.default_rng(7)
    x = dom.sample_uniform(rng, (2, 500)).astype(np.float32)
    x[0, 1] = x[0, 0]
    x[1, 3] = x[1, 2] + np.float32(0.01)  # (ties in distance broken by index)
    x[1, 4] = x[1, 2] - np.float32(0.01)
    count, nearest = nb.brute_force(x, 0.08, 7)
    ref = nb.search_reference(x, 0.08, 7, sums=False)
    with use_backend(backend):
        got = nb.search(x, dom.low, dom.high, 0.08, 7, False, threads=2)
    np.testing.assert_array_equal(got.count, count)
    np.testing.assert_array_equal(got.nearest, nearest)
    np.testing.assert_array_equal(got.offsets, ref.offsets)


@pytest.mark.parametrize("dim", [1, 3])
def test_neighbours_other_dimensions(dim):
    rng = np.random.default_rng(dim)
    x = rng.random((2, 300, dim)).astype(np.float32)
    count, nearest = nb.brute_force(x, 0.2, 4)
    for k, sums in ((4, True), (4, False), (0, False)):
        got = nb.search(x, np.zeros(dim), np.ones(dim), 0.2, k, sums, threads=1)
        np.testing.assert_array_equal(got.count, count)
        if k:
            np.testing.assert_array_equal(got.nearest, nearest)


@pytest.mark.skipif(not fast_available(), reason="numba not installed")
def test_search_does_not_depend_on_threads():
    rng = np.random.default_rng(5)
    x = rng.random((2, 20000, 2)).astype(np.float32)
    a = nb.search(x, np.zeros(2), np.ones(2), 0.02, 8, True, threads=1)
    b = nb.search(x, np.zeros(2), np.ones(2), 0.02, 8, True, threads=3)
    for f in ("count", "ksum", "gsum", "nearest", "offsets"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


# ------------------------------------------------------------ the density
def _uniform_density(n, b, r, domain=None, seed=0):
    task = CoverageTask(
        b,
        version=2,
        field="constant",
        n_agents=n,
        init="uniform",
        observations=("density", "density_gradient"),
        sensing_radius=r,
        domain=domain,
    )
    task.reset(np.random.default_rng(seed))
    return task.observe(), task.positions


def test_density_unbiased_at_walls_for_a_uniform_swarm():
    r = 0.05
    obs, x = _uniform_density(100_000, 4, r)
    q, gx = obs[..., 0], obs[..., 1]
    wall = np.minimum(x, 1 - x).min(-1) < r
    corner = np.minimum(x, 1 - x).max(-1) < r
    assert abs(q.mean() - 1) < 0.005
    assert abs(q[wall].mean() - 1) < 0.01
    assert abs(q[corner].mean() - 1) < 0.03
    # without the correction an agent at a wall reads about half
    left = x[..., 0] < 0.2 * r
    assert abs(gx[left].mean()) < 0.3 * gx[left].std()
    # relative noise ≈ 1/√(n_eff), n_eff = ¾ N π r² in 2-D
    bulk = ~wall
    expect = 1 / np.sqrt(0.75 * 100_000 * np.pi * r * r)
    assert 0.8 * expect < q[bulk].std() < 1.25 * expect


def _sensing(method, n, r, domain=None, dim=2, field="constant"):
    task = CoverageTask(
        1,
        version=2,
        field=field,
        dim=dim,
        n_agents=n,
        observations=("density", "density_gradient"),
        sensing_radius=r,
        domain=domain,
        sensing_method=method,
        init="uniform",
    )
    return task


def test_binned_density_agrees_with_the_exact_estimate():
    # The binned estimate is the exact one with K smoothed by the grid's hats
    # (h = r/4). Measured here (a uniform swarm of 20 000 on the rooms domain,
    # r = 0.02, walls inside): the per-agent difference is 0.086 of the
    # estimator's own noise (RMS), the means agree to 2·10⁻⁴, the correlation is
    # 0.997, and the gradient differs by 0.44 of its spread (∇K jumps at |s| = r,
    # so the hats' smoothing changes it more).
    exact = _sensing("exact", 20_000, 0.02, domain="rooms")
    binned = _sensing("binned", 20_000, 0.02, domain="rooms")
    rng = np.random.default_rng(4)
    exact.reset(rng)
    x = exact.positions.copy()
    binned.reset(rng, options={"positions": x})
    a, b = exact.observe(), binned.observe()
    q_a, q_b = a[..., 0], b[..., 0]
    noise = 1 / np.sqrt(0.75 * 20_000 * np.pi * 0.02**2)
    diff = np.sqrt(np.mean((q_a - q_b) ** 2))
    g = np.sqrt(np.mean((a[..., 1:] - b[..., 1:]) ** 2))
    assert diff < 0.15 * noise
    assert abs(q_a.mean() - q_b.mean()) < 3e-3
    assert g < 0.6 * a[..., 1:].std()
    assert np.corrcoef(q_a.ravel(), q_b.ravel())[0, 1] > 0.99


@pytest.mark.parametrize("dim", [1, 3])
def test_binned_density_unbiased_in_other_dimensions(dim):
    task = _sensing(
        "binned", 40_000 if dim == 1 else 60_000, 0.02 if dim == 1 else 0.12, dim=dim
    )
    task.reset(np.random.default_rng(dim))
    q = task.observe()[..., 0]
    assert abs(q.mean() - 1) < 0.01


@pytest.mark.skipif(not fast_available(), reason="numba not installed")
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_binned_density_same_bits_on_every_backend_and_thread_count(dim):
    from swarm_envs.core.sensing import Sensing

    task = _sensing("binned", 3000, 0.1, dim=dim)
    task.reset(np.random.default_rng(0))
    dom = task.domain
    field = task.field
    x = task.positions.astype(np.float32)
    f = np.ones(x.shape[:2])
    g = np.zeros(x.shape)
    names = ("density", "density_gradient")
    outs = []
    for backend, threads in (("numpy", 1), ("numba", 1), ("numba", 3)):
        s = Sensing(dom, 0.1, 3000, 8, field, threads, "binned")
        with use_backend(backend):
            outs.append(s.features(x, f, g, names))
    for o in outs[1:]:
        for name in names:
            np.testing.assert_array_equal(o[name], outs[0][name])


def test_sensing_method_is_checked_and_exact_stays_reachable():
    with pytest.raises(ValueError, match="sensing_method"):
        CoverageTask(1, version=2, observations=("density",), sensing_method="fast")
    task = _sensing("exact", 500, 0.1)
    assert task.sensing is not None and task.sensing.method == "exact"
    assert _sensing("binned", 500, 0.1).sensing.binned is not None


def test_density_unbiased_on_an_occupancy_domain():
    occ = np.ones((8, 8), dtype=bool)
    occ[3:5, 2:6] = False
    obs, _x = _uniform_density(60_000, 4, 0.06, domain=occ)
    assert abs(obs[..., 0].mean() - 1) < 0.01


def test_density_reads_mu_f_ratio():
    # A swarm sampled from μ_F reads ≈ 1 on a non-uniform field.
    task = CoverageTask(
        2,
        version=2,
        field="sin",
        dim=2,
        n_agents=40_000,
        observations=("field", "density"),
    )
    rng = np.random.default_rng(3)
    pts = task.domain.sample_uniform(rng, (400_000,))
    f = task.field.value(pts)
    keep = rng.random(pts.shape[0]) < f / f.max()
    x = pts[keep][: 2 * 40_000].reshape(2, 40_000, 2)
    task.reset(rng, options={"positions": x})
    q = task.observe()[..., 1]
    assert abs(np.median(q) - 1) < 0.05


# --------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"sensing_radius": -0.1}, "sensing_radius"),
        ({"sensing_radius": 2.0}, "sensing_radius"),
        ({"k_neighbours": 50, "n_agents": 20}, "k_neighbours"),
        ({"agent_radius": -1.0}, "agent_radius"),
        ({"collisions": "hard"}, "agent_radius"),
        ({"collisions": "bouncy", "agent_radius": 0.01}, "collisions"),
        ({"agent_radius": 0.1, "collisions": "hard"}, "agent_radius"),
    ],
)
def test_bad_sensing_input_raises_naming_it_on_every_face(kw, match):
    base = {"observations": SENSE, "n_agents": 200, **kw}
    makers = [
        lambda: gym.make("swarm_envs/Coverage-v2", **base),
        lambda: gym.make_vec("swarm_envs/Coverage-v2", num_envs=2, **base),
        lambda: coverage_v2.parallel_env(**base),
        lambda: AgentVecEnv(1, config=CoverageConfig.defaults(2).replace(**base)),
    ]
    for make in makers:
        with pytest.raises(ValueError, match=match):
            make()


# ------------------------------------------------------------------- faces
@pytest.mark.parametrize("face", ["gym", "vector", "parallel", "agentvec"])
def test_faces_with_sensing_observations(face):
    kw = {
        "observations": SENSE,
        "controls": ("diffusion", "drift"),
        "n_agents": 300,
        "max_steps": 5,
    }
    if face == "gym":
        env = gym.make("swarm_envs/Coverage-v2", **kw)
        obs, _ = env.reset(seed=0)
        law = DensityFeedbackLaw.for_env(env)
        assert env.observation_space.contains(obs)
        for _ in range(3):
            obs, *_ = env.step(law(obs))
            assert env.observation_space.contains(obs)
        assert env.unwrapped.sensing_radius > 0
    elif face == "vector":
        env = gym.make_vec("swarm_envs/Coverage-v2", num_envs=2, **kw)
        obs, _ = env.reset(seed=0)
        law = DensityFeedbackLaw.for_env(env)
        act = law(obs)
        assert act.shape == (2, 300, 3)
        obs, *_ = env.step(act)
        assert env.single_observation_space.contains(obs[0])
    elif face == "parallel":
        env = coverage_v2.parallel_env(**kw)
        obs, _ = env.reset(seed=0)
        law = DensityFeedbackLaw.for_env(env)
        obs, *_ = env.step(law.act(obs))
        a0 = env.agents[0]
        assert env.observation_space(a0).contains(obs[a0])
    else:
        env = AgentVecEnv(1, config=CoverageConfig.defaults(2).replace(**kw))
        obs = env.reset()
        law = DensityFeedbackLaw.for_env(env)
        env.step(law(obs))
        assert env.observation_space.contains(env.step(law(obs))[0][0])
    env.close()


def test_for_env_names_what_is_missing():
    env = gym.make("swarm_envs/Coverage-v2", observations=("field",), n_agents=100)
    with pytest.raises(ValueError, match=r"density.*observations="):
        DensityFeedbackLaw.for_env(env)
    env = gym.make(
        "swarm_envs/Coverage-v2",
        observations=SENSE,
        controls=("diffusion",),
        n_agents=100,
    )
    with pytest.raises(ValueError, match="drift"):
        DensityDriftLaw.for_env(env)
    DensityDiffusionLaw.for_env(env)  # (needs no gradient, no drift)


def test_neighbours_feature_layout():
    env = gym.make(
        "swarm_envs/Coverage-v2",
        observations=("neighbours",),
        k_neighbours=4,
        n_agents=500,
        sensing_radius=0.1,
    )
    obs, _ = env.reset(seed=1)
    blocks = obs.reshape(500, 4, 3)
    x = env.unwrapped.positions
    _count, nearest = nb.brute_force(x[None].astype(np.float32), 0.1, 4)
    np.testing.assert_array_equal(blocks[..., 2], nearest[0] >= 0)
    i = np.flatnonzero(nearest[0, :, 0] >= 0)[0]
    np.testing.assert_allclose(blocks[i, 0, :2], x[nearest[0, i, 0]] - x[i], atol=1e-7)
    assert np.all(blocks[nearest[0] < 0] == 0)
    offsets, mask = neighbour_blocks(obs, env.unwrapped.obs_layout, 2)
    assert offsets.shape == (500, 4, 2) and mask.shape == (500, 4)
    np.testing.assert_array_equal(mask, nearest[0] >= 0)
    np.testing.assert_array_equal(offsets, blocks[..., :2])


def test_sensing_is_v2_only():
    with pytest.raises(ValueError, match="streams='engine'"):
        gym.make("swarm_envs/Coverage-v1", observations=("field", "density"))


def test_old_ids_unchanged_by_the_new_fields():
    # The new config fields default off: the v2 observation of ("field",) is the
    # same array with and without them spelled out.
    a = gym.make("swarm_envs/Coverage-v2", n_agents=200)
    b = gym.make(
        "swarm_envs/Coverage-v2",
        n_agents=200,
        k_neighbours=3,
        sensing_radius=0.2,
        render_sensing=True,
    )
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    act = np.full((200, 4), 0.3, dtype=np.float32)
    for _ in range(3):
        oa, *_ = a.step(act)
        ob, *_ = b.step(act)
    np.testing.assert_array_equal(oa, ob)


# -------------------------------------------------------------- collisions
def test_hard_core_agents_never_overlap():
    env = gym.make_vec(
        "swarm_envs/Coverage-v2",
        num_envs=2,
        n_agents=1500,
        observations=("field",),
        controls=("diffusion",),
        agent_radius=0.003,
        collisions="hard",
        max_steps=100,
    )
    law = DiffusionLaw.for_env(env)
    obs, _ = env.reset(seed=0)
    coll = env.unwrapped.task.engine.collisions
    for _ in range(15):
        obs, *_ = env.step(law(obs))
        x = np.asarray(env.unwrapped.positions, dtype=np.float32)
        assert coll.overlaps(x.reshape(-1, 2)) == 0
        for xb in x:
            d = np.sqrt(((xb[:, None] - xb[None]) ** 2).sum(-1).astype(np.float64))
            d[np.arange(len(xb)), np.arange(len(xb))] = np.inf
            assert d.min() >= 2 * 0.003 * (1 - 1e-6)


def test_collisions_on_a_polygon_domain_and_refused_start():
    dom = _domains()["polygon"]
    c = Collisions("hard", 0.01, dom, 200)
    rng = np.random.default_rng(0)
    x = dom.sample_uniform(rng, (200,)).astype(np.float32)
    c(x)
    assert c.overlaps(x) == 0 and dom.contains(x).all()
    env = gym.make(
        "swarm_envs/Coverage-v2", n_agents=10, agent_radius=0.05, collisions="hard"
    )
    env.reset(seed=0)
    before = env.unwrapped.positions.copy()
    with pytest.raises(ValueError, match="overlap"):
        env.reset(seed=1, options={"positions": np.full((10, 2), 0.5)})
    np.testing.assert_array_equal(env.unwrapped.positions, before)


def test_box_domain_helper():
    assert isinstance(_domains()["box"], Box)
