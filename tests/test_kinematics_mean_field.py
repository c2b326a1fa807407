"""The (x, θ) mean field: μ_F is invariant under the kinematic laws (exactly)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_envs.core.domain import CellGrid
from swarm_envs.core.fields import case1_field
from swarm_envs.core.kinematic_mean_field import HeadingMeanField

FIELD = case1_field()


def _target(n):
    f = FIELD.value(CellGrid(FIELD.domain, (n, n)).centers()).reshape(n, n)
    return f / f.sum()


@pytest.mark.parametrize(
    "law",
    [
        {"d_rot": 1.0},  # SpeedLaw on the unicycle
        {"d_rot": 0.0, "tumble_rate": 100.0, "v_top": 30.0},  # TumbleLaw
        {"d_rot": 0.0, "tumble_rate": 5.0},  # any tumble rate
    ],
)
def test_speed_laws_leave_mu_f_invariant_with_specular_walls(law):
    mf = HeadingMeanField.for_law(FIELD, 30.0 * FIELD.min, n=16, n_headings=8, **law)
    state = mf.uniform_in_heading(_target(16))
    assert mf.residual(state) < 1e-10
    stat = mf.stationary()
    np.testing.assert_allclose(mf.marginal(stat), _target(16), atol=1e-12)
    assert mf.spectral_gap() > 0.1


def test_slide_walls_bias_the_speed_law_in_the_mean_field():
    mf = HeadingMeanField.for_law(
        FIELD, 30.0 * FIELD.min, n=16, n_headings=8, d_rot=1.0, walls="slide"
    )
    assert mf.residual(mf.uniform_in_heading(_target(16))) > 1e-3
    m = mf.marginal(mf.stationary())
    wall = m.sum() - m[1:-1, 1:-1].sum()
    target = _target(16)
    assert wall > 10 * (1.0 - target[1:-1, 1:-1].sum())


def test_mean_field_refuses_bad_input():
    with pytest.raises(ValueError, match="n_headings"):
        HeadingMeanField(FIELD.domain, np.ones((4, 4)), n_headings=6)
    with pytest.raises(ValueError, match="walls"):
        HeadingMeanField(FIELD.domain, np.ones((4, 4)), walls="sticky")
    with pytest.raises(ValueError, match="speed"):
        HeadingMeanField(FIELD.domain, -np.ones((4, 4)))
