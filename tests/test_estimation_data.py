"""Observer data: observed cells, count records, the two-phase simulation (issue 4)."""

import numpy as np
import pytest

from swarm_envs.core import Box, CellGrid, as_field
from swarm_envs.estimation import (
    CountRecord,
    ObservedCells,
    converge,
    estimation_error,
    expected_fractions,
    phase1_gain,
    sample_density,
    simulate_counts,
    snapshot_times,
)

UNIT = Box.unit(1)


# ------------------------------------------------------------ observed cells
def test_paper_partitions_of_O():
    fine = ObservedCells(UNIT, (0.7, 1.0), 0.01)
    coarse = ObservedCells(UNIT, (0.7, 1.0), 1 / 10)
    assert fine.n_cells == 30 and coarse.n_cells == 3
    np.testing.assert_allclose(coarse.edges(0), [0.7, 0.8, 0.9, 1.0])
    assert fine.cell_volume == pytest.approx(0.01)


def test_counts_match_brute_force_and_skip_agents_outside_O():
    rng = np.random.default_rng(0)
    box = Box.unit(2)
    cells = ObservedCells(box, Box([0.5, 0.7], [1.0, 1.0]), (0.25, 0.1))
    assert cells.shape == (2, 3)
    x = rng.random((3, 400, 2))
    c = cells.counts(x)
    assert c.shape == (3, 6)
    e0, e1 = cells.edges(0), cells.edges(1)
    for b in range(3):
        want = [
            np.sum(
                (x[b, :, 0] >= e0[i])
                & (x[b, :, 0] < e0[i + 1])
                & (x[b, :, 1] >= e1[j])
                & (x[b, :, 1] < e1[j + 1])
            )
            for i in range(2)
            for j in range(3)
        ]
        np.testing.assert_array_equal(c[b], want)
    inside = np.all((x >= [0.5, 0.7]), axis=-1).sum(-1)
    np.testing.assert_array_equal(c.sum(-1), inside)


def test_bad_observed_regions_and_widths():
    with pytest.raises(ValueError, match="outside the domain"):
        ObservedCells(UNIT, (0.7, 1.2), 0.1)
    with pytest.raises(ValueError, match="outside the domain"):
        ObservedCells(Box.unit(2), Box([-0.1, 0.5], [0.5, 1.0]), 0.1)
    with pytest.raises(ValueError, match="does not partition"):
        ObservedCells(UNIT, (0.7, 1.0), 0.07)
    with pytest.raises(ValueError, match="does not partition"):
        ObservedCells(UNIT, (0.7, 1.0), 0.5)
    with pytest.raises(ValueError, match="cell_width must be > 0"):
        ObservedCells(UNIT, (0.7, 1.0), -0.1)
    with pytest.raises(ValueError, match="2-D"):
        ObservedCells(Box.unit(2), (0.7, 1.0), 0.1)
    with pytest.raises(ValueError, match="high > low"):
        ObservedCells(UNIT, (0.9, 0.7), 0.1)
    with pytest.raises(ValueError, match="pair"):
        ObservedCells(UNIT, 0.7, 0.1)


# ------------------------------------------------------------- count records
def _record(counts, times=(0.5, 0.6), n=10):
    return CountRecord(ObservedCells(UNIT, (0.7, 1.0), 0.1), times, counts, n, 0.5, 0.1)


