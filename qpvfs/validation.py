"""Argument checks shared by every public function.

Each check returns a clean float64 array (or float) or raises a
:mod:`qpvfs.errors` exception naming the argument, what was expected and what came.
"""

from __future__ import annotations

import operator

import numpy as np

from qpvfs.errors import DomainError, ShapeError

__all__ = [
    "as_activation",
    "as_float_array",
    "as_matrix",
    "as_vector",
    "check_count",
    "check_task",
    "check_nonnegative",
    "check_positive",
    "check_thresholds",
]


def as_float_array(name: str, value) -> np.ndarray:
    """``value`` as a float array of any shape (not checked finite)."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DomainError(f"{name} must be a real number or an array of real numbers; got {value!r}") from None


def _finite(name: str, a: np.ndarray) -> np.ndarray:
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0]
        raise DomainError(
            f"{name} must be finite; found {a[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
        )
    return a


def as_matrix(name: str, value, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    """``value`` as a finite 2-D float array, optionally of shape ``(rows, cols)``."""
    a = as_float_array(name, value)
    if a.ndim != 2:
        raise ShapeError(f"{name} must be a 2-D matrix; got an array of shape {a.shape}")
    if (rows is not None and a.shape[0] != rows) or (cols is not None and a.shape[1] != cols):
        want = f"({'k' if rows is None else rows}, {'n' if cols is None else cols})"
        raise ShapeError(f"{name} must have shape {want}; got {a.shape}")
    return _finite(name, a)


def as_vector(name: str, value, size: int | None = None) -> np.ndarray:
    """``value`` as a finite 1-D float array, optionally of length ``size``."""
    a = as_float_array(name, value)
    if a.ndim != 1:
        raise ShapeError(f"{name} must be a 1-D vector; got an array of shape {a.shape}")
    if size is not None and a.shape[0] != size:
        raise ShapeError(f"{name} must have length {size}; got length {a.shape[0]}")
    return _finite(name, a)


def as_activation(name: str, value, size: int) -> np.ndarray:
    """Activation weights: a vector of ``size`` values in [0, 1]; ``None`` means all ones."""
    if value is None:
        return np.ones(size)
    h = as_float_array(name, value)
    if h.ndim != 1 or h.shape[0] != size:
        as_vector(name, h, size)  # raises the shape error
    if h.size and not (h.min() >= 0.0 and h.max() <= 1.0):  # also false for NaN
        bad = ~((h >= 0.0) & (h <= 1.0))
        i = int(np.argmax(bad))
        raise DomainError(f"{name} must lie in [0, 1]; found {h[i]} at index {i}")
    return h


def check_task(J, e, h, g):
    """A law's inputs checked: J (k, n), e (k,), h (k,) in [0, 1] (None: ones), g (n,) or None."""
    J = as_matrix("J", J)
    k, n = J.shape
    return J, as_vector("e", e, k), as_activation("h", h, k), None if g is None else as_vector("g", g, n)


def _scalar(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise DomainError(f"{name} must be a real number; got {value!r}") from None
    if not np.isfinite(x):
        raise DomainError(f"{name} must be finite; got {x}")
    return x


def check_positive(name: str, value) -> float:
    """A finite scalar > 0."""
    x = _scalar(name, value)
    if x <= 0.0:
        raise DomainError(f"{name} must be > 0; got {x}")
    return x


def check_nonnegative(name: str, value) -> float:
    """A finite scalar >= 0."""
    x = _scalar(name, value)
    if x < 0.0:
        raise DomainError(f"{name} must be >= 0; got {x}")
    return x


def check_count(name: str, value, minimum: int = 0) -> int:
    """An integer >= ``minimum``: a Python or numpy int, not a bool, and not a float (3.0
    is refused too: a count given as a float is most likely a mistake)."""
    try:
        n = operator.index(value)
    except TypeError:
        n = None
    if n is None or isinstance(value, (bool, np.bool_)):
        raise DomainError(f"{name} must be an integer >= {minimum}; got {value!r}")
    if n < minimum:
        raise DomainError(f"{name} must be an integer >= {minimum}; got {n}")
    return n


def check_thresholds(e0, e1) -> tuple[float, float]:
    """Switching thresholds of seed 003 (25): 0 <= e0 < e1."""
    lo, hi = check_nonnegative("e0", e0), check_positive("e1", e1)
    if lo >= hi:
        raise DomainError(f"e0 must be smaller than e1; got e0={lo}, e1={hi}")
    return lo, hi
