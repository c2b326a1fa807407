"""The particle step: long-run invariance, agreement with the mean field, switching, bad input."""

import numpy as np
import pytest

from swarm_envs.core import Box, CoverageMetric, Swarm, as_field, tv_floor
from swarm_envs.policies import AdvectionDiffusionLaw, DiffusionLaw, ReactionLaw


def simulate(law, field, n, dt, times, seed=0, k=0.0, start=None, std=0.1, table=False):
    """Run a law on one swarm; return positions and active flags at each time.

    With ``table`` the agents sense F and ∇F through the field's 1024-per-axis
    lookup table (error ≤ |∇F| h / 2), which is much cheaper for costly fields.
    """
    rng = np.random.default_rng(seed)
    sense = field.table(1024) if table else field
    box = field.domain
    swarm = Swarm(box, box.sample_gaussian(rng, (1, n), mean=start, std=std))
    out = []
    t = 0.0
    for target in times:
        while t < target - 1e-12:
            x = swarm.positions[0]
            d, a, h = law.evaluate(sense.value(x), sense.gradient(x))
            swarm.step(
                rng,
                dt,
                d[None],
                None if a is None else a[None],
                None if h is None else h[None],
                k=k,
            )
            t += dt
        out.append((swarm.positions[0].copy(), swarm.active[0].copy()))
    return out