def test_count_record_checks_its_data():
    rec = _record(np.array([[1, 2, 3], [0, 0, 4]]))
    np.testing.assert_allclose(rec.fractions[0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(rec.densities[0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(rec.taus, [0.0, 0.1])
    with pytest.raises(ValueError, match="non-empty"):
        _record(np.zeros((0, 3), dtype=int), times=())
    with pytest.raises(ValueError, match="shape"):
        _record(np.zeros((2, 4), dtype=int))
    with pytest.raises(ValueError, match="at most n_agents"):
        _record(np.array([[5, 5, 5], [0, 0, 0]]))
    with pytest.raises(ValueError, match="integers"):
        _record(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="before t1"):
        _record(np.zeros((2, 3), dtype=int), times=(0.4, 0.6))
    with pytest.raises(ValueError, match="ascending"):
        _record(np.zeros((2, 3), dtype=int), times=(0.6, 0.5))


def test_coarsen_sums_fine_cells():
    rng = np.random.default_rng(1)
    fine = CountRecord(
        ObservedCells(UNIT, (0.7, 1.0), 0.01),
        [0.5, 0.7],
        rng.integers(0, 5, (4, 2, 30)),
        1000,
        0.5,
        0.1,
    )
    coarse = fine.coarsen(0.1)
    assert coarse.cells.n_cells == 3
    np.testing.assert_array_equal(
        coarse.counts, fine.counts.reshape(4, 2, 3, 10).sum(-1)
    )
    with pytest.raises(ValueError, match="unions"):
        fine.coarsen(0.3 / 7)
    assert fine.trial(2).counts.shape == (2, 30)


# ------------------------------------------------------------- the two phases
def test_simulation_is_seeded_and_shaped():
    f = as_field("sin", dim=1)
    kw = dict(n_agents=300, t1=0.05, dt=1e-3, n_snapshots=5, cell_width=0.1)
    a = simulate_counts(f, rng=3, **kw)
    b = simulate_counts(f, rng=3, **kw)
    c = simulate_counts(f, rng=4, **kw)
    assert a.counts.shape == (6, 3)
    np.testing.assert_array_equal(a.counts, b.counts)
    assert not np.array_equal(a.counts, c.counts)
    np.testing.assert_allclose(a.times, snapshot_times(0.05, 1.5, 5))
    batch, x1 = simulate_counts(f, n_trials=3, rng=0, return_swarm=True, **kw)
    assert batch.counts.shape == (3, 6, 3) and x1.shape == (3, 300, 1)
    # The first snapshot is the swarm at T1.
    np.testing.assert_array_equal(batch.counts[:, 0], batch.cells.counts(x1))


def test_dispersion_phase_is_the_exact_heat_semigroup():
    # From i.i.d. samples of μ_F, the mean counts are the exact noise-free data.
    f = as_field("quadratic", dim=1)
    n, b = 20000, 4
    rec = simulate_counts(
        f,
        n_agents=n,
        n_trials=b,
        init="stationary",
        cell_width=0.1,
        n_snapshots=4,
        rng=5,
    )
    fine = CellGrid(UNIT, 2000)
    want = expected_fractions(f.cell_masses(fine), fine, rec.cells, rec.taus, 0.1)
    got = rec.fractions.mean(0)
    sd = np.sqrt(want * (1 - want) / (n * b))
    assert np.all(np.abs(got - want) < 4.5 * sd)


def test_phase_one_converges_to_mu_F():
    f = as_field("sin", dim=1)
    grid = CellGrid(UNIT, 10)
    rng = np.random.default_rng(2)
    early = converge(f, 20000, 0.005, 5e-4, rng)
    late = converge(f, 20000, 0.5, 5e-4, rng)
    err_early = estimation_error(
        grid.fractions(early.positions)[0], f, grid, relative=True
    )
    err_late = estimation_error(
        grid.fractions(late.positions)[0], f, grid, relative=True
    )
    # Measured 0.049–0.063 over seeds: the Euler–Maruyama wall bias at dt = 5e-4
    # (≈ 0.05) and the sampling floor of 20000 agents on 10 cells (≈ 0.02).
    assert err_late < 0.08
    assert err_early > 3 * err_late
    assert phase1_gain(f) == pytest.approx(1.0, abs=1e-6)


def test_sample_density_matches_mu_F():
    f = as_field("quadratic", dim=2)
    grid = CellGrid(f.domain, 4)
    x = sample_density(f, np.random.default_rng(0), (50000,))
    assert x.shape == (50000, 2) and f.domain.contains(x).all()
    q = grid.fractions(x[None])[0]
    p = f.cell_masses(grid)
    assert np.all(np.abs(q - p) < 4.5 * np.sqrt(p * (1 - p) / 50000))


def test_estimation_error_and_its_checks():
    f = as_field("sin", dim=1)
    grid = CellGrid(UNIT, 50)
    p = f.cell_masses(grid)
    assert estimation_error(p, f, grid) == 0.0
    uni = np.full(50, 0.02)
    want = np.sqrt(((uni - p) ** 2).sum() / 0.02)
    assert estimation_error(uni, f, grid) == pytest.approx(want)
    assert estimation_error(uni, p, grid, relative=True) == pytest.approx(
        want / np.sqrt((p**2).sum() / 0.02)
    )
    with pytest.raises(ValueError, match="one probability per reconstruction cell"):
        estimation_error(np.ones(49) / 49, f, grid)
    with pytest.raises(ValueError, match="NaN"):
        estimation_error(np.full(50, np.nan), f, grid)


def test_bad_simulation_parameters():
    f = as_field("sin", dim=1)
    with pytest.raises(ValueError, match="t2"):
        simulate_counts(f, t1=1.0, t2=0.5)
    with pytest.raises(ValueError, match="init"):
        simulate_counts(f, init="ring")
    with pytest.raises(ValueError, match="n_agents"):
        simulate_counts(f, n_agents=0)
    with pytest.raises(ValueError, match="n_snapshots"):
        simulate_counts(f, n_snapshots=0)
    with pytest.raises(ValueError, match="ScalarField"):
        simulate_counts("sin")
