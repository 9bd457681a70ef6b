"""Shared test settings: hypothesis is derandomised (seeded) and has no deadline."""

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("qpvfs", derandomize=True, deadline=None, max_examples=60)
settings.load_profile("qpvfs")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, fresh for every test."""
    return np.random.default_rng(20091)
