"""Box reflection, sampling and cell grids."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from swarm_envs.core import Box, CellGrid, Swarm


def images_cdf(x, x0, var, n_images=20):
    """CDF on [0, 1] of reflected Brownian motion from x0 (method of images)."""
    sd = np.sqrt(var)
    total = np.zeros_like(x)
    for n in range(-n_images, n_images + 1):
        # Images at x0 + 2n (same sign) and -x0 + 2n (mirrored).
        total += stats.norm.cdf((x - x0 - 2 * n) / sd) - stats.norm.cdf(
            (-x0 - 2 * n) / sd
        )
        total += stats.norm.cdf((x + x0 - 2 * n) / sd) - stats.norm.cdf(
            (x0 - 2 * n) / sd
        )
    return total


def one_wall_reflect(x):
    """A naive reflection that mirrors once and clips: wrong for long steps."""
    y = np.where(x < 0, -x, x)
    y = np.where(y > 1, 2 - y, y)
    return np.clip(y, 0, 1)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_reflected_brownian_motion_matches_method_of_images(dtype):
    # D = 1: variance 2t. Steps of RMS 0.63 cross one wall often and two walls in
    # about 10 % of steps; folding makes the reflected walk exact for any dt.
    rng = np.random.default_rng(1)
    box = Box.unit(1)
    n, x0, dt, steps = 200_000, 0.3, 0.2, 3
    swarm = Swarm(box, np.full((n, 1), x0), dtype=dtype)
    for _ in range(steps):
        swarm.step(rng, dt, 1.0)
    edges = np.linspace(0, 1, 41)
    counts = np.histogram(swarm.positions[0, :, 0], edges)[0]
    expected = np.diff(images_cdf(edges, x0, 2 * dt * steps)) * n
    assert abs(expected.sum() - n) < 1e-6 * n
    chi2 = stats.chisquare(counts, expected)
    assert chi2.pvalue > 1e-3, chi2

    # The same walk with a one-wall reflection fails the same test.
    x = np.full(n, x0)
    for _ in range(steps):
        x = one_wall_reflect(x + np.sqrt(2 * dt) * rng.standard_normal(n))
    counts_bad = np.histogram(x, edges)[0]
    assert stats.chisquare(counts_bad, expected).pvalue < 1e-10


def test_reflect_is_exact_fold_for_long_steps():
    box = Box([0.0, -1.0], [1.0, 2.0])
    x = np.array([[2.3, -1.5], [-0.4, 6.5], [1.0, 2.0], [-3.0, -4.0]])
    got = box.reflect(x)
    # 2.3 -> 2 - 2.3 = -0.3 -> 0.3; -1.5 -> -0.5 from low -> -0.5 mirrored -> -0.5
    want = np.array([[0.3, -0.5], [0.4, 0.5], [1.0, 2.0], [1.0, 2.0]])
    np.testing.assert_allclose(got, want, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    dim=st.integers(1, 3),
    diffusion=st.floats(0, 1e3),
    dt=st.floats(1e-6, 10.0),
    drift=st.floats(-1e3, 1e3),
    low=st.floats(-5, 5),
    width=st.floats(1e-3, 10),
    seed=st.integers(0, 2**31),
    float32=st.booleans(),
)
def test_agents_never_leave_the_box(
    dim, diffusion, dt, drift, low, width, seed, float32
):
    box = Box(np.full(dim, low), np.full(dim, low) + width * np.arange(1, dim + 1))
    rng = np.random.default_rng(seed)
    swarm = Swarm(
        box,
        box.sample_uniform(rng, (2, 50)),
        dtype=np.float32 if float32 else np.float64,
    )
    for _ in range(3):
        swarm.step(rng, dt, diffusion, drift=np.full((2, 50, dim), drift))
        assert box.contains(swarm.positions).all()


def test_gaussian_sampling_is_truncated_and_centred():
    box = Box.unit(2)
    x = box.sample_gaussian(np.random.default_rng(0), (4, 5000), std=0.3)
    assert x.shape == (4, 5000, 2)
    assert box.contains(x).all()
    np.testing.assert_allclose(x.mean(axis=(0, 1)), [0.5, 0.5], atol=0.01)
    with pytest.raises(ValueError, match="outside"):
        box.sample_gaussian(np.random.default_rng(0), 3, mean=[2.0, 0.5])
    with pytest.raises(ValueError, match="std"):
        box.sample_gaussian(np.random.default_rng(0), 3, std=0.0)


def test_cell_grid_counts_batched():
    box = Box.unit(2)
    grid = CellGrid(box, (4, 2))
    x = np.array(
        [[[0.1, 0.1], [0.9, 0.9], [1.0, 1.0]], [[0.3, 0.6], [0.3, 0.6], [0.0, 0.0]]]
    )
    c = grid.counts(x)
    assert c.shape == (2, 8)
    assert c[0, 0] == 1 and c[0, 7] == 2
    assert c[1, 2 * 1 + 1] == 2 and c[1, 0] == 1
    np.testing.assert_allclose(grid.fractions(x).sum(-1), 1)
    assert grid.centers().shape == (8, 2)
    np.testing.assert_allclose(grid.centers()[1], [0.125, 0.75])


@pytest.mark.parametrize(
    "low, high, msg",
    [
        ([0, 0], [1], "equal length"),
        ([0], [0], "high > low"),
        ([np.nan], [1], "finite"),
        ([0] * 4, [1] * 4, "1, 2 or 3"),
    ],
)
def test_bad_boxes(low, high, msg):
    with pytest.raises(ValueError, match=msg):
        Box(low, high)


def test_bad_grid_shape():
    with pytest.raises(ValueError, match="grid shape"):
        CellGrid(Box.unit(2), (4,))
    with pytest.raises(ValueError, match="grid shape"):
        CellGrid(Box.unit(1), 0)
