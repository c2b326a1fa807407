"""Error bars of the fast estimator and the readings of the paper's objective (issue 17)."""

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401  (registers the env ids)
from swarm_envs.core import Box, CellGrid, as_field
from swarm_envs.estimation import (
    SCALINGS,
    AdjointEstimator,
    ObservedCells,
    SpectralEstimator,
    observer_policy,
    scaling_weights,
    simulate_counts,
    snapshot_times,
)

UNIT = Box.unit(1)
GRID = CellGrid(UNIT, 50)


def test_the_90_percent_band_covers_the_truth_about_90_percent_of_the_time():
    # i.i.d. μ_F at T1 (no phase-1 bias), the target setting: sin, fine
    # cells, N = 10⁴. Measured coverage 0.94 over 8 seeds (0.88 with phase 1).
    f = as_field("sin", dim=1)
    p = f.cell_masses(GRID)
    n, seeds = 10000, 10
    rec = simulate_counts(f, n, n_trials=seeds, init="stationary", rng=17)
    est = SpectralEstimator(GRID, rec.cells, rec.taus, 0.1)
    inside = []
    for i in range(seeds):
        res = est.fit(rec.trial(i).fractions, n)
        assert res.std is not None and res.std.shape == (50,)
        assert np.all(res.std > 0)
        inside.append(np.abs(res.probabilities - p) <= 1.645 * res.std)
    coverage = float(np.mean(inside))
    assert 0.85 <= coverage <= 0.97, coverage


def test_white_noise_error_bars_are_too_narrow():
    # Without N the posterior treats the counts as white noise; consecutive
    # snapshots see the same agents, so that band under-covers (measured 0.80).
    f = as_field("sin", dim=1)
    rec = simulate_counts(f, 10000, n_trials=4, init="stationary", rng=5)
    est = SpectralEstimator(GRID, rec.cells, rec.taus, 0.1)
    for i in range(4):
        y = rec.trial(i).fractions
        white, agents = est.fit(y).std, est.fit(y, 10000).std
        assert np.median(agents / white) > 1.2


def test_policy_std_after_the_last_step():
    env = gym.make(
        "swarm_envs/FieldEstimation-v0",
        field="sin",
        n_agents=2000,
        t1=0.2,
        dt=1e-3,
        n_snapshots=20,
        init="stationary",
    )
    policy = observer_policy(env)
    obs, _ = env.reset(seed=0)
    action = policy(obs)
    assert policy.std is None  # nothing estimated yet
    done = False
    while not done:
        obs, _, done, _, _ = env.step(action)
        action = policy(obs)
    assert policy.std is not None and policy.std.shape == action.shape
    assert np.all(policy.std > 0) and np.all(np.isfinite(policy.std))
    # The adjoint gives no error bars.
    assert observer_policy(env, method="adjoint").std is None


@pytest.mark.parametrize("scaling", SCALINGS)
def test_every_reading_has_the_same_minimiser_in_both_estimators(scaling):
    f = as_field("quadratic", dim=1)
    rec = simulate_counts(f, 1000, cell_width=0.1, n_snapshots=10, init="stationary")
    # ("counts" with N = 1000 makes λ so small that projected gradient needs more
    # than its 5000 iterations; N only enters its weights, so use N = 30 there.)
    n = 30 if scaling == "counts" else 1000
    kw = dict(lam=0.1, scaling=scaling, n_agents=n)
    fast = SpectralEstimator(
        GRID, rec.cells, rec.taus, 0.1, constraint="nonnegative", prior="l2", **kw
    ).fit(rec.fractions, n)
    slow = AdjointEstimator(
        GRID, rec.cells, rec.taus, 0.1, time_step=0.01, solver="fista", **kw
    )
    res = slow.fit(rec.fractions, n)
    assert res.info["converged"]
    # Same objective (up to the adjoint's finite differences), same minimiser.
    diff = np.abs(res.probabilities - fast.probabilities).sum()
    assert diff < 0.03, diff
    assert res.objective == pytest.approx(fast.objective, rel=0.05)


def test_scaling_weights_and_their_checks():
    taus = snapshot_times(0.0, 1.0, 4)
    a, b = scaling_weights("integral", taus, 0.01, 0.02)
    assert a.sum() == pytest.approx(0.01) and b == 0.02
    a, b = scaling_weights("sum", taus, 0.01, 0.02)
    assert np.all(a == 1) and b == 1
    a, _ = scaling_weights("counts", taus, 0.01, 0.02, n_agents=100)
    assert a[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="n_agents"):
        scaling_weights("counts", taus, 0.01, 0.02)
    with pytest.raises(ValueError, match="scaling"):
        scaling_weights("squares", taus, 0.01, 0.02)
    cells = ObservedCells(UNIT, (0.7, 1.0), 0.1)
    with pytest.raises(ValueError, match="scaling"):
        AdjointEstimator(GRID, cells, taus, 0.1, scaling="squares")
    with pytest.raises(ValueError, match="solver"):
        AdjointEstimator(GRID, cells, taus, 0.1, solver="newton")
    with pytest.raises(ValueError, match="prior"):
        SpectralEstimator(GRID, cells, taus, 0.1, prior="tv")
    with pytest.raises(ValueError, match="simplex"):
        SpectralEstimator(GRID, cells, taus, 0.1, prior="h1", constraint="nonnegative")
    with pytest.raises(ValueError, match="std_inflation"):
        SpectralEstimator(GRID, cells, taus, 0.1, std_inflation=0.0)
    est = AdjointEstimator(GRID, cells, taus, 0.1, scaling="counts", n_agents=10)
    with pytest.raises(ValueError, match="n_agents"):
        est.fit(np.full((5, 3), 0.1), n_agents=11)
