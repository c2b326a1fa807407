"""The finite-volume mean field: invariance, exact modes, rates, the reaction law."""

import itertools

import numpy as np
import pytest

from swarm_envs.core import Box, MeanField, as_field, gaussian_mixture_field
from swarm_envs.policies import AdvectionDiffusionLaw, DiffusionLaw, ReactionLaw


def _fields():
    """Presets and fields the presets don't have."""
    rng = np.random.default_rng(42)
    box2 = Box([0.0, 0.0], [2.0, 1.0])
    xs = np.linspace(0, 1, 9)
    smooth = (
        1.5
        + np.cos(3 * xs)[:, None] * np.sin(2 * xs + 1)[None, :]
        + 0.2 * rng.random((9, 9))
    )
    return [
        ("case1", as_field("case1")),
        ("case2", as_field("case2", seed=7)),
        (
            "mixture",
            gaussian_mixture_field(
                box2, means=[[0.4, 0.2], [1.6, 0.7]], stds=[0.2, 0.1], floor=0.02
            ),
        ),
        ("gridded", as_field(smooth)),
        ("callable1d", as_field(lambda x: 2 + np.sin(5 * x[..., 0]), dim=1)),
        ("case1_3d", as_field("case1", Box.unit(3))),
    ]


def _discrete_mu(field, grid):
    pi = field.value(grid.centers())
    return pi / pi.sum()


@pytest.mark.parametrize("name, field", _fields())
def test_diffusion_and_advection_laws_leave_mu_f_invariant_to_round_off(name, field):
    n = 12 if field.dim == 3 else 48
    grid = field.domain.grid(n)
    mu = _discrete_mu(field, grid)
    for law in (
        DiffusionLaw.from_bounds(field, d_max=1.0),
        AdvectionDiffusionLaw.from_bounds(field, d_max=1.0, drift_share=0.5),
        AdvectionDiffusionLaw.from_bounds(field, d_max=1.0),  # c1 = 0: pure Langevin
    ):
        mf = law.mean_field(field, grid)
        assert mf.residual(mu) < 1e-13, (name, law)
        np.testing.assert_allclose(mf.stationary(), mu, rtol=1e-8, atol=1e-14)


def test_the_papers_printed_advection_law_is_not_invariant():
    field = as_field("case2", seed=1)
    grid = field.domain.grid(48)
    c1, c2 = 0.1, 1.0

    def printed(f, g):  # D = c1/F^(1/2) + c2, a = c2 ∇F/F, as printed in the paper
        return c1 / np.sqrt(f) + c2, c2 * g / f[:, None], None

    mf = MeanField.from_controls(field, grid, printed)
    mu = _discrete_mu(field, grid)
    assert mf.residual(mu) > 1e-5  # eight orders above round-off
    # Its stationary distribution is visibly not μ_F.
    assert 0.5 * np.abs(mf.stationary() - mu).sum() > 0.02


@pytest.mark.parametrize("n", [16, 64])
def test_free_diffusion_cosine_mode_is_exact(n):
    # Constant D: the discrete cosine mode decays with 4 n² sin²(π/2n) D² exactly,
    # which tends to the continuum Neumann eigenvalue π² D².
    d = 0.7
    field = as_field("constant", Box.unit(1))
    mf = DiffusionLaw(d).mean_field(field, n)
    lam = 4 * n**2 * np.sin(np.pi / (2 * n)) ** 2 * d**2
    assert mf.spectral_gap() == pytest.approx(lam, rel=1e-9)
    assert abs(lam / (np.pi**2 * d**2) - 1) < 1e-2
    x = mf.grid.axis_centers(0)
    m0 = (1 + 0.5 * np.cos(np.pi * x)) / n
    t = np.array([0.0, 0.05, 0.3])
    exact = 1 / n + (0.5 * np.cos(np.pi * x) / n)[None] * np.exp(-lam * t)[:, None]
    np.testing.assert_allclose(mf.evolve(m0, t), exact, atol=1e-12)
    be = mf.evolve(m0, t, method="implicit", dt=1e-4)
    np.testing.assert_allclose(be, exact, atol=5e-4 * 0.5 / n * lam)


