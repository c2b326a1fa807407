"""Distances to μ_F and sampling floors."""

import numpy as np
import pytest
from scipy import stats

from swarm_envs.core import Box, CoverageMetric, as_field, cell_distance, tv_floor
from swarm_envs.core.metrics import METRICS


def test_tv_floor_is_exact_against_monte_carlo():
    p = np.array([0.5, 0.3, 0.15, 0.05])
    rng = np.random.default_rng(0)
    for n in (7, 100, 3000):
        mc = 0.5 * np.abs(rng.multinomial(n, p, size=200_000) / n - p).sum(-1)
        assert abs(tv_floor(p, n) - mc.mean()) < 4 * mc.std() / np.sqrt(mc.size)


def test_case1_floors_match_design_figures():
    f = as_field("case1")
    floors = [CoverageMetric(f, g, "tv").floor(3000) for g in (8, 16, 32)]
    np.testing.assert_allclose(floors, [0.050, 0.097, 0.195], atol=0.002)


@pytest.mark.parametrize("metric", METRICS)
def test_floor_is_what_iid_samples_of_mu_f_score(metric):
    f = as_field("gaussian_mixture")
    m = CoverageMetric(f, 8, metric)
    # i.i.d. samples of μ_F by rejection from the uniform distribution.
    rng = np.random.default_rng(3)
    n, swarms = 400, 60
    out = np.empty((swarms, n, 2))
    filled = np.zeros(swarms, dtype=int)
    while filled.min() < n:
        x = rng.random((swarms, 4 * n, 2))
        keep = rng.random((swarms, 4 * n)) < f.value(x) / f.max
        for s in range(swarms):  # loop over swarms while filling a test sample
            take = x[s][keep[s]][: n - filled[s]]
            out[s, filled[s] : filled[s] + len(take)] = take
            filled[s] += len(take)
    d = m(out)
    assert d.shape == (swarms,)
    floor = m.floor(n)
    assert abs(d.mean() - floor) < 4 * d.std() / np.sqrt(swarms) + 0.02 * floor
    # Uniform agents are far from μ_F for a peaked field.
    assert m(rng.random((n * 10, 2))) > 1.5 * m.floor(n * 10)


def test_cell_distances_known_values():
    p = np.array([0.25, 0.25, 0.5])
    q = np.array([0.5, 0.0, 0.5])
    assert cell_distance(q, p, "tv") == pytest.approx(0.25)
    assert cell_distance(q, p, "chi2") == pytest.approx(0.0625 / 0.25 * 2)
    assert cell_distance(q, p, "l2", cell_volume=0.5) == pytest.approx(
        np.sqrt(0.125 / 0.5)
    )
    assert cell_distance(q, p, "hellinger") == pytest.approx(
        np.sqrt(0.5 * ((np.sqrt(0.5) - 0.5) ** 2 + 0.25))
    )
    for metric in ("tv", "l2", "hellinger", "chi2", "kl"):
        assert cell_distance(p, p, metric) == pytest.approx(0.0, abs=1e-12)
    # KL(μ_F ‖ q) is finite thanks to the floor and grows as the floor shrinks.
    assert (
        0
        < cell_distance(q, p, "kl", kl_floor=1e-2)
        < cell_distance(q, p, "kl", kl_floor=1e-6)
    )
    with pytest.raises(ValueError, match="unknown cell metric"):
        cell_distance(q, p, "nope")


def test_w1_1d_is_exact():
    # Uniform μ_F and all agents at c: W1 = ∫|x - c| dx = (c² + (1 - c)²) / 2.
    m = CoverageMetric(as_field("constant", Box.unit(1)), 10, "wasserstein")
    for c in (0.0, 0.3, 0.75):
        assert m(np.full((5, 1), c)) == pytest.approx(
            (c**2 + (1 - c) ** 2) / 2, abs=1e-9
        )
    # Against scipy on a non-uniform field with a huge reference sample of μ_F.
    f = as_field("sin", Box.unit(1))
    m = CoverageMetric(f, 10, "wasserstein")
    rng = np.random.default_rng(0)
    x = rng.random((300, 1)) ** 0.7
    ref = m._quantile.quantile(rng.random(2_000_000))
    assert m(x) == pytest.approx(stats.wasserstein_distance(x[:, 0], ref), abs=2e-3)


def test_wasserstein_2d_uses_transport_distance():
    f = as_field("constant", Box.unit(2))
    m = CoverageMetric(f, 4, "wasserstein")
    # All agents in one corner cell: mean distance from the uniform cell masses.
    x = np.full((10, 2), 0.1)
    c = m.grid.centers()
    expected = np.sqrt(((c - c[0]) ** 2).sum(-1)).mean()
    assert m(x) == pytest.approx(expected, rel=1e-9)
    assert 0 < m.floor(100) < m(np.random.default_rng(0).random((100, 2)) * 0.5)


def test_batched_metric_and_errors():
    m = CoverageMetric(as_field("case1"), 8, "tv")
    x = np.random.default_rng(0).random((3, 4, 500, 2))
    assert m(x).shape == (3, 4)
    with pytest.raises(ValueError, match="unknown metric"):
        CoverageMetric(as_field("case1"), 8, "nope")
    with pytest.raises(ValueError, match="n_agents"):
        m.floor(0)
    assert m.floor(1000) > m.floor(4000)
