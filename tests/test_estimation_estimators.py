"""The fast (spectral) and paper-faithful (adjoint) estimators of μ_F (issue 4)."""

import numpy as np
import pytest
import scipy.optimize as so

from swarm_envs.core import Box, CellGrid, as_field
from swarm_envs.estimation import (
    AdjointEstimator,
    ObservedCells,
    SpectralEstimator,
    estimation_error,
    expected_fractions,
    project_simplex,
    simulate_counts,
    snapshot_times,
)

UNIT = Box.unit(1)
GRID = CellGrid(UNIT, 50)
FINE = CellGrid(UNIT, 1000)


def exact_data(field, cells, taus, fine=FINE):
    """Noise-free mean-field fractions: μ_F propagated by the exact semigroup."""
    return expected_fractions(field.cell_masses(fine), fine, cells, taus, 0.1)


def uniform_error(field, grid):
    return estimation_error(np.full(grid.n_cells, 1 / grid.n_cells), field, grid, True)


# ------------------------------------------------------------ noise-free data
@pytest.mark.parametrize("name", ["sin", "quadratic"])
@pytest.mark.parametrize("width", [0.1, 0.01])
@pytest.mark.parametrize(
    ("prior", "rule"),
    [("h2", "evidence"), ("h1", "evidence"), ("l2", "lcurve"), ("h2", "gcv")],
)
def test_spectral_recovers_mu_F_from_exact_data(name, width, prior, rule):
    f = as_field(name, dim=1)
    cells = ObservedCells(UNIT, (0.7, 1.0), width)
    taus = snapshot_times(0.5, 1.5, 50) - 0.5
    est = SpectralEstimator(GRID, cells, taus, 0.1, prior=prior, lam=rule)
    res = est.fit(exact_data(f, cells, taus))
    err = estimation_error(res.probabilities, f, GRID, relative=True)
    # Measured ≤ 0.054 (sin) and ≤ 0.014 (quadratic) for all four; uniform: 0.43, 0.66.
    assert err < 0.07
    assert err < 0.15 * uniform_error(f, GRID)
    assert res.probabilities.min() >= 0
    assert res.probabilities.sum() == pytest.approx(1.0, abs=1e-12)


def test_both_estimators_agree_on_exact_data():
    f = as_field("quadratic", dim=1)
    cells = ObservedCells(UNIT, (0.7, 1.0), 0.01)
    taus = snapshot_times(0.5, 1.5, 10) - 0.5
    y = exact_data(f, cells, taus)
    lam = 1e-2
    kw = dict(lam=lam, time_step=0.01, scaling="integral")
    fast = SpectralEstimator(GRID, cells, taus, 0.1, lam=lam, prior="l2").fit(y)
    slow = AdjointEstimator(GRID, cells, taus, 0.1, projection="simplex", **kw).fit(y)
    paper = AdjointEstimator(GRID, cells, taus, 0.1, **kw).fit(y)
    assert slow.info["converged"] and paper.info["converged"]
    for res in (fast, slow, paper):  # measured 0.045, 0.048, 0.033
        assert estimation_error(res.probabilities, f, GRID, relative=True) < 0.06
    # Same objective and constraints: the minimisers differ only by the
    # finite-difference error of the adjoint's forward map.
    assert estimation_error(slow.probabilities, fast.probabilities, GRID, True) < 0.01
    assert slow.objective == pytest.approx(fast.objective, rel=0.02)
    # The paper's constraint set (u ≥ 0 only) in both.
    free = SpectralEstimator(
        GRID, cells, taus, 0.1, lam=lam, constraint="nonnegative", prior="l2"
    )
    fast_free = free.fit(y)
    assert (
        estimation_error(paper.probabilities, fast_free.probabilities, GRID, True)
        < 0.01
    )
    assert fast_free.info["mass_before_normalising"] == pytest.approx(
        paper.info["mass_before_normalising"], rel=0.01
    )


def test_spectral_recovers_a_2d_field_from_a_corner():
    f = as_field("sin", dim=2)
    grid = CellGrid(f.domain, 16)
    cells = ObservedCells(f.domain, Box([0.7, 0.7], [1.0, 1.0]), 0.05)
    taus = snapshot_times(0.5, 1.5, 100) - 0.5
    y = exact_data(f, cells, taus, fine=CellGrid(f.domain, 64))
    res = SpectralEstimator(grid, cells, taus, 0.1).fit(y)
    # Measured 0.058 (H² prior, evidence), against 0.57 for the uniform estimate.
    assert estimation_error(res.probabilities, f, grid, relative=True) < 0.15


