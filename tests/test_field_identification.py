"""Estimation without T1: the identification estimator and its env (issue 17)."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import swarm_envs  # noqa: F401  (registers the env ids)
from swarm_envs.core import CellGrid, as_field
from swarm_envs.estimation import (
    IdentificationEstimator,
    ObservedCells,
    estimation_error,
    simulate_law_counts,
)

ENV_ID = "swarm_envs/FieldIdentification-v0"
QUICK = dict(n_agents=2000, t_end=0.5, dt=1e-3, n_snapshots=20, cell_width=0.1)


def mean_field_data(field, cells, times):
    """Noise-free fractions: the true μ_F in a finer finite-volume model."""
    ref = IdentificationEstimator(
        CellGrid(field.domain, 50), cells, times, min_cells=400
    )
    fine = CellGrid(field.domain, ref.n_fv)
    mu = field.cell_masses(fine) / fine.cell_volume
    ref.density = lambda theta: mu  # the model with the true coefficient
    return np.clip(ref.predict(np.zeros(ref.n_modes + 1)), 0.0, 1.0)


@pytest.mark.parametrize(
    ("name", "basis", "bound"),
    [
        ("quadratic", "cells", 0.03),
        ("sin", "cells", 0.12),
        ("quadratic", "cosine", 0.06),
        ("sin", "cosine", 0.2),
    ],
)
def test_recovers_a_known_field_in_the_mean_field(name, basis, bound):
    f = as_field(name, dim=1)
    grid = CellGrid(f.domain, 50)
    cells = ObservedCells(f.domain, (0.7, 1.0), 0.01)
    times = np.linspace(0.0, 1.0, 51)
    est = IdentificationEstimator(grid, cells, times, basis=basis)
    res = est.fit(mean_field_data(f, cells, times))
    err = estimation_error(res.probabilities, f, grid, relative=True)
    # Measured 0.009 and 0.080 on cells, 0.040 and 0.157 with 20 cosine modes (log μ_F
    # of the sin field is steep at the walls, which the modes resolve poorly); the
    # uniform guess scores 0.66 and 0.43.
    assert err < bound
    assert res.info["scale"] == pytest.approx(1.0, abs=0.1)  # c² = mean F
    assert res.probabilities.min() > 0 and res.probabilities.sum() == pytest.approx(1)


def test_estimates_from_simulated_counts():
    f = as_field("quadratic", dim=1)
    grid = CellGrid(f.domain, 50)
    rec = simulate_law_counts(f, 3000, t_end=0.6, dt=5e-4, n_snapshots=30, rng=1)
    res = IdentificationEstimator(grid, rec.cells, rec.times).fit(rec.fractions)
    # Measured 0.063 against 0.66 for the uniform guess.
    assert estimation_error(res.probabilities, f, grid, relative=True) < 0.2


def test_env_api_and_episode():
    env = gym.make(ENV_ID, field="quadratic", **QUICK)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4,) and obs[-1] == 0.0 and info["snapshot"] == 0
    base = env.unwrapped
    est = IdentificationEstimator(base.grid, base.cells, base.times)
    observations = [obs]
    done = False
    action = np.full(50, 0.02, dtype=np.float32)
    while not done:
        obs, reward, done, trunc, info = env.step(action)
        observations.append(obs)
        assert not trunc
    assert len(observations) == 22 and reward == pytest.approx(-info["l2_error"])
    y = np.array(observations[:-1])[:, :-1]
    np.testing.assert_allclose(y, base.count_record().fractions, atol=1e-7)
    p = est.fit(y).probabilities
    env.reset(seed=0)
    for _ in range(20):
        env.step(action)
    *_, info2 = env.step(p.astype(np.float32))
    assert info2["relative_l2_error"] < 0.5 * info["relative_l2_error"]
    with pytest.raises(RuntimeError):
        env.step(action)
    # Same seed, same counts; a copy continues the same episode.
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    copy = pickle.loads(pickle.dumps(base))
    np.testing.assert_array_equal(base.step(action)[0], copy.step(action)[0])


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"observed": (0.7, 1.3)}, "outside the domain"),
        ({"cell_width": 0.07}, "does not partition"),
        ({"n_agents": 0}, "n_agents"),
        ({"t_end": -1.0}, "t_end"),
        ({"init": "ring"}, "init"),
    ],
)
def test_bad_env_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **{**QUICK, **kw})


def test_bad_estimator_input():
    f = as_field("sin", dim=1)
    grid = CellGrid(f.domain, 50)
    cells = ObservedCells(f.domain, (0.7, 1.0), 0.1)
    est = IdentificationEstimator(grid, cells, np.linspace(0, 1, 5))
    with pytest.raises(ValueError, match="shape"):
        est.fit(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="times"):
        IdentificationEstimator(grid, cells, [0.5])
    with pytest.raises(ValueError, match="basis"):
        IdentificationEstimator(grid, cells, np.linspace(0, 1, 5), basis="splines")
    with pytest.raises(ValueError, match="1-D"):
        g2 = CellGrid(as_field("sin", dim=2).domain, 8)
        IdentificationEstimator(g2, cells, np.linspace(0, 1, 5))
    with pytest.raises(ValueError, match="align"):
        odd = ObservedCells(f.domain, (1 / np.pi, 1.0), (1 - 1 / np.pi) / 3)
        IdentificationEstimator(grid, odd, np.linspace(0, 1, 5))
    env = gym.make(ENV_ID, **QUICK)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(50, np.nan))
