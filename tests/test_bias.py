"""The stationary bias of held controls, reproduced at small sizes (benchmarks/bench_bias.py).

The agents start at μ_F and run the diffusion law on the default coverage settings;
the bias is the distance of their pooled stationary cell fractions from μ_F.
"""

import importlib.util
import pathlib
import sys

import numpy as np
import pytest

from swarm_envs.core import as_field, tv_floor
from swarm_envs.core.swarm import HOLD_BIAS_RATE, stationary_dt

_PATH = pathlib.Path(__file__).parents[1] / "benchmarks" / "bench_bias.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_bias", _PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_bias"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bench():
    return _bench()


@pytest.mark.slow
def test_held_control_bias_is_first_order_in_dt_and_matches_theory(bench):
    field = as_field("case1")
    law = bench.setup("diffusion", field)
    p = law.reference
    m = 40_000
    runs = {
        dt: bench.simulate(law, field, m, dt, 1.0, 0.5, [m], seed=1, every=5)
        for dt in (0.002, 0.0005)
    }
    big, small = (bench.tv(runs[dt]["p"], p) for dt in (0.002, 0.0005))
    # The pooled estimate carries sampling noise of TV ≈ 0.003 at this M.
    assert 0.015 < big < 0.025  # 0.0194 in the full table
    assert big > 2.2 * small  # first order: 4× shorter period, ~3.5× less bias
    theory = bench.first_order_bias(field, 0.002)
    assert abs(bench.tv(theory, p) - big) < 0.25 * big
    cb = np.corrcoef(runs[0.002]["p"] - p, theory - p)[0, 1]
    assert cb > 0.75  # the same cells are over- and under-filled
    # The stated bias rate agrees with this measurement.
    assert abs(big / 0.002 - HOLD_BIAS_RATE) < 0.25 * HOLD_BIAS_RATE


@pytest.mark.slow
def test_held_substeps_do_not_remove_the_bias_but_a_shorter_period_does(bench):
    field = as_field("case1")
    law = bench.setup("diffusion", field)
    p = law.reference
    m = 40_000
    kw = {"burn": 1.0, "avg": 0.5, "groups": [m], "seed": 2, "every": 5}
    held = bench.simulate(law, field, m, 0.002, substeps=4, resense=False, **kw)
    resensed = bench.simulate(law, field, m, 0.002, substeps=4, resense=True, **kw)
    assert bench.tv(held["p"], p) > 0.015
    assert bench.tv(resensed["p"], p) < 0.5 * bench.tv(held["p"], p)


@pytest.mark.slow
def test_the_excess_over_the_floor_follows_the_period_rule(bench):
    # At N = 40 000 the default period (0.002) ends well above 1.5× the floor; the
    # period stationary_dt picks for that N ends below it.
    field = as_field("case1")
    law = bench.setup("diffusion", field)
    p = law.reference
    n = 40_000
    floor = tv_floor(p, n)
    default = bench.simulate(law, field, n, 0.002, 1.0, 0.5, [n], seed=3)
    dt = stationary_dt(floor, d_max=1.0)
    assert dt < 0.002
    faithful = bench.simulate(law, field, n, dt, 1.0, 0.5, [n], seed=3)
    assert default["tv"][n] > 1.6 * floor
    assert faithful["tv"][n] < 1.5 * floor


def test_stationary_dt_rule_and_bad_input():
    assert stationary_dt(0.05, 1.0) == 0.002  # capped at small N
    fl = 0.0085
    assert stationary_dt(fl, 1.0) == pytest.approx(0.9 * fl / HOLD_BIAS_RATE)
    # invariant under the scaling x -> L x, t -> L² t / d_max²
    assert stationary_dt(fl, 2.0, length=3.0, dt_max=1.0) == pytest.approx(
        0.9 * fl * 9 / (HOLD_BIAS_RATE * 4)
    )
    with pytest.raises(ValueError, match="floor must be positive"):
        stationary_dt(0.0, 1.0)
    with pytest.raises(ValueError, match="d_max must be positive"):
        stationary_dt(0.01, -1.0)