# ------------------------------------------------------------- the optimisers
def test_adjoint_gradient_is_the_exact_gradient():
    cells = ObservedCells(UNIT, (0.7, 1.0), 0.1)
    grid = CellGrid(UNIT, 20)
    taus = snapshot_times(0.5, 1.5, 6) - 0.5
    est = AdjointEstimator(
        grid, cells, taus, 0.1, lam=0.05, time_step=0.05, min_cells=20
    )
    rng = np.random.default_rng(0)
    u = rng.random(grid.n_cells) + 0.2
    data = rng.random((taus.size, cells.n_cells))
    _, g = est.objective_and_gradient(u, data)
    h = 1e-6
    for j in (0, 7, 19):
        e = np.zeros(grid.n_cells)
        e[j] = h
        jp, _ = est.objective_and_gradient(u + e, data)
        jm, _ = est.objective_and_gradient(u - e, data)
        # L² gradient: the Euclidean derivative divided by the cell volume.
        fd = (jp - jm) / (2 * h) / grid.cell_volume
        assert g[j] == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_spectral_solution_is_the_constrained_minimiser():
    # Check against a generic solver (SLSQP) on a small problem.
    f = as_field("sin", dim=1)
    grid = CellGrid(UNIT, 12)
    rec = simulate_counts(
        f, 500, cell_width=0.1, n_snapshots=8, init="stationary", rng=2
    )
    est = SpectralEstimator(grid, rec.cells, rec.taus, 0.1, lam=1e-3, prior="h1")
    u = est.fit(rec.fractions).density
    vol = grid.cell_volume
    ref = so.minimize(
        lambda v: est.objective(v, rec.fractions, 1e-3),
        np.full(12, 1.0),
        method="SLSQP",
        bounds=[(0, None)] * 12,
        constraints=[{"type": "eq", "fun": lambda v: v.sum() * vol - 1}],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert ref.success
    j_fast = est.objective(u, rec.fractions, 1e-3)
    assert j_fast <= ref.fun * (1 + 1e-6)
    np.testing.assert_allclose(u, ref.x, atol=2e-3)


def test_project_simplex():
    v = np.array([0.5, -1.0, 2.0, 0.1])
    p = project_simplex(v, 1.0)
    assert p.min() >= 0 and p.sum() == pytest.approx(1.0)
    # The projection of a point already on the simplex is itself.
    q = np.array([0.2, 0.3, 0.5])
    np.testing.assert_allclose(project_simplex(q, 1.0), q)


# -------------------------------------------------------------- the λ rules
def test_lambda_rules_and_the_default_beats_the_papers_fixed_value():
    f = as_field("sin", dim=1)
    rec = simulate_counts(f, 1000, n_trials=4, init="stationary", rng=11)
    est = SpectralEstimator(GRID, rec.cells, rec.taus, 0.1, prior="l2")
    assert SpectralEstimator(GRID, rec.cells, rec.taus, 0.1).lam == "evidence"
    errs = {"lcurve": [], 0.1: []}
    for i in range(4):
        y = rec.trial(i).fractions
        for rule in ("gcv", "discrepancy", "lcurve", "evidence"):
            lam, info = est.choose_lambda(y, 1000, rule)
            assert est.lam_bounds[0] <= lam <= est.lam_bounds[1]
            assert info["rule"] == rule
        for rule in errs:
            res = est.fit(y, 1000, lam=rule)
            errs[rule].append(estimation_error(res.probabilities, f, GRID, True))
    # Measured 0.24 against 0.37 (λ = 0.1 is far too strong in the integral scaling).
    assert np.mean(errs["lcurve"]) < 0.8 * np.mean(errs[0.1])
    assert est.choose_lambda(rec.trial(0).fractions, None, 0.5) == (
        0.5,
        {"rule": "fixed"},
    )
    with pytest.raises(ValueError, match="n_agents"):
        est.choose_lambda(rec.trial(0).fractions, None, "discrepancy")


# ---------------------------------------------------- the paper's claims
def test_error_falls_with_N_and_100_agents_give_a_usable_estimate():
    # i.i.d. samples of μ_F at T1 (init="stationary") keep the test fast; the
    # benchmark table runs phase 1.
    out = {}
    for name in ("sin", "quadratic"):
        f = as_field(name, dim=1)
        for n in (100, 10000):
            rec = simulate_counts(f, n, n_trials=4, init="stationary", rng=21)
            est = SpectralEstimator(GRID, rec.cells, rec.taus, 0.1)
            out[name, n] = np.mean(
                [
                    estimation_error(
                        est.fit(rec.trial(i).fractions, n).probabilities, f, GRID, True
                    )
                    for i in range(4)
                ]
            )
    for name in ("sin", "quadratic"):
        assert out[name, 10000] < 0.6 * out[name, 100]
    # Quadratic: 0.18 with 100 agents against 0.66 for the uniform guess. (For sin
    # the 100-agent estimate is only about as good as the uniform guess, 0.43.)
    assert out["quadratic", 100] < 0.4 * uniform_error(
        as_field("quadratic", dim=1), GRID
    )


# ---------------------------------------------------------------- bad input
def test_bad_estimator_input():
    cells = ObservedCells(UNIT, (0.7, 1.0), 0.1)
    taus = snapshot_times(0.5, 1.5, 4) - 0.5
    est = SpectralEstimator(GRID, cells, taus, 0.1, lam=0.01)
    with pytest.raises(ValueError, match="no data"):
        est.fit(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="shape"):
        est.fit(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="NaN"):
        est.fit(np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        est.fit(np.full((5, 3), 0.5))
    with pytest.raises(ValueError, match="lam"):
        SpectralEstimator(GRID, cells, taus, 0.1, lam="aic")
    with pytest.raises(ValueError, match="lam"):
        SpectralEstimator(GRID, cells, taus, 0.1, lam=-1.0)
    with pytest.raises(ValueError, match="taus"):
        SpectralEstimator(GRID, cells, [], 0.1)
    with pytest.raises(ValueError, match="grid is on"):
        SpectralEstimator(CellGrid(Box(0, 2), 10), cells, taus, 0.1)
    with pytest.raises(ValueError, match="1-D only"):
        box = Box.unit(2)
        AdjointEstimator(
            CellGrid(box, 8),
            ObservedCells(box, Box([0.5, 0.5], [1, 1]), 0.25),
            taus,
            0.1,
        )
    with pytest.raises(ValueError, match="align"):
        odd = ObservedCells(UNIT, (1 / np.pi, 1.0), (1 - 1 / np.pi) / 3)
        AdjointEstimator(GRID, odd, taus, 0.1)
    with pytest.raises(ValueError, match="projection"):
        AdjointEstimator(GRID, cells, taus, 0.1, projection="box")
    with pytest.raises(ValueError, match="constraint"):
        SpectralEstimator(GRID, cells, taus, 0.1, constraint="box")
