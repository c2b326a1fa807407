"""The Neumann heat semigroup: cosine series, images, finite differences (issue 4)."""

import numpy as np
import pytest

from swarm_envs.core import Box, CellGrid, MeanField
from swarm_envs.estimation.heat import (
    FiniteDifferenceHeat,
    cosine_cell_integrals,
    heat_apply,
    heat_forward_matrix,
    heat_transfer,
    neumann_laplacian,
    transfer_cosine,
    transfer_images,
)

SRC = np.linspace(0.0, 1.0, 51)
DST = np.linspace(0.7, 1.0, 31)


@pytest.mark.parametrize("tau", [1e-4, 1e-3, 0.02, 0.3, 2.0])
def test_cosine_series_and_images_agree(tau):
    a = transfer_cosine(SRC, DST, 0.0, 1.0, [tau], 0.1, n_modes=3000)[0]
    b = transfer_images(SRC, DST, 0.0, 1.0, [tau], 0.1)[0]
    assert np.abs(a - b).max() < 1e-10
    c = heat_transfer(SRC, DST, 0.0, 1.0, [tau], 0.1)[0]
    assert np.abs(c - b).max() < 1e-10


def test_transfer_on_a_shifted_interval_equals_the_unit_one():
    # Ω = (2, 5): everything scales with (x − low) / L and τ d / L².
    t_unit = heat_transfer(SRC, DST, 0.0, 1.0, [0.05], 0.1)
    t_box = heat_transfer(2 + 3 * SRC, 2 + 3 * DST, 2.0, 3.0, [0.05], 0.9)
    np.testing.assert_allclose(t_box, t_unit, atol=1e-12)


def test_zero_time_is_the_overlap_and_mass_is_conserved():
    full = np.linspace(0.0, 1.0, 21)
    t = heat_transfer(SRC, full, 0.0, 1.0, [0.0, 1e-3, 0.05, 1.0, 50.0], 0.1)
    # τ = 0: target cell of width 0.05 = 2.5 source cells of width 0.02.
    np.testing.assert_allclose(t[0, 0, :3], [0.4, 0.4, 0.2])
    assert np.all(t[0, 0, 3:] == 0)
    # Mass: Σ_i |ω_i| T_ij = |c_j| on a partition of Ω, at every τ.
    mass = (t * np.diff(full)[None, :, None]).sum(1) / np.diff(SRC)[None, :]
    np.testing.assert_allclose(mass, 1.0, atol=1e-12)
    # Long times: the mass |c_j| of a unit density on c_j spreads uniformly.
    np.testing.assert_allclose(t[-1], 0.02, atol=1e-12)
    assert t.min() >= 0.0


def test_transfer_is_symmetric_in_the_cell_volumes():
    # The semigroup is self-adjoint: |ω| T(ω ← c) = |c| T(c ← ω).
    a = heat_transfer(SRC, DST, 0.0, 1.0, [0.01, 0.4], 0.1)
    b = heat_transfer(DST, SRC, 0.0, 1.0, [0.01, 0.4], 0.1)
    lhs = a * np.diff(DST)[None, :, None]
    rhs = np.swapaxes(b, 1, 2) * np.diff(SRC)[None, :, None].swapaxes(1, 2)
    np.testing.assert_allclose(lhs, rhs, atol=1e-13)


def test_cosine_integrals_known_values():
    a = cosine_cell_integrals([0.0, 0.5, 1.0], 0.0, 1.0, 3)
    np.testing.assert_allclose(a[0], [0.5, 0.5])
    np.testing.assert_allclose(a[1], np.sqrt(2) / np.pi * np.array([1.0, -1.0]))
    np.testing.assert_allclose(a[2], [0.0, 0.0], atol=1e-15)


