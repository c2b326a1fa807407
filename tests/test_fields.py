"""Scalar fields: presets, gradients, normalisation, positivity checks."""

import numpy as np
import pytest

from swarm_envs.core import Box, GriddedField, ScalarField, as_field, preset_names

BOXES = {1: Box.unit(1), 2: Box([0.0, -1.0], [2.0, 0.5]), 3: Box.unit(3)}


def _points(box, n=200, seed=0):
    rng = np.random.default_rng(seed)
    # Keep away from the walls (finite differences need room).
    return box.low + (0.02 + 0.96 * rng.random((n, box.dim))) * box.lengths


@pytest.mark.parametrize(
    "name", ["case1", "case2", "sin", "quadratic", "gaussian_mixture", "constant"]
)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_preset_gradients_match_finite_differences(name, dim):
    f = as_field(name, BOXES[dim])
    x = _points(f.domain)
    h = 1e-6 * f.domain.lengths
    fd = np.stack(
        [
            (f.value(x + h[a] * np.eye(dim)[a]) - f.value(x - h[a] * np.eye(dim)[a]))
            / (2 * h[a])
            for a in range(dim)
        ],
        axis=-1,
    )
    g = f.gradient(x)
    assert g.shape == x.shape
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * max(1.0, np.abs(fd).max()))
    assert f.min > 0


@pytest.mark.parametrize("name", ["sin", "quadratic"])
@pytest.mark.parametrize("dim", [1, 2])
def test_estimation_fields_are_normalised(name, dim):
    f = as_field(name, Box.unit(dim))
    assert abs(f.normalizer - 1) < 1e-4


def test_normaliser_and_cell_masses_against_exact_integrals():
    # F = 1 + x + 2y on the unit square: ∫F = 2.5; cell masses exact for a linear F.
    f = ScalarField(Box.unit(2), lambda x: 1 + x[..., 0] + 2 * x[..., 1])
    assert abs(f.normalizer - 2.5) < 1e-9
    grid = f.domain.grid(4)
    c = grid.centers()
    exact = (1 + c[:, 0] + 2 * c[:, 1]) * grid.cell_volume / 2.5
    np.testing.assert_allclose(f.cell_masses(grid), exact, rtol=1e-10)
    np.testing.assert_allclose(f.density(c), (1 + c[:, 0] + 2 * c[:, 1]) / 2.5)


def test_case1_is_clipped_and_the_raw_paper_field_is_rejected():
    f = as_field("case1")
    assert abs(f.min - 0.01) < 1e-12

    # The paper's unclipped F1 = f1 - f2 + 0.01 dips to about -0.098 near (0.31, 0.31).
    def bump(x, a, b):
        s = ((a * x - b) ** 2).sum(-1)
        inside = s < 1
        return np.where(inside, np.exp(-1 / np.where(inside, 1 - s, 1.0)), 0.0)

    raw = lambda x: bump(x, 2, 1) - bump(x, 6, 2) + 0.01  # noqa: E731
    with pytest.raises(ValueError, match="strictly positive") as err:
        ScalarField(Box.unit(2), raw, name="raw_case1")
    msg = str(err.value)
    assert "-0.09" in msg and "0.3" in msg


def test_non_positive_and_nan_fields_are_rejected():
    with pytest.raises(ValueError, match=r"minimum is -0\.5 at x = \[1\.0\]"):
        ScalarField(Box.unit(1), lambda x: 0.5 - x[..., 0])
    with pytest.raises(ValueError, match="NaN"):
        ScalarField(Box.unit(1), lambda x: np.where(x[..., 0] > 0.5, 1.0, np.nan))
    with pytest.raises(ValueError, match="shape"):
        ScalarField(Box.unit(2), lambda x: x)
    with pytest.raises(ValueError, match="strictly positive"):
        GriddedField(Box.unit(2), np.array([[1.0, 2.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="unknown field preset"):
        as_field("nope")
    with pytest.raises(ValueError, match="axes"):
        GriddedField(Box.unit(2), np.ones(5))


def test_gridded_field_interpolates_and_differentiates():
    box = Box([0.0, 0.0], [2.0, 1.0])
    xs = np.linspace(0, 2, 21)
    ys = np.linspace(0, 1, 11)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    vals = 1 + X + 3 * Y + X * Y  # bilinear: reproduced exactly
    f = as_field(vals, box)
    x = _points(box)
    np.testing.assert_allclose(
        f.value(x), 1 + x[:, 0] + 3 * x[:, 1] + x[:, 0] * x[:, 1], rtol=1e-12
    )
    np.testing.assert_allclose(
        f.gradient(x), np.stack([1 + x[:, 1], 3 + x[:, 0]], -1), rtol=1e-10
    )
    # Nodes are hit exactly, the walls included.
    np.testing.assert_allclose(f.value(np.array([[2.0, 1.0], [0.0, 0.0]])), [8.0, 1.0])


def test_case2_is_seeded_and_has_the_requested_contrast():
    a, b, c = (
        as_field("case2", seed=0),
        as_field("case2", seed=0),
        as_field("case2", seed=1),
    )
    x = _points(a.domain)
    np.testing.assert_array_equal(a.value(x), b.value(x))
    assert not np.allclose(a.value(x), c.value(x))
    assert 15 < a.max / a.min < 25


def test_field_table_lookup_error_is_bounded():
    f = as_field("gaussian_mixture")
    tab = f.table(512)
    x = _points(f.domain, 5000)
    err = np.abs(tab.value(x) - f.value(x))
    gmax = np.sqrt((f.gradient(tab.grid.centers()) ** 2).sum(-1)).max()
    assert err.max() <= gmax * np.sqrt(2) / 512 / 2 * 1.01


def test_as_field_dispatch():
    assert set(preset_names()) >= {
        "case1",
        "case2",
        "sin",
        "quadratic",
        "gaussian_mixture",
    }
    f = as_field(lambda x: 1 + x[..., 0] ** 2, dim=1)
    assert f.dim == 1 and abs(f.normalizer - 4 / 3) < 1e-6
    assert as_field(f) is f
    with pytest.raises(ValueError, match="defined on"):
        as_field(f, Box.unit(2))
    assert as_field(np.ones((3, 4))).dim == 2


@pytest.mark.parametrize(
    "make",
    [
        lambda: as_field("case1"),
        lambda: as_field("case2", Box([0.0, 1.0], [2.0, 2.0]), seed=4, modes=3),
        lambda: as_field("gaussian_mixture", Box.unit(3), stds=0.2),
        lambda: as_field(np.ones((4, 3)) + np.arange(12).reshape(4, 3)),
    ],
)
def test_fields_pickle_and_keep_their_values(make):
    import pickle

    f = make()
    g = pickle.loads(pickle.dumps(f))
    x = _points(f.domain, 50)
    np.testing.assert_array_equal(f.value(x), g.value(x))
    np.testing.assert_array_equal(f.gradient(x), g.gradient(x))
    assert g.domain == f.domain and g.name == f.name
