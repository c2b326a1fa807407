"""Mean field and metrics on the free cells of domains with obstacles."""

import numpy as np
import pytest

from swarm_envs.core import (
    Box,
    CoverageMetric,
    MeanField,
    PolygonDomain,
    as_field,
    maze_domain,
    obstacles_domain,
    rooms_domain,
)
from swarm_envs.core.metrics import free_cell_masses

BOX = Box.unit(2)
FIELD = as_field("case1", BOX)
POLY = PolygonDomain(
    [(0, 0), (1, 0), (1, 1), (0, 1)],
    [[(0.2, 0.2), (0.45, 0.25), (0.3, 0.5)], [(0.7, 0.5), (0.85, 0.65), (0.7, 0.8)]],
    resolution=128,
)


def diffusion_law(c):
    return lambda f, g: (c / np.sqrt(f), None, None)


def advection_law(c1, c2):
    # The corrected law: D² = c1/F + c2, a = c2 ∇F / F.
    return lambda f, g: (np.sqrt(c1 / f + c2), c2 * g / f[:, None], None)


GRIDS = {
    "rooms-aligned": (rooms_domain(0.2, resolution=32), 32),
    "rooms-cut": (rooms_domain(0.2, resolution=64), 24),  # cells cut by walls
    "obstacles": (obstacles_domain(8, 0.1, seed=0, resolution=48), 20),
    "maze": (maze_domain(4, seed=1, cell_pixels=6), 24),
    "polygon": (POLY, 24),
}


@pytest.mark.parametrize("name", sorted(GRIDS))
@pytest.mark.parametrize(
    "law", [diffusion_law(0.1), advection_law(0.01, 0.02)], ids=["diff", "adv"]
)
def test_mu_f_is_invariant_at_round_off(name, law):
    dom, cells = GRIDS[name]
    grid = dom.grid(cells)
    mf = MeanField.from_controls(FIELD, grid, law)
    m = FIELD.value(grid.centers()) * grid.volume_fraction
    m /= m.sum()
    assert mf.residual(m) < 1e-13
    st = mf.stationary()
    np.testing.assert_allclose(st, m, atol=1e-12)
    assert st[~grid.free].sum() == 0
    # Mass is conserved and never enters a blocked cell.
    m0 = mf.initial(grid.free / grid.free.sum())
    out = mf.evolve(m0, [0.0, 0.5], method="implicit", dt=0.05)
    assert out[-1].sum() == pytest.approx(1.0, abs=1e-12)
    assert not out[-1][~grid.free].any()


def test_wrong_law_is_not_invariant():
    # The paper's printed advection law D = c1/√F + c2 is not invariant here either.
    dom, cells = GRIDS["rooms-cut"]
    grid = dom.grid(cells)
    c1, c2 = 0.1, 0.1
    bad = MeanField.from_controls(
        FIELD, grid, lambda f, g: (c1 / np.sqrt(f) + c2, c2 * g / f[:, None], None)
    )
    m = FIELD.value(grid.centers()) * grid.volume_fraction
    assert bad.residual(m / m.sum()) > 1e-3


def test_initial_mass_in_a_blocked_cell_is_rejected():
    dom, cells = GRIDS["rooms-aligned"]
    grid = dom.grid(cells)
    mf = MeanField.from_controls(FIELD, grid, diffusion_law(0.1))
    m = np.zeros(grid.n_cells)
    m[np.flatnonzero(~grid.free)[0]] = 1.0
    with pytest.raises(ValueError, match="no free volume"):
        mf.initial(m)


def test_gap_shrinks_with_the_door():
    gaps = []
    for door in (0.0625, 0.125, 0.25, 0.5):
        dom = rooms_domain(door, resolution=32)
        mf = MeanField.from_controls(FIELD, dom.grid(32), diffusion_law(1.0))
        gaps.append(mf.spectral_gap())
    assert np.all(np.diff(gaps) > 0)
    box_gap = MeanField.from_controls(
        FIELD, BOX.grid(32), diffusion_law(1.0)
    ).spectral_gap()
    assert gaps[-1] < box_gap