def test_single_mode_decays_at_its_eigenvalue():
    # u0 = 1 + cos(πx): cell averages of the exact solution 1 + e^{-dπ²τ} cos(πx).
    n = 2000
    grid = CellGrid(Box.unit(1), n)
    e = grid.edges(0)
    u0 = 1 + (np.sin(np.pi * e[1:]) - np.sin(np.pi * e[:-1])) / (np.pi / n)
    dst = np.array([0.0, 0.3, 0.7, 1.0])
    tau, d = 0.2, 0.5
    got = heat_apply(grid, [dst], [tau], d, u0)[0]
    decay = np.exp(-d * np.pi**2 * tau)
    want = 1 + decay * np.diff(np.sin(np.pi * dst)) / (np.pi * np.diff(dst))
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_agrees_with_the_finite_volume_mean_field():
    # Constant D = sqrt(d): the core's finite-volume generator is the heat equation.
    box = Box.unit(1)
    fine = CellGrid(box, 300)
    d = 0.1
    x = fine.centers()[:, 0]
    m0 = np.exp(-((x - 0.3) ** 2) / 0.005)
    m0 /= m0.sum()
    mf = MeanField(fine, np.full(fine.n_cells, np.sqrt(d)))
    taus = [0.01, 0.1, 0.5]
    masses = mf.evolve(mf.initial(m0), taus)
    obs_edges = np.linspace(0.7, 1.0, 4)
    # Cell masses of the finite-volume solution on three cells of width 0.1 in O.
    idx = np.digitize(x, obs_edges) - 1
    fv = np.stack(
        [np.bincount(idx[idx >= 0], m[idx >= 0], minlength=3)[:3] for m in masses]
    )
    exact = heat_apply(fine, [obs_edges], taus, d, m0 / fine.cell_volume) * 0.1
    np.testing.assert_allclose(fv, exact, rtol=2e-3, atol=1e-6)


def test_forward_matrix_is_the_kronecker_product_and_apply_matches():
    for dim in (2, 3):
        box = Box.unit(dim)
        grid = CellGrid(box, (6, 4, 3)[:dim])
        edges = [np.linspace(0.6, 1.0, 3)] * dim
        taus = [0.0, 0.01, 0.3]
        g = heat_forward_matrix(grid, edges, taus, 0.2)
        per_axis = [
            heat_transfer(grid.edges(a), edges[a], 0.0, 1.0, taus, 0.2)
            for a in range(dim)
        ]
        k = np.kron(per_axis[0][1], per_axis[1][1])
        if dim == 3:
            k = np.kron(k, per_axis[2][1])
        np.testing.assert_allclose(g[1], k, atol=1e-14)
        u = np.random.default_rng(0).random(grid.n_cells)
        np.testing.assert_allclose(
            heat_apply(grid, edges, taus, 0.2, u), g @ u, atol=1e-13
        )


def test_finite_differences_converge_and_conserve_mass():
    grid = CellGrid(Box.unit(1), 20)
    u = np.where(grid.centers()[:, 0] < 0.4, 2.5, 0.0)
    exact = heat_transfer(grid.edges(0), grid.edges(0), 0.0, 1.0, [0.05], 0.1)[0] @ u
    errs = []
    for n, dt in [(20, 5e-3), (80, 1.25e-3), (320, 3.125e-4)]:
        fd = FiniteDifferenceHeat(n, 1.0, 0.1, dt)
        v = fd.step(np.repeat(u, n // 20), round(0.05 / dt))
        assert abs(v.sum() / n - u.sum() / 20) < 1e-12  # mass
        errs.append(np.abs(v.reshape(20, -1).mean(1) - exact).max())
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.01
    lap = neumann_laplacian(5, 0.2)
    np.testing.assert_allclose(lap, lap.T)
    np.testing.assert_allclose(lap.sum(0), 0, atol=1e-12)


def test_bad_inputs():
    with pytest.raises(ValueError, match="times ≥ 0"):
        heat_transfer(SRC, DST, 0.0, 1.0, [-0.1], 0.1)
    with pytest.raises(ValueError, match="diffusivity"):
        heat_transfer(SRC, DST, 0.0, 1.0, [0.1], 0.0)
    with pytest.raises(ValueError, match="τ > 0"):
        transfer_cosine(SRC, DST, 0.0, 1.0, [0.0], 0.1)
    with pytest.raises(ValueError, match="dt"):
        FiniteDifferenceHeat(10, 1.0, 0.1, 0.0)
    with pytest.raises(ValueError, match="axes"):
        heat_forward_matrix(CellGrid(Box.unit(2), 4), [DST], [0.1], 0.1)
