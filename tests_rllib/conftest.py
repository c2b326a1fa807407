"""Fixtures of the RLlib tests (run in .venv-rllib by `make test-rllib`)."""

import pytest
import ray


@pytest.fixture(scope="session")
def ray_session():
    """One local Ray instance for the whole session (its start-up costs seconds)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
