"""The kinematic models: walls exact for any step, bad input refused, laws reach μ_F.

Engine-level checks of the unicycle, run-and-tumble and second-order models (the
specular fold of position *and* heading/velocity, the slide rule), the config's
checks (naming what is wrong, the state unchanged), a hypothesis test that no
agent ever leaves the free space on any domain, and the laws' particles against
the sampling floor.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarm_envs
from swarm_envs import CoverageConfig
from swarm_envs.core.domain import Box
from swarm_envs.core.dynamics import RunAndTumble, SecondOrder, Unicycle
from swarm_envs.core.dynamics._kinematics import sincos
from swarm_envs.core.engine import ActionBounds, Engine, fast_available, use_backend
from swarm_envs.policies import DiffusionLaw, LangevinLaw, SpeedLaw, TumbleLaw
from swarm_envs.tasks.coverage import CoverageTask

BOX = Box([0.0, 0.0], [1.0, 1.0])


def _engine(model, n=1, domain=BOX):
    eng = Engine(model, domain, 1, n, threads=1)
    eng.seed(np.random.default_rng(0))
    return eng


def _bounds(*limits):
    lo = np.array([a for a, _ in limits], dtype=np.float32)
    hi = np.array([b for _, b in limits], dtype=np.float32)
    return ActionBounds.from_limits(lo, hi)


def _step(eng, actions, cols, bounds, dt=1.0):
    eng.step(np.ascontiguousarray(actions, dtype=np.float32), cols, bounds, dt)


# ----------------------------------------------------------------- sincos
def test_sincos_matches_numpy_within_a_few_ulp():
    t = np.concatenate([np.linspace(-50, 50, 200001), [0.0, np.pi, -np.pi / 2]])
    s, c = sincos(t)
    np.testing.assert_allclose(s, np.sin(t), rtol=0, atol=4e-16 * 50)
    np.testing.assert_allclose(c, np.cos(t), rtol=0, atol=4e-16 * 50)
    np.testing.assert_allclose(s * s + c * c, 1.0, atol=1e-15)


# ------------------------------------------------------------------ walls
@pytest.mark.parametrize(
    "length, x_end, flipped",
    [(0.3, 0.8, False), (0.7, 0.8, True), (1.7, 0.2, False), (2.3, 0.8, False)],
)
def test_unicycle_specular_fold_of_position_and_heading(length, x_end, flipped):
    # from x = 0.5 heading +x: the straight path's end folded into [0, 1], the
    # heading's x component flipped once per reflection
    eng = _engine(Unicycle(d_rot=0.0))
    eng.place([0], [[0.5, 0.25]], state=[[[1.0, 0.0, 0.0]]])
    _step(eng, [[length, 0.0]], {"speed": 0, "turn": 1}, _bounds((0, 10), (-1, 1)))
    np.testing.assert_allclose(eng.positions[0, 0], [x_end, 0.25], atol=1e-6)
    heading = eng.state("heading")[0, 0]
    np.testing.assert_array_equal(heading, [-1.0 if flipped else 1.0, 0.0])
    assert eng.state("wall_contact")[0, 0, 0] == float(length > 0.5)


def test_unicycle_slide_stops_at_the_wall_and_keeps_heading():
    eng = _engine(Unicycle(d_rot=0.0, walls="slide"))
    e = np.array([0.6, 0.8], dtype=np.float32)
    eng.place([0], [[0.9, 0.2]], state=[[[*e, 0.0]]])
    _step(eng, [[0.5, 0.0]], {"speed": 0, "turn": 1}, _bounds((0, 10), (-1, 1)))
    # x stops at the wall, y slides the whole 0.5 · 0.8
    np.testing.assert_allclose(eng.positions[0, 0], [1.0, 0.6], atol=1e-6)
    np.testing.assert_array_equal(eng.state("heading")[0, 0], e)
    assert eng.state("wall_contact")[0, 0, 0] == 1.0


def test_unicycle_turn_rotates_the_heading():
    eng = _engine(Unicycle(d_rot=0.0))
    eng.place([0], [[0.5, 0.5]], state=[[[1.0, 0.0, 0.0]]])
    _step(eng, [[0.0, np.pi / 2]], {"speed": 0, "turn": 1}, _bounds((0, 1), (-2, 2)))
    np.testing.assert_allclose(eng.state("heading")[0, 0], [0.0, 1.0], atol=1e-7)


def test_second_order_specular_flips_velocity_and_slide_zeroes_it():
    for walls, u_end in (("specular", -2.0), ("slide", 0.0)):
        eng = _engine(SecondOrder(friction=1e-9, noise=0.0, walls=walls))
        eng.place([0], [[0.9, 0.5]], state=[[[2.0, 0.5, 0.0]]])
        _step(eng, [[0.0, 0.0]], {"force": 0}, _bounds((-1, 1), (-1, 1)), dt=0.1)
        x = eng.positions[0, 0]
        u = eng.state("velocity")[0, 0]
        np.testing.assert_allclose(u, [u_end, 0.5], atol=1e-6)
        np.testing.assert_allclose(
            x, [0.9 if walls == "specular" else 1.0, 0.55], atol=1e-6
        )


def test_run_and_tumble_tumbles_at_its_rate():
    n = 20000
    eng = _engine(RunAndTumble(), n)
    eng.place([0], np.full((n, 2), 0.5), state=np.tile([1.0, 0.0, 0.0], (1, n, 1)))
    _step(
        eng,
        np.tile([0.0, 2.0], (n, 1)),
        {"speed": 0, "tumble": 1},
        _bounds((0, 1), (0, 5)),
        0.1,
    )
    h = eng.state("heading")[0]
    moved = (h[:, 0] != 1.0).mean()
    assert abs(moved - (1 - np.exp(-0.2))) < 0.01  # P(tumble) = 1 − e^{−λ dt}
    ang = np.arctan2(h[h[:, 0] != 1.0, 1], h[h[:, 0] != 1.0, 0])
    counts = np.histogram(ang, 8, (-np.pi, np.pi))[0]
    assert counts.min() > 0.85 * counts.mean()


def test_specular_walls_keep_a_uniform_heading_law_uniform():
    # uniform field: positions and headings uniform is the stationary law; after
    # many wall hits both stay uniform (chi-square, 16 angle and 16 cell bins)
    task = CoverageTask(
        1,
        version=2,
        field="constant",
        n_agents=20000,
        dynamics="unicycle",
        d_rot=0.0,
        init="uniform",
    )
    rng = np.random.default_rng(1)
    task.reset(rng)
    act = np.zeros((1, 20000, 2), dtype=np.float32)
    act[..., 0] = 30.0
    for _ in range(60):  # 60 steps of 0.06: every agent meets a wall several times
        task.act(rng, act)
    h = task.headings()
    ang = np.arctan2(h[:, 1], h[:, 0])
    for counts in (
        np.histogram(ang, 16, (-np.pi, np.pi))[0],
        np.histogram2d(*task.positions[0].T, bins=4, range=[[0, 1], [0, 1]])[0].ravel(),
    ):
        e = counts.sum() / counts.size
        chi2 = ((counts - e) ** 2 / e).sum()
        assert chi2 < 40.0  # (15 degrees of freedom: p ≈ 5e-4)
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=2e-7)


# ------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kw, match",
    [
        ({"dynamics": "teleport"}, "dynamics must be one of"),
        (
            {"observations": ("field", "heading")},
            "not features of dynamics='diffusive'",
        ),
        ({"dynamics": "unicycle", "observations": ("velocity",)}, "not features"),
        ({"dynamics": "second_order", "observations": ("heading",)}, "not features"),
        ({"dynamics": "unicycle", "controls": ("force",)}, "not controls of"),
        ({"dynamics": "unicycle", "controls": ("turn",)}, "needs the control 'speed'"),
        ({"walls": "slide"}, "dynamics='diffusive' reflects"),
        ({"dynamics": "unicycle", "walls": "sticky"}, "walls"),
        ({"dynamics": "unicycle", "turn_max": float("nan")}, "turn_max"),
        ({"dynamics": "unicycle", "turn_max": 2000.0}, "turn_max=2000"),
        ({"dynamics": "unicycle", "dim": 3, "field": "gaussian_mixture"}, "2-D only"),
        ({"dynamics": "second_order", "friction": 0.0}, "friction"),
        ({"dynamics": "unicycle", "controls": ("speed", "warp")}, "warp"),
    ],
)
def test_bad_settings_raise_naming_them(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make("swarm_envs/Coverage-v2", **kw)


def test_model_defaults_replace_the_diffusive_controls_only_when_none_are_named():
    assert CoverageConfig.defaults(2).controls == ("diffusion", "drift", "switching")
    cfg = CoverageConfig.make(version=2, dynamics="unicycle")
    assert cfg.controls == ("speed", "turn")
    assert CoverageConfig.make(version=2, dynamics="run_and_tumble").controls == (
        "speed",
        "tumble",
    )
    assert CoverageConfig.make(version=2, dynamics="second_order").controls == (
        "force",
    )
    assert CoverageConfig.from_dict(cfg.to_dict()) == cfg


def test_nan_action_refused_state_unchanged():
    env = gym.make(
        "swarm_envs/Coverage-v2",
        n_agents=30,
        dynamics="unicycle",
        observations=("field", "heading"),
    )
    env.reset(seed=0)
    env.step(env.action_space.sample())
    task = env.unwrapped.task
    x, h = task.positions, task.headings()
    bad = env.action_space.sample()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="agent"):
        env.step(bad)
    np.testing.assert_array_equal(task.positions, x)
    np.testing.assert_array_equal(task.headings(), h)


def test_trajectories_repeat_and_do_not_depend_on_threads():
    def run(threads):
        env = gym.make(
            "swarm_envs/Coverage-v2",
            n_agents=40000,
            dynamics="unicycle",
            threads=threads,
            max_steps=10,
        )
        env.reset(seed=5)
        rng = np.random.default_rng(2)
        for _ in range(3):
            env.step(rng.uniform(-1, 40, (40000, 2)).astype(np.float32))
        return env.unwrapped.positions, env.unwrapped.task.headings()

    a, b = run(1), run(2)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


# ---------------------------------------------------------- free space
DOMAINS = [
    None,
    "rooms",
    "obstacles",
    "maze",
    [[(0, 0), (1, 0), (1, 1), (0, 1)], [(0.3, 0.3), (0.7, 0.3), (0.5, 0.7)]],
]


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    domain=st.sampled_from(range(len(DOMAINS))),
    dynamics=st.sampled_from(["unicycle", "run_and_tumble", "second_order"]),
    walls=st.sampled_from(["specular", "slide"]),
    scale=st.sampled_from([0.1, 1.0, 10.0, 200.0]),
    seed=st.integers(0, 2**16),
)
def test_agents_never_leave_the_free_space(domain, dynamics, walls, scale, seed):
    kw = {"speed_max": 30.0 * scale, "force_max": 300.0 * scale, "noise": 14.0 * scale}
    env = gym.make(
        "swarm_envs/Coverage-v2",
        n_agents=200,
        dynamics=dynamics,
        walls=walls,
        domain=DOMAINS[domain],
        init="uniform",
        **kw,
    )
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    dom = env.unwrapped.domain
    for _ in range(4):
        low, high = env.action_space.low, env.action_space.high
        env.step(rng.uniform(low, high).astype(np.float32))
        x = env.unwrapped.positions
        assert dom.contains(x).all()
        h = env.unwrapped.task.headings()
        if h is not None:
            np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=1e-6)


# ------------------------------------------------------------------ laws
def test_laws_need_their_dynamics_and_features():
    diff = gym.make("swarm_envs/Coverage-v2", n_agents=10)
    with pytest.raises(TypeError, match="SpeedLaw is a law of coverage envs"):
        SpeedLaw.for_env(diff)
    so = gym.make("swarm_envs/Coverage-v2", n_agents=10, dynamics="second_order")
    with pytest.raises(ValueError, match=r"needs observations \['gradient'\]"):
        LangevinLaw.for_env(so)
    rt = gym.make("swarm_envs/Coverage-v2", n_agents=10, dynamics="run_and_tumble")
    law = TumbleLaw.for_env(rt)
    obs, _ = rt.reset(seed=0)
    act = law(obs)
    f = obs[:, 0].astype(np.float64)
    fmin = rt.unwrapped.task.field.min
    np.testing.assert_allclose(act[:, 0], 30.0 * fmin / f, rtol=1e-6)
    np.testing.assert_allclose(act[:, 1], 100.0 * fmin / f, rtol=1e-6)
    assert act[:, 0].max() <= 30.0 * (1 + 1e-6)
    with pytest.raises(TypeError):
        DiffusionLaw.for_env(object())


@pytest.mark.parametrize(
    "dynamics, walls, law, obs",
    [
        ("unicycle", "specular", SpeedLaw, ("field",)),
        ("run_and_tumble", "specular", TumbleLaw, ("field",)),
        ("second_order", "specular", LangevinLaw, ("field", "gradient")),
    ],
)
def test_particles_reach_mu_f(dynamics, walls, law, obs):
    env = gym.make_vec(
        "swarm_envs/Coverage-v2",
        num_envs=4,
        n_agents=3000,
        dynamics=dynamics,
        walls=walls,
        observations=obs,
        max_steps=1200,
    )
    pol = law.for_env(env)
    o, _ = env.reset(seed=0)
    ratios = []
    for t in range(1000):
        o, _, _, _, info = env.step(pol(o))
        if t >= 800:
            ratios.append(np.mean(info["distance"]) / info["floor"][0])
    assert np.mean(ratios) < 1.3


def test_slide_walls_bias_the_speed_law():
    env = gym.make(
        "swarm_envs/Coverage-v2",
        n_agents=3000,
        dynamics="unicycle",
        walls="slide",
        max_steps=400,
    )
    pol = SpeedLaw.for_env(env)
    o, _ = env.reset(seed=0)
    for _ in range(300):
        o, _, _, _, info = env.step(pol(o))
    assert info["distance"] > 8 * info["floor"]
    # the wall excess: agents within one metric cell of a wall, against μ_F's
    task = env.unwrapped.task
    x = task.positions[0]
    near = ((x < 1 / 8) | (x > 7 / 8)).any(axis=1).mean()
    p = task.target.reshape(8, 8)
    share = 1.0 - p[1:-1, 1:-1].sum()  # μ_F's mass in the cells along the walls
    assert near > 0.9 and near / share > 2.0


def test_specular_heading_on_an_occupancy_wall():
    free = np.ones((4, 4), dtype=bool)
    free[3, :] = False  # a wall at x = 0.75
    from swarm_envs.core.domain_presets import as_domain

    dom = as_domain(free, BOX)
    eng = _engine(Unicycle(d_rot=0.0), domain=dom)
    eng.place([0], [[0.5, 0.3]], state=[[[0.6, 0.8, 0.0]]])
    _step(eng, [[0.5, 0.0]], {"speed": 0, "turn": 1}, _bounds((0, 1), (-1, 1)))
    # to x = 0.75 and back: 0.5 + 0.3 = 0.8 → 0.7; y = 0.3 + 0.4
    np.testing.assert_allclose(eng.positions[0, 0], [0.7, 0.7], atol=1e-6)
    np.testing.assert_allclose(eng.state("heading")[0, 0], [-0.6, 0.8], atol=1e-6)
    assert eng.state("wall_contact")[0, 0, 0] == 1.0


@pytest.mark.skipif(not fast_available(), reason="numba not installed")
@pytest.mark.parametrize("walls", ["specular", "slide"])
@pytest.mark.parametrize(
    "dynamics, controls",
    [
        ("unicycle", ("speed", "turn")),
        ("unicycle", ("speed",)),
        ("run_and_tumble", ("speed", "tumble")),
        ("run_and_tumble", ("speed",)),
        ("second_order", ("force",)),
    ],
)
def test_fast_twins_give_the_reference_bits(walls, dynamics, controls):
    feature = "velocity" if dynamics == "second_order" else "heading"

    def run(backend, threads):
        with use_backend(backend):
            env = gym.make(
                "swarm_envs/Coverage-v2",
                n_agents=20000,
                dynamics=dynamics,
                walls=walls,
                controls=controls,
                threads=threads,
                observations=("field", feature, "wall_contact"),
            )
            obs, _ = env.reset(seed=1)
            rng = np.random.default_rng(0)
            out = []
            for _ in range(4):
                low, high = env.action_space.low, env.action_space.high
                act = rng.uniform(1.5 * low, 1.5 * high).astype(np.float32)
                obs, r, *_ = env.step(act)
                out.append((env.unwrapped.positions, obs, r))
            return out

    for (x, o, r), (y, p, s) in zip(run("numpy", 1), run("numba", 2), strict=True):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(o, p)
        assert r == s


@pytest.mark.skipif(
    "unicycle_slide" not in swarm_envs.policies.available_policies(),
    reason="not shipped",
)
def test_shipped_slide_policy_turns_back_on_contact():
    from swarm_envs.policies import load_policy

    pol = load_policy("unicycle_slide")
    assert pol.env_kwargs["dynamics"] == "unicycle"
    assert pol.env_kwargs["walls"] == "slide"
    env = gym.make("swarm_envs/Coverage-v2", **{**pol.env_kwargs, "n_agents": 50})
    acting = pol.for_env(env)
    obs, _ = env.reset(seed=0)
    obs[:, 3] = 0.0
    free = acting(obs)
    obs[:, 3] = 1.0
    touching = acting(obs)
    law = SpeedLaw.for_env(env)(obs)
    np.testing.assert_allclose(free[:, 0], law[:, 0], rtol=1e-4)  # the law's speed
    assert np.abs(free[:, 1]).max() < 1.0  # no turn in the open
    assert touching[:, 1].min() > 500.0  # ≥ 1 rad per step of 0.002 on contact


def test_benchmark_runs_the_kinematic_laws(tmp_path):
    from swarm_envs.benchmark import default_policies, reference_law, run_benchmark

    assert default_policies("unicycle")[0] == "speed law"
    assert "speed law" not in default_policies()
    assert reference_law(("speed", "turn")) == "speed law"
    kw = {"n_agents": 300, "max_steps": 50, "streams": "engine", "dynamics": "unicycle"}
    res = run_benchmark(
        ["speed law"], seeds=2, env_kwargs=kw, out=None, verbose=False, analysis=False
    )
    assert res[0].policy == "speed law" and res[0].final_mean < res[0].curve[0]


def test_cli_checks_dynamics_with_the_other_settings(capsys):
    from swarm_envs.cli import main

    assert main(["benchmark", "--dynamics", "unicycle", "--policies", "speed law"]) == 2
    assert "streams='engine'" in capsys.readouterr().err
