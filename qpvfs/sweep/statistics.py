"""Statistics of a sweep: success rates, quantiles of a metric, paired comparisons.

- :func:`wilson_interval`: score interval of a binomial proportion (Wilson 1927), which
  keeps its coverage near 0 % and 100 %, where a Wald interval collapses;
- :func:`bootstrap_interval`: percentile bootstrap interval of a statistic (the median,
  the 95th percentile), seeded;
- :func:`sign_test`: exact two-sided sign test of paired samples (ties dropped);
- :func:`holm`: Holm's step-down adjustment of p-values over a family of tests;
- :func:`paired`: wins, losses and ties of paired values, within a tolerance.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import binom, norm

from qpvfs.errors import DomainError
from qpvfs.validation import as_vector, check_count, check_nonnegative

__all__ = ["CONFIDENCE", "RESAMPLES", "bootstrap_interval", "holm", "paired", "sign_test", "wilson_interval"]

CONFIDENCE = 0.95
"""Default confidence level of every interval."""
RESAMPLES = 2000
"""Default bootstrap resamples."""


def _confidence(confidence) -> float:
    if not (isinstance(confidence, (int, float)) and 0.0 < confidence < 1.0):
        raise DomainError(f"confidence must be a number in (0, 1); got {confidence!r}")
    return float(confidence)


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval (low, high) of the proportion ``successes`` / ``n``."""
    n = check_count("n", n, 1)
    k = check_count("successes", successes)
    if k > n:
        raise DomainError(f"successes must be at most n = {n}; got {k}")
    z = norm.ppf(0.5 + _confidence(confidence) / 2)
    p, z2 = k / n, z * z
    center = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # at k = 0 (k = n) the bound is exactly 0 (1): center = half there, up to rounding
    return 0.0 if k == 0 else float(max(0.0, center - half)), 1.0 if k == n else float(min(1.0, center + half))


def bootstrap_interval(values, statistic, seed, resamples: int = RESAMPLES,
                       confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Percentile bootstrap interval (low, high) of ``statistic(x, axis=-1)`` over the
    non-empty sample ``values``; ``seed`` seeds ``numpy.random.default_rng`` (an int or a
    ``SeedSequence``), so the interval is reproducible."""
    x = as_vector("values", values)
    if not x.size:
        raise DomainError("values must hold at least one value; got none")
    alpha = 1.0 - _confidence(confidence)
    index = np.random.default_rng(seed).integers(0, x.size, (check_count("resamples", resamples, 1), x.size))
    stats = statistic(x[index], axis=-1)
    low, high = np.quantile(stats, [alpha / 2, 1 - alpha / 2])
    return float(low), float(high)


def sign_test(wins: int, losses: int) -> float:
    """Exact two-sided p-value of ``wins`` against ``losses`` under P(win) = 1/2 (ties
    dropped beforehand); 1 without any pair."""
    w, l = check_count("wins", wins), check_count("losses", losses)
    n = w + l
    return 1.0 if n == 0 else float(min(1.0, 2.0 * binom.cdf(min(w, l), n, 0.5)))


def holm(p_values) -> np.ndarray:
    """Holm's adjusted p-values (same order): the i-th smallest times (m - i + 1), made
    non-decreasing in that order and capped at 1; rejecting where adjusted <= alpha keeps
    the family-wise error rate at alpha."""
    p = as_vector("p_values", p_values)
    if np.any((p < 0) | (p > 1)):
        raise DomainError(f"p_values must lie in [0, 1]; got {p.tolist()}")
    order = np.argsort(p, kind="stable")
    scaled = np.minimum(1.0, np.maximum.accumulate((p.size - np.arange(p.size)) * p[order]))
    out = np.empty_like(p)
    out[order] = scaled
    return out


def paired(a, b, rtol: float = 0.0, atol: float = 0.0) -> tuple[int, int, int]:
    """(wins, losses, ties) of ``a`` against ``b``, paired values where lower is better
    (a win: a < b); values within ``atol + rtol max(|a|, |b|)`` of each other are a tie
    (a difference rounding can make or undo is no evidence either way)."""
    a = as_vector("a", a)
    b = as_vector("b", b, a.size)
    tie = np.abs(a - b) <= check_nonnegative("atol", atol) + check_nonnegative("rtol", rtol) * np.maximum(
        np.abs(a), np.abs(b))
    return int(((a < b) & ~tie).sum()), int(((a > b) & ~tie).sum()), int(tie.sum())