@pytest.mark.slow
def test_particle_decay_rate_matches_spectral_gap_on_rooms():
    # Free diffusion (D = 1) on two rooms: the projection of the swarm on the
    # slowest eigenvector of the finite-volume generator decays like exp(−gap t).
    dom = rooms_domain(0.25, resolution=32)
    grid = dom.grid(32)
    mf = MeanField.from_controls(
        FIELD, grid, lambda f, g: (np.ones_like(f), None, None)
    )
    gap = mf.spectral_gap()
    free = grid.free_cells
    q = mf.generator[free][:, free].toarray()  # symmetric: equal cells, constant D
    vals, vecs = np.linalg.eigh(0.5 * (q + q.T))
    assert -vals[-2] == pytest.approx(gap, rel=1e-8)
    phi = np.zeros(grid.n_cells)
    phi[free] = vecs[:, -2]
    rng = np.random.default_rng(7)
    n = 40_000
    x = dom.sample_uniform(rng, 4 * n)
    x = x[x[:, 0] < 0.45][:n]  # all in the left room
    dt, steps_per, snaps = 4e-5, 25, 24  # RMS step 0.009 = 0.3 cells
    ts, obs = [], []
    for s in range(snaps + 1):
        ts.append(s * steps_per * dt)
        obs.append(phi[grid.cell_index(x)].mean())
        for _ in range(steps_per):
            end = x + np.sqrt(2 * dt) * rng.standard_normal(x.shape)
            x = dom.reflect_segment(x, end, out=end)
    ts, obs = np.array(ts), np.array(obs)
    sign = np.sign(obs[0])
    slope = np.polyfit(ts[2:], np.log(sign * obs[2:]), 1)[0]
    assert -slope == pytest.approx(gap, rel=0.05), (-slope, gap)


def test_free_cell_masses_and_metric():
    dom = obstacles_domain(8, 0.1, seed=0, resolution=48)
    grid = dom.grid(8)
    m = free_cell_masses(FIELD, grid)
    assert m.sum() == pytest.approx(1.0)
    assert np.all(m[~grid.free] == 0) and np.all(m[grid.free] > 0)
    metric = CoverageMetric(FIELD, grid, "tv")
    # i.i.d. samples of μ_F on the free space sit at the floor.
    rng = np.random.default_rng(0)
    n = 3000
    fmax = dom.check_field(FIELD)[2]
    samples = []
    while sum(len(s) for s in samples) < 20 * n:
        x = dom.sample_uniform(rng, 50_000)
        samples.append(x[rng.random(len(x)) * fmax < FIELD.value(x)])
    x = np.concatenate(samples)[: 20 * n].reshape(20, n, 2)
    d = metric(x)
    floor = metric.floor(n)
    assert d.mean() == pytest.approx(floor, rel=0.1)
    # The box metric on the same samples sees blocked cells as missing mass.
    assert CoverageMetric(FIELD, BOX.grid(8), "tv")(x).mean() > 3 * floor
    for name in ("l2", "hellinger", "kl", "chi2", "wasserstein"):
        mm = CoverageMetric(FIELD, grid, name)
        assert np.isfinite(mm(x[:2])).all() and np.isfinite(mm.floor(n, n_draws=4))


@pytest.mark.slow
def test_diffusion_law_particles_reach_the_floor_on_free_space():
    # D = c/√F with exact reflection, from a Gaussian at the door: after a long
    # run the histogram on the free cells is within 1.5× the sampling floor of μ_F.
    from swarm_envs.core import gaussian_mixture_field

    field = gaussian_mixture_field(
        BOX, means=[[0.25, 0.3], [0.75, 0.7]], stds=0.2, floor=0.3
    )
    dom = rooms_domain(0.25, resolution=32)
    metric = CoverageMetric(field, dom.grid(8), "tv")
    c = np.sqrt(dom.check_field(field)[0])  # d_max = 1 on the free space
    rng = np.random.default_rng(1)
    n, dt = 3000, 5e-4
    x = dom.sample_gaussian(rng, n, std=0.05)
    dists = []
    for s in range(8000):
        d = c / np.sqrt(field.value(x))
        end = x + np.sqrt(2 * dt) * d[:, None] * rng.standard_normal(x.shape)
        x = dom.reflect_segment(x, end, out=end)
        if s >= 6000 and s % 200 == 0:
            dists.append(float(metric(x)))
    floor = metric.floor(n)
    assert np.mean(dists) < 1.5 * floor, (np.mean(dists), floor)
