"""Field estimation on domains with walls: the finite-volume heat semigroup, the
spectral estimator in its eigenbasis, the task's domain= keyword and bad input."""

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401
from swarm_envs import FieldEstimationConfig
from swarm_envs.core import Box, CellGrid, as_field, obstacles_domain, rooms_domain
from swarm_envs.estimation import observer_policy
from swarm_envs.estimation.data import (
    ObservedCells,
    estimation_error,
    simulate_counts,
)
from swarm_envs.estimation.domain_heat import DomainHeat
from swarm_envs.estimation.heat import heat_forward_matrix
from swarm_envs.estimation.spectral import SpectralEstimator
from swarm_envs.tasks.field_estimation import FieldEstimationTask

ROOMS = rooms_domain(0.25, resolution=32)
OBSTACLES = obstacles_domain(6, 0.08, seed=1, resolution=32)  # [0.7, 1]² is free
O_2D = ((0.7, 0.7), (1.0, 1.0))


def _nested_sources(heat, grid_shape):
    """Unit densities on the cells of a coarser grid, on the finite volumes."""
    ratio = np.asarray(heat.grid.shape) // np.asarray(grid_shape)
    multi = np.stack(np.unravel_index(heat.active, heat.grid.shape), -1) // ratio
    parent = np.ravel_multi_index(tuple(multi.T), grid_shape)
    src = np.zeros((heat.active.size, int(np.prod(grid_shape))))
    src[np.arange(parent.size), parent] = 1.0
    return src


def test_fv_semigroup_on_a_box_converges_to_the_cosine_series():
    # 1-D: the error of the finite-volume transfer falls like h² (ratio ~4).
    box = Box.unit(1)
    cells = ObservedCells(box, (0.7, 1.0), 0.05)
    taus = np.linspace(0.0, 1.0, 11)
    exact = heat_forward_matrix(box.grid(10), cells.all_edges(), taus, 0.1)
    errs = []
    for n in (40, 80, 160):
        heat = DomainHeat(box, n, 0.1)
        fv = heat.transfer(
            _nested_sources(heat, (10,)), heat.averages(cells.all_edges()), taus
        )
        errs.append(np.abs(fv - exact).max())
    assert errs[-1] < 2e-4
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0
    # 2-D: the same on 32² volumes for an 8² reconstruction grid.
    box2 = Box.unit(2)
    cells2 = ObservedCells(box2, O_2D, 0.05)
    exact2 = heat_forward_matrix(box2.grid(8), cells2.all_edges(), taus, 0.1)
    heat2 = DomainHeat(box2, 32, 0.1)
    fv2 = heat2.transfer(
        _nested_sources(heat2, (8, 8)), heat2.averages(cells2.all_edges()), taus
    )
    assert np.abs(fv2 - exact2).max() < 5e-3


@pytest.mark.parametrize("dom", [ROOMS, OBSTACLES], ids=["rooms", "obstacles"])
def test_fv_semigroup_conserves_mass_and_fixes_the_uniform_density(dom):
    heat = DomainHeat(dom, 32, 0.1)
    assert heat.volume.sum() == pytest.approx(dom.volume, rel=1e-12)
    rng = np.random.default_rng(0)
    rho = rng.random(heat.active.size)
    out = heat.propagate(rho, [0.0, 0.05, 1.0, 200.0])
    mass = (out * heat.volume).sum(1)
    np.testing.assert_allclose(mass, (rho * heat.volume).sum(), rtol=1e-12)
    np.testing.assert_allclose(out[0], rho, rtol=1e-9, atol=1e-12)
    flat = heat.propagate(np.ones(heat.active.size), [0.3, 5.0])
    np.testing.assert_allclose(flat, 1.0, rtol=1e-11)
    # Long times: the uniform density of the free space (the walls keep mass in).
    np.testing.assert_allclose(out[-1], out[-1].mean(), rtol=1e-8)
    assert (out[1:] > 0).all() and 0 < heat.spectral_gap < 0.1 * np.pi**2 * 2.1


def test_the_door_sets_the_decay_rate_of_the_dispersion():
    # A narrower door slows the mixing between the rooms (smaller spectral gap).
    gaps = [
        DomainHeat(rooms_domain(w, resolution=32), 32, 1.0).spectral_gap
        for w in (0.0625, 0.25, 0.5)
    ]
    assert gaps[0] < gaps[1] < gaps[2] < np.pi**2


def _relative_error(dom, seed=1):
    field = as_field("sin", dim=2)
    rec = simulate_counts(
        field,
        n_agents=100_000,
        observed=O_2D,
        cell_width=0.05,
        t1=0.0,
        t2=1.0,
        diffusivity=0.1,
        dt=1e-3,
        n_snapshots=50,
        init="stationary",
        rng=seed,
        domain=dom,
    )
    box = Box.unit(2)
    est = SpectralEstimator(
        CellGrid(box, 16), rec.cells, rec.taus, rec.diffusivity, domain=dom
    )
    res = est.fit(rec.fractions, n_agents=rec.n_agents)
    grid = CellGrid(box, 16) if dom is None else dom.grid(16)
    if dom is not None:
        assert (res.probabilities[~grid.free] == 0).all()
        assert np.isfinite(res.std).all() and res.std.shape == (256,)
    assert res.probabilities.sum() == pytest.approx(1.0)
    return estimation_error(res.probabilities, field, grid, relative=True)


