"""The analytic laws as batched policies: layouts, bounds, bad input."""

import numpy as np
import pytest

from swarm_envs.core import Box, as_field
from swarm_envs.policies import AdvectionDiffusionLaw, DiffusionLaw, ReactionLaw

FIELDS = [as_field("case1"), as_field("case2", seed=2), as_field("sin", Box.unit(1))]


@pytest.mark.parametrize("field", FIELDS, ids=lambda f: f.name)
def test_from_bounds_never_exceeds_the_actuation_bounds(field):
    d_max, v_max, h_max = 0.3, 0.5, 2.0
    for law in (
        DiffusionLaw.from_bounds(field, d_max=d_max),
        AdvectionDiffusionLaw.from_bounds(field, d_max=d_max, v_max=v_max),
        ReactionLaw.from_bounds(field, d_max=d_max, h_max=h_max),
    ):
        mx = law.max_controls(field)
        assert mx["diffusion"] <= d_max * (1 + 1e-9)
        assert mx["drift"] <= v_max * (1 + 1e-9)
        assert mx["switching"] <= h_max * (1 + 1e-9)
        # ... and uses them: the diffusion law reaches D_max where F is smallest.
    law = DiffusionLaw.from_bounds(field, d_max=d_max)
    assert law.max_controls(field)["diffusion"] == pytest.approx(d_max)


def test_diffusion_law_layout_and_values():
    law = DiffusionLaw(
        0.2,
        dim=2,
        observations=("time", "field", "gradient"),
        controls=("switching", "diffusion", "drift"),
    )
    obs = np.array([[0.5, 4.0, 1.0, 2.0], [0.1, 0.25, 0.0, 0.0]], dtype=np.float32)
    act = law(obs)
    assert act.dtype == np.float32 and act.shape == (2, 4)
    np.testing.assert_allclose(act[:, 1], [0.1, 0.4], rtol=1e-6)
    np.testing.assert_array_equal(act[:, [0, 2, 3]], 0)
    # A single observation row gives a single action row.
    assert law(obs[0]).shape == (4,)
    acts = law.act({"agent_0": obs[0], "agent_1": obs[1]})
    np.testing.assert_allclose(acts["agent_1"], act[1])
    assert law.predict(obs)[0].shape == (2, 4)


def test_advection_law_is_the_corrected_form():
    law = AdvectionDiffusionLaw(c1=0.3, c2=0.2, dim=2)
    f = np.array([2.0, 0.5])
    g = np.array([[1.0, 0.0], [0.0, -1.0]])
    obs = np.column_stack([f, g])
    act = law(obs)
    np.testing.assert_allclose(act[:, 0], np.sqrt(0.3 / f + 0.2), rtol=1e-6)
    np.testing.assert_allclose(act[:, 1:], 0.2 * g / f[:, None], rtol=1e-6)
    assert "does **not** make μ_F invariant" in AdvectionDiffusionLaw.__doc__


def test_reaction_law_values():
    law = ReactionLaw(
        c1=0.1, c2=3.0, dim=1, controls=("diffusion", "drift", "switching")
    )
    act = law(np.array([[0.5], [2.0]]))
    np.testing.assert_allclose(act, [[0.1, 0.0, 1.5], [0.1, 0.0, 6.0]], rtol=1e-6)


def test_bad_law_input():
    with pytest.raises(ValueError, match="c must be > 0"):
        DiffusionLaw(0.0)
    with pytest.raises(ValueError, match="c1 \\+ c2"):
        AdvectionDiffusionLaw(0.0, 0.0)
    with pytest.raises(ValueError, match="needs observations \\['gradient'\\]"):
        AdvectionDiffusionLaw(0.1, 0.1, observations=("field",))
    with pytest.raises(ValueError, match="needs controls \\['switching'\\]"):
        ReactionLaw(0.1, 0.1, controls=("diffusion",))
    with pytest.raises(ValueError, match="unknown observation 'speed'"):
        DiffusionLaw(0.1, observations=("field", "speed"))
    law = DiffusionLaw(0.1)
    with pytest.raises(ValueError, match="shape \\(n, 1\\)"):
        law(np.ones((3, 2)))
    with pytest.raises(ValueError, match="NaN"):
        law(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="must be > 0"):
        law(np.array([[-1.0]]))