def coarsen(masses, fine_shape, factor):
    """Sum blocks of `factor` fine cells per axis."""
    arr = masses.reshape(fine_shape)
    shp = []
    for s in fine_shape:
        shp += [s // factor, factor]
    return arr.reshape(shp).sum(axis=tuple(range(1, 2 * len(fine_shape), 2))).ravel()


@pytest.mark.parametrize(
    "field, law",
    [
        (as_field("case1"), "diffusion"),
        (as_field("case2", seed=3), "advection"),
        (as_field("gaussian_mixture", Box([0.0, 0.0], [1.5, 1.0])), "diffusion"),
    ],
)
def test_long_particle_run_ends_at_the_sampling_floor(field, law):
    if law == "diffusion":
        pol = DiffusionLaw.from_bounds(field, d_max=1.0)
    else:
        pol = AdvectionDiffusionLaw.from_bounds(field, d_max=1.0, v_max=4.0)
    gap = pol.mean_field(field, 48).spectral_gap()
    metric = CoverageMetric(field, 8, "tv")
    n = 3000
    dt = 0.0025 * float(np.min(field.domain.lengths)) ** 2  # RMS step ≤ 0.07 of a side
    ((x, _),) = simulate(pol, field, n, dt, [6 / gap], table=True)
    start = metric(field.domain.sample_gaussian(np.random.default_rng(9), n))
    assert start > 3 * metric.floor(n)  # it had somewhere to go
    assert metric(x) < 1.5 * metric.floor(n)


@pytest.mark.parametrize("dim", [1, 2])
def test_particles_agree_with_the_mean_field_over_time(dim):
    if dim == 2:
        field = as_field("gaussian_mixture", Box.unit(2), stds=0.2, floor=0.2)
    else:
        field = as_field("sin", Box.unit(1))
    law = DiffusionLaw.from_bounds(field, d_max=1.0)
    fine = 60 if dim == 2 else 200
    coarse = 10 if dim == 2 else 20
    mf = law.mean_field(field, fine)
    n = 20_000
    dt = 1e-4
    times = [0.02, 0.06, 0.15]
    start = np.array([0.3, 0.6][:dim])
    rng = np.random.default_rng(1)
    # Mean field from the exact initial law: many samples of the same Gaussian.
    x0 = field.domain.sample_gaussian(rng, 2_000_000, mean=start, std=0.1)
    y = mf.evolve(mf.initial(mf.grid.counts(x0[None])[0]), times)
    snaps = simulate(law, field, n, dt, times, start=start, table=True)
    cgrid = field.domain.grid(coarse)
    for (x, _), m in zip(snaps, y):
        p = coarsen(m, mf.grid.shape, fine // coarse)
        q = cgrid.fractions(x)
        tv = 0.5 * np.abs(q - p).sum()
        assert tv < 1.5 * tv_floor(p, n), (tv, tv_floor(p, n))


def test_particles_agree_with_the_mean_field_with_switching():
    field = as_field("quadratic", Box.unit(1))
    k = 2.0
    law = ReactionLaw(c1=0.4, c2=1.0, dim=1)
    mf = law.mean_field(field, 200, k=k)
    n = 20_000
    dt = 2e-4
    times = [0.05, 0.2, 0.6]
    rng = np.random.default_rng(2)
    x0 = field.domain.sample_gaussian(rng, 2_000_000, std=0.1)
    y = mf.evolve(mf.initial(mf.grid.counts(x0[None])[0]), times)
    snaps = simulate(law, field, n, dt, times, k=k)
    cgrid = field.domain.grid(20)
    for (x, active), m in zip(snaps, y):
        p_total = coarsen(mf.total(m), (200,), 10)
        p_active = coarsen(m[:200], (200,), 10)
        q_total = cgrid.fractions(x[None])[0]
        assert 0.5 * np.abs(q_total - p_total).sum() < 1.5 * tv_floor(p_total, n)
        # Active agents: counts per cell over all N (a sub-probability vector).
        q_active = cgrid.counts(x[active][None])[0] / n
        p_act = np.append(p_active, 1 - p_active.sum())
        q_act = np.append(q_active, 1 - q_active.sum())
        assert 0.5 * np.abs(q_act - p_act).sum() < 1.5 * tv_floor(p_act, n)
    assert 0.2 < 1 - snaps[-1][1].mean() < 0.8  # a real mix of passive agents


def test_passive_agents_do_not_move_and_switch_at_rate_k():
    box = Box.unit(2)
    rng = np.random.default_rng(0)
    x0 = box.sample_uniform(rng, (2, 20_000))
    swarm = Swarm(box, x0, active=np.zeros((2, 20_000), bool))
    dt, k = 0.1, 0.5
    swarm.step(rng, dt, 1.0, k=k)
    np.testing.assert_array_equal(swarm.positions, x0)  # nobody moved: all were passive
    frac_on = swarm.active.mean()
    p = 1 - np.exp(-k * dt)
    assert abs(frac_on - p) < 4 * np.sqrt(p * (1 - p) / 40_000)
    # Active -> passive with H: probability 1 - exp(-H dt).
    swarm = Swarm(box, x0)
    swarm.step(rng, dt, 0.0, switching=3.0)
    p = 1 - np.exp(-3.0 * dt)
    assert abs((~swarm.active).mean() - p) < 4 * np.sqrt(p * (1 - p) / 40_000)
    np.testing.assert_array_equal(swarm.positions, x0)  # D = 0, no drift


def test_drift_moves_active_agents_only():
    box = Box.unit(1)
    x0 = np.full((1, 4, 1), 0.5)
    swarm = Swarm(box, x0, active=np.array([[True, False, True, False]]))
    swarm.step(np.random.default_rng(0), 0.1, 0.0, drift=np.full((1, 4, 1), 1.0))
    np.testing.assert_allclose(swarm.positions[0, :, 0], [0.6, 0.5, 0.6, 0.5])
    # A drift that overshoots both walls is folded back exactly: 0.5 + 2.3 = 2.8 -> 0.8.
    swarm.step(np.random.default_rng(0), 1.0, 0.0, drift=np.full((1, 4, 1), 2.2))
    np.testing.assert_allclose(swarm.positions[0, [0, 2], 0], [0.8, 0.8], atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"dt": 0.0}, "dt must be positive"),
        ({"dt": np.nan}, "dt must be positive"),
        ({"diffusion": np.full((1, 5), np.nan)}, "diffusion contains NaN"),
        ({"diffusion": -1.0}, "diffusion must be ≥ 0"),
        ({"diffusion": np.ones((1, 4))}, "diffusion has shape"),
        ({"drift": np.ones((1, 5, 3))}, "drift has shape"),
        ({"drift": np.full((1, 5, 2), np.inf)}, "drift contains NaN or inf"),
        ({"switching": -np.ones((1, 5))}, "switching must be ≥ 0"),
        ({"k": -1.0}, "k must be"),
    ],
)
def test_bad_step_input(kwargs, msg):
    box = Box.unit(2)
    swarm = Swarm(box, np.full((5, 2), 0.5))
    args = {"dt": 0.1, "diffusion": 0.1} | kwargs
    with pytest.raises(ValueError, match=msg):
        swarm.step(np.random.default_rng(0), **args)


def test_bad_swarm_construction():
    box = Box.unit(2)
    with pytest.raises(ValueError, match="shape"):
        Swarm(box, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="lie in"):
        Swarm(box, np.full((5, 2), 2.0))
    with pytest.raises(ValueError, match="NaN"):
        Swarm(box, np.full((5, 2), np.nan))
    with pytest.raises(ValueError, match="dtype"):
        Swarm(box, np.zeros((5, 2)), dtype=np.int32)