@pytest.mark.parametrize(
    "field, law",
    [
        (as_field("case1"), "diffusion"),
        (as_field(lambda x: 0.3 + np.sin(np.pi * x[..., 0]) ** 2, dim=1), "advection"),
        (as_field("sin", Box.unit(1)), "reaction"),
    ],
)
def test_measured_decay_rate_matches_spectral_gap(field, law):
    n = 32 if field.dim == 2 else 100
    grid = field.domain.grid(n)
    if law == "diffusion":
        pol = DiffusionLaw.from_bounds(field, d_max=1.0)
        mf = pol.mean_field(field, grid)
    elif law == "advection":
        mf = AdvectionDiffusionLaw.from_bounds(
            field, d_max=0.5, drift_share=0.5
        ).mean_field(field, grid)
    else:
        mf = ReactionLaw(c1=0.3, c2=2.0, dim=1).mean_field(field, grid, k=1.0)
    gap = mf.spectral_gap()
    rng = np.random.default_rng(0)
    # Off-centre, off-diagonal start: a symmetric one has no weight on the
    # (antisymmetric) slowest mode of these symmetric fields.
    start = field.domain.low + np.array([0.3, 0.6][: field.dim]) * field.domain.lengths
    y0 = mf.initial(
        grid.fractions(field.domain.sample_gaussian(rng, 50_000, mean=start, std=0.1))
    )
    t = np.linspace(3 / gap, 6 / gap, 7)
    y = mf.evolve(y0, t)
    err = np.linalg.norm(y - mf.stationary(), axis=1)
    rate = -np.polyfit(t, np.log(err), 1)[0]
    assert rate == pytest.approx(gap, rel=0.05)
    np.testing.assert_allclose(y.sum(1), 1, atol=1e-10)


def test_case1_spectral_gaps_at_the_bound():
    field = as_field("case1")
    gap_d = (
        DiffusionLaw.from_bounds(field, d_max=1.0).mean_field(field, 64).spectral_gap()
    )
    gap_a = (
        AdvectionDiffusionLaw.from_bounds(field, d_max=1.0)
        .mean_field(field, 64)
        .spectral_gap()
    )
    gap_free = DiffusionLaw(1.0).mean_field(as_field("constant"), 64).spectral_gap()
    assert gap_d == pytest.approx(1.15, abs=0.02)
    assert gap_a == pytest.approx(20.6, abs=0.3)
    assert gap_free == pytest.approx(np.pi**2, rel=1e-3)
    # Gaps scale with D_max².
    gap_half = (
        DiffusionLaw.from_bounds(field, d_max=0.5).mean_field(field, 64).spectral_gap()
    )
    assert gap_half == pytest.approx(gap_d / 4, rel=1e-9)


def test_reaction_law_accuracy_grows_and_speed_falls_with_c2_over_k():
    field = as_field(lambda x: 0.2 + x[..., 0] ** 2, dim=1)
    grid = field.domain.grid(100)
    mu = _discrete_mu(field, grid)
    errs, gaps = [], []
    for r in (0.1, 1.0, 10.0, 100.0):
        mf = ReactionLaw(c1=0.5, c2=r, dim=1).mean_field(field, grid, k=1.0)
        st = mf.stationary()
        n = grid.n_cells
        active, passive = st[:n], st[n:]
        # Passive agents alone are exactly ∝ F; the active ones are uniform.
        np.testing.assert_allclose(passive / passive.sum(), mu, rtol=1e-8)
        np.testing.assert_allclose(active, active.mean(), rtol=1e-8)
        # Total ∝ 1 + r F.
        f = field.value(grid.centers())
        np.testing.assert_allclose(
            mf.total(st), (1 + r * f) / (1 + r * f).sum(), rtol=1e-8
        )
        errs.append(0.5 * np.abs(mf.total(st) - mu).sum())
        gaps.append(mf.spectral_gap())
    assert all(a > b for a, b in itertools.pairwise(errs))
    assert errs[-1] < 0.01
    assert gaps[-1] < gaps[0]


def test_bad_mean_field_input():
    grid = Box.unit(1).grid(10)
    with pytest.raises(ValueError, match="diffusion"):
        MeanField(grid, np.full(9, 1.0))
    with pytest.raises(ValueError, match="diffusion"):
        MeanField(grid, np.full(10, np.nan))
    with pytest.raises(ValueError, match="switching"):
        MeanField(grid, np.ones(10), switching=-np.ones(10), k=1.0)
    with pytest.raises(ValueError, match="k must"):
        MeanField(grid, np.ones(10), switching=np.ones(10), k=0.0)
    mf = MeanField(grid, np.ones(10))
    with pytest.raises(ValueError, match="ascending"):
        mf.evolve(mf.initial(np.ones(10)), [1.0, 0.5])
    with pytest.raises(ValueError, match="initial masses"):
        mf.initial(-np.ones(10))
    with pytest.raises(ValueError, match="method"):
        mf.evolve(mf.initial(np.ones(10)), [1.0], method="rk4")