def test_estimates_on_rooms_and_obstacles_are_as_good_as_on_the_box():
    # μ_F of the free space from counts in the corner O at N = 1e5 (i.i.d. from
    # μ_F at T1, agents reflecting at the walls while they disperse). Measured
    # with this seed: box 0.19, rooms 0.24, obstacles 0.35 (over seeds 0, 1:
    # 0.225, 0.255, 0.315; docs/estimation.md).
    box_err = _relative_error(None)
    assert box_err < 0.3
    for dom, factor in ((ROOMS, 1.6), (OBSTACLES, 2.2)):
        err = _relative_error(dom)
        assert err < 0.45 and err < factor * box_err, (dom, err, box_err)


def test_a_wrong_model_on_the_domain_does_worse():
    # The box's cosine series ignores the wall: on rooms its estimate is worse
    # than the finite-volume one from the same counts (the test has power).
    field = as_field("sin", dim=2)
    rec = simulate_counts(
        field,
        n_agents=100_000,
        observed=O_2D,
        cell_width=0.05,
        t1=0.0,
        t2=1.0,
        diffusivity=0.1,
        dt=1e-3,
        n_snapshots=50,
        init="stationary",
        rng=3,
        domain=ROOMS,
    )
    grid = ROOMS.grid(16)
    errs = {}
    for name, dom in (("fv", ROOMS), ("box", None)):
        est = SpectralEstimator(
            CellGrid(Box.unit(2), 16), rec.cells, rec.taus, 0.1, domain=dom
        )
        p = est.fit(rec.fractions, n_agents=rec.n_agents).probabilities
        p = np.where(grid.free, p, 0.0)
        errs[name] = estimation_error(p / p.sum(), field, grid, relative=True)
    assert errs["fv"] < 0.8 * errs["box"], errs


def test_observed_cells_must_lie_in_free_space():
    with pytest.raises(ValueError, match="free space"):  # across the wall of rooms
        FieldEstimationTask(
            field="sin",
            domain="rooms",
            observed=((0.4, 0.1), (0.6, 0.3)),
            cell_width=0.05,
        )
    cells = ObservedCells(Box.unit(2), ((0.4, 0.1), (0.6, 0.3)), 0.05)
    with pytest.raises(ValueError, match=r"cell .* is .* % free"):
        SpectralEstimator(
            CellGrid(Box.unit(2), 8), cells, [0.0, 0.1], 0.1, domain=ROOMS
        )
    with pytest.raises(ValueError, match="free space"):
        simulate_counts(
            as_field("sin", dim=2),
            100,
            observed=((0.4, 0.1), (0.6, 0.3)),
            cell_width=0.05,
            domain=ROOMS,
            rng=0,
        )


def test_task_and_env_on_a_domain():
    cfg = FieldEstimationConfig(
        field="sin",
        dim=2,
        domain="rooms",
        domain_options={"door_width": 0.25},
        n_agents=2000,
        t1=0.05,
        t2=0.15,
        dt=2e-3,
        n_snapshots=5,
        observed=O_2D,
        cell_width=0.1,
        grid=8,
    )
    env = gym.make("swarm_envs/FieldEstimation-v0", config=cfg)
    base = env.unwrapped
    assert not base.domain.is_box and (base.grid.volume_fraction < 1).any()
    assert base.target[~base.grid.free].sum() == 0
    policy = observer_policy(env)
    obs, _ = env.reset(seed=0)
    assert base.domain.contains(base.positions).all()
    done, reward = False, None
    while not done:
        obs, reward, done, _, info = env.step(policy(obs))
        assert base.domain.contains(base.positions).all()
    assert np.isfinite(reward) and 0 <= info["relative_l2_error"] < 1.5
    with pytest.raises(ValueError, match="boxes only"):
        observer_policy(env, method="adjoint")
    with pytest.raises(ValueError, match="domain_options given without a domain"):
        FieldEstimationTask(field="sin", dim=2, domain_options={"door_width": 0.1})


def test_box_domain_keeps_the_box_path():
    # domain=None and domain=<the field's Box> give the same trial bit for bit.
    runs = []
    for dom in (None, Box.unit(1)):
        task = FieldEstimationTask(
            field="sin", n_agents=500, t1=0.01, t2=0.05, n_snapshots=4, domain=dom
        )
        rng = np.random.default_rng(4)
        task.reset(rng)
        while not task.last_snapshot:
            task.advance(rng)
        runs.append((task.counts.copy(), task.positions.copy()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
