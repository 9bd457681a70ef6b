"""Exact scalings by powers of two: a problem brought to unit scale without rounding (a
product by 2^k changes no mantissa), so that a solver's absolute tolerances and a rank
cut relative to the largest singular value mean the same at any scale of the rows."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["row_exponents", "unit_exponent", "unit_rows"]


def unit_exponent(peak: float) -> int:
    """k such that peak 2^-k lies in [0.5, 1) (0 for a peak of 0 or not finite); scale
    by ``np.ldexp(x, -k)``, exact down to subnormal peaks."""
    return math.frexp(peak)[1] if 0.0 < peak < math.inf else 0


def row_exponents(A: np.ndarray) -> np.ndarray:
    """(m,) int: :func:`unit_exponent` of each row's peak |a_ij| (0 for a zero row)."""
    peak = np.abs(A).max(axis=1, initial=0.0)
    return np.where((peak > 0.0) & np.isfinite(peak), np.frexp(peak)[1], 0)


def unit_rows(A: np.ndarray) -> np.ndarray:
    """``A`` with each nonzero row scaled by a power of two to a peak |a_ij| in [0.5, 1)
    (a zero row stays zero): the same row space, each row at unit scale."""
    return np.ldexp(A, -row_exponents(A)[:, None])
