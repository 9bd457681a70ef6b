"""Shared test settings: hypothesis is derandomised (seeded) and has no deadline.

The bad-input suites (``@pytest.mark.fuzz`` with ``@fuzz_settings`` from ``strategies``) run
under a per-test timeout; ``QPVFS_FUZZ=long`` selects their long profile.
"""

import numpy as np
import pytest
from hypothesis import settings

from strategies import FUZZ_TIMEOUT_S

settings.register_profile("qpvfs", derandomize=True, deadline=None, max_examples=60)
settings.load_profile("qpvfs")


def pytest_collection_modifyitems(items):
    """Every fuzz test runs under the profile's timeout."""
    for item in items:
        if item.get_closest_marker("fuzz"):
            item.add_marker(pytest.mark.timeout(FUZZ_TIMEOUT_S))


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, fresh for every test."""
    return np.random.default_rng(20091)
