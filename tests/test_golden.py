"""The seeded trajectories recorded in tests/data/golden.npz still come out the same.

Recorded (``python tests/golden.py``) before the task-contract refactor; every face
and task must give bit-identical positions, observations, rewards and infos.
"""

import numpy as np
import pytest

from golden import CASES, PATH, record_all


@pytest.fixture(scope="module")
def recorded():
    with np.load(PATH) as data:
        return dict(data)


@pytest.fixture(scope="module")
def current():
    return record_all()


def test_every_case_recorded(recorded):
    names = {k.split("/")[0] for k in recorded}
    assert names == set(CASES)


@pytest.mark.parametrize("case", sorted(CASES))
def test_golden_trajectory(case, recorded, current):
    keys = sorted(k for k in recorded if k.split("/")[0] == case)
    assert keys
    for key in keys:
        np.testing.assert_array_equal(current[key], recorded[key], err_msg=key)
