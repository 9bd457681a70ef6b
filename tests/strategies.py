"""Hypothesis strategies for Jacobians, errors and activations (seeded by the profile)."""

import os

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

#: ``QPVFS_FUZZ=long`` selects the long profile of the bad-input (fuzz) suites
FUZZ_LONG = os.environ.get("QPVFS_FUZZ", "") == "long"
FUZZ_EXAMPLES = 2000 if FUZZ_LONG else 40
FUZZ_TIMEOUT_S = 1800 if FUZZ_LONG else 30

#: the settings of every fuzz test: ``@fuzz_settings`` above ``@given``
fuzz_settings = settings(derandomize=True, deadline=None, max_examples=FUZZ_EXAMPLES,
                         suppress_health_check=[HealthCheck.too_slow,
                                                HealthCheck.function_scoped_fixture])


@st.composite
def generators(draw) -> np.random.Generator:
    """A numpy generator whose seed hypothesis chooses (and shrinks)."""
    return np.random.default_rng(draw(st.integers(0, 2**32 - 1)))


@st.composite
def jacobians(draw, min_rows: int = 1, max_rows: int = 6, n: int | None = None) -> np.ndarray:
    """A k x n matrix of one of three classes: full row rank, rank deficient, repeated rows."""
    rng = draw(generators())
    k = draw(st.integers(min_rows, max_rows))
    n = draw(st.integers(2, 7)) if n is None else n
    kind = draw(st.sampled_from(["generic", "rank_deficient", "redundant_rows"]))
    if kind == "generic":
        return rng.standard_normal((k, n))
    if kind == "rank_deficient":
        r = draw(st.integers(1, max(1, min(k, n) - 1)))
        return rng.standard_normal((k, r)) @ rng.standard_normal((r, n))
    J = rng.standard_normal((k, n))
    J[rng.integers(0, k)] = J[0] * draw(st.sampled_from([-2.0, -0.5, 0.5, 1.0, 3.0]))
    return J


def activations(k: int):
    """Activations in [0, 1] with exact zeros and ones mixed in."""
    return st.lists(
        st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0)), min_size=k, max_size=k
    ).map(np.array)
