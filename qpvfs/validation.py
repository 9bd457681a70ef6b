"""Argument checks shared by every public function.

Each check returns a clean float64 array (or float) or raises a
:mod:`qpvfs.errors` exception naming the argument, what was expected and what came.

Accepted data (every public function inherits it through these checks): real numbers
(ints or floats; not bools, strings or complex numbers), finite, of magnitude at most
:data:`MAX_MAGNITUDE`; a task Jacobian J is zero or its largest entry is at least
:data:`MIN_SCALE` in magnitude (its other entries may be smaller, down to 0), and so is a
nonzero damping eta.
"""

from __future__ import annotations

import numbers
import operator

import numpy as np

from qpvfs.compiled import compiled
from qpvfs.errors import DomainError, ShapeError
from qpvfs.kernels.linalg import extremes, task_in_range

__all__ = [
    "MAX_MAGNITUDE",
    "MIN_SCALE",
    "as_activation",
    "as_float_array",
    "as_jacobian",
    "as_mask",
    "as_matrix",
    "as_vector",
    "check_count",
    "check_damping",
    "check_task",
    "check_nonnegative",
    "check_positive",
    "check_real",
    "check_thresholds",
    "frozen_copy",
    "is_canonical",
]

#: Largest accepted magnitude of any array entry or scalar argument. Degree-4 products of
#: the data (the norm task's Hessian J^T e e^T J, eta^2 ||J||^2) then stay below 1e200 k^2 n,
#: far from the float64 maximum 1.8e308.
MAX_MAGNITUDE = 1e50
#: Smallest accepted largest |entry| of a nonzero task Jacobian, and smallest nonzero damping eta:
#: a pseudo-inverse, at most 1 / (rtol sigma_max), and a damped one, at most 1 / (2 eta),
#: then stay finite (a subnormal J gives inf or NaN).
MIN_SCALE = 1e-50

_REAL_KINDS = frozenset("iuf")  # numpy dtype kinds of real numbers (not bool, complex, str)
_FLOAT = np.dtype(float)
_EMPTY = np.empty(0)  # an absent h or g, for the kernel


def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def is_canonical(a) -> bool:
    """Whether ``a`` is the one array type the kernels are compiled for: a numpy array of
    native float64, C-contiguous, aligned and writeable (taken as it is, never copied)."""
    return type(a) is np.ndarray and a.dtype == _FLOAT and a.flags.carray


def as_float_array(name: str, value) -> np.ndarray:
    """``value`` as a float array of any shape (not checked finite): real numbers only; a
    complex, bool or string entry is refused, never truncated or parsed. Any layout comes
    back :func:`is_canonical` (a strided, Fortran-ordered, read-only, byte-swapped, float32
    or integer array as a float64 copy), so that no kernel compiles again for it."""
    if is_canonical(value):  # the common case, as is
        return value
    try:
        a = np.asarray(value)
        if a.dtype.kind == "O" and all(map(_is_real, a.flat)):
            a = a.astype(float)
    except (TypeError, ValueError, OverflowError):  # ragged nesting, an int beyond float64
        a = None
    if a is None or a.dtype.kind not in _REAL_KINDS:
        raise DomainError(f"{name} must be a real number or an array of real numbers; got {value!r}")
    a = a.astype(_FLOAT, copy=False)  # native float64 (a copy of any other dtype or byte order)
    return a if a.flags.carray else a.copy()  # strided, Fortran, read-only, unaligned: a C copy


def frozen_copy(a: np.ndarray) -> np.ndarray:
    """A read-only copy of the array ``a``: data that an object owns, which neither the
    caller who passed it nor anyone reading it can change afterwards."""
    out = np.array(a, copy=True)
    out.setflags(write=False)
    return out


def _index(a: np.ndarray, flat: int) -> str:
    return str(tuple(int(i) for i in np.unravel_index(flat, a.shape)))


def _extremes(a: np.ndarray) -> tuple[float, float]:
    """(min, max) of an array ((0, 0) if empty), NaN if an entry is NaN: one pass (a kernel,
    given the flat array: one compiled type whatever the shape and layout)."""
    if not a.size:
        return 0.0, 0.0
    return extremes(a.ravel()) if compiled() else (float(a.min()), float(a.max()))


def _largest(name: str, a: np.ndarray) -> float:
    """max |a| (0 for an empty ``a``) if every entry is finite and at most MAX_MAGNITUDE in
    magnitude; else the DomainError naming the first bad entry."""
    lo, hi = _extremes(a)
    if not (-MAX_MAGNITUDE <= lo and hi <= MAX_MAGNITUDE):  # also true for NaN
        bad = int(np.argmax(~(np.abs(a) <= MAX_MAGNITUDE)))
        x = a.flat[bad]
        if not np.isfinite(x):
            raise DomainError(f"{name} must be finite; found {x} at index {_index(a, bad)}")
        raise DomainError(f"{name} must have entries of magnitude at most {MAX_MAGNITUDE:g} "
                          f"(MAX_MAGNITUDE); found {x:g} at index {_index(a, bad)}")
    return max(-lo, hi)


def _finite(name: str, a: np.ndarray) -> np.ndarray:
    """``a`` if every entry is finite and at most MAX_MAGNITUDE in magnitude."""
    _largest(name, a)
    return a


def as_matrix(name: str, value, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    """``value`` as a finite 2-D float array, optionally of shape ``(rows, cols)``."""
    return _finite(name, _matrix(name, value, rows, cols))


def _matrix(name: str, value, rows: int | None, cols: int | None) -> np.ndarray:
    """:func:`as_matrix` without the range check."""
    a = as_float_array(name, value)
    if a.ndim != 2:
        raise ShapeError(f"{name} must be a 2-D matrix; got an array of shape {a.shape}")
    if (rows is not None and a.shape[0] != rows) or (cols is not None and a.shape[1] != cols):
        want = f"({'k' if rows is None else rows}, {'n' if cols is None else cols})"
        raise ShapeError(f"{name} must have shape {want}; got {a.shape}")
    return a


def as_jacobian(name: str, value) -> np.ndarray:
    """A task Jacobian, the matrix the operators invert: :func:`as_matrix` of shape (k, n)
    with n >= 1, zero or with its largest entry at least MIN_SCALE in magnitude. k = 0 rows
    is a task with no feature: every law then commands the projected g, which is g."""
    J = _matrix(name, value, None, None)
    top = _largest(name, J)
    if not J.shape[1]:
        raise ShapeError(f"{name} must have at least one column (n >= 1 degrees of freedom); "
                         f"got shape {J.shape}")
    if 0.0 < top < MIN_SCALE:
        raise DomainError(f"{name} must be zero or have its largest entry at least {MIN_SCALE:g} "
                          f"in magnitude (MIN_SCALE); its largest is {top:g}")
    return J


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
    lo, hi = _extremes(h)
    if not (lo >= 0.0 and hi <= 1.0):  # also true for NaN
        bad = ~((h >= 0.0) & (h <= 1.0))
        i = int(np.argmax(bad))
        raise DomainError(f"{name} must lie in [0, 1]; found {h[i]} at index {i}")
    return h


def as_mask(name: str, value, size: int) -> np.ndarray:
    """A bool vector of length ``size`` (numpy or Python bools; not numbers)."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        a = np.asarray(None)
    if a.dtype != bool:
        raise DomainError(f"{name} must be a bool array of shape ({size},); got {value!r}")
    if a.shape != (size,):
        raise ShapeError(f"{name} must be a bool array of shape ({size},); got shape {a.shape}")
    return a


def check_task(J, e, h, g):
    """A law's inputs checked: J (k, n), e (k,), h (k,) in [0, 1] (None: ones), g (n,) or None."""
    if compiled() and _valid_task(J, e, h, g):
        return J, e, np.ones(J.shape[0]) if h is None else h, g
    J = as_jacobian("J", J)
    k, n = J.shape
    return J, as_vector("e", e, k), as_activation("h", h, k), None if g is None else as_vector("g", g, n)


def _vector(a, size: int) -> bool:
    return is_canonical(a) and a.shape == (size,)


def _valid_task(J, e, h, g) -> bool:
    """Whether float64 arrays J, e, h, g pass :func:`check_task` (one kernel pass); False
    for anything else, which then goes through the checks that name the fault."""
    if not (is_canonical(J) and J.ndim == 2 and J.shape[1]):
        return False
    k, n = J.shape
    return (_vector(e, k) and (h is None or _vector(h, k)) and (g is None or _vector(g, n))
            and task_in_range(J, e, _EMPTY if h is None else h, _EMPTY if g is None else g,
                              MAX_MAGNITUDE, MIN_SCALE))


def check_real(name: str, value) -> float:
    """A real scalar (int or float, not bool), finite, of magnitude at most MAX_MAGNITUDE."""
    if type(value) is float:  # the common case, no array
        x = value
    else:
        a = as_float_array(name, value) if _is_real(value) or isinstance(value, np.ndarray) else None
        if a is None or a.ndim:
            raise DomainError(f"{name} must be a real number; got {value!r}")
        x = float(a)
    if not np.isfinite(x):
        raise DomainError(f"{name} must be finite; got {x}")
    if abs(x) > MAX_MAGNITUDE:
        raise DomainError(f"{name} must be of magnitude at most {MAX_MAGNITUDE:g} (MAX_MAGNITUDE); got {x:g}")
    return x


def check_positive(name: str, value) -> float:
    """A finite scalar > 0."""
    x = check_real(name, value)
    if x <= 0.0:
        raise DomainError(f"{name} must be > 0; got {x}")
    return x


def check_nonnegative(name: str, value) -> float:
    """A finite scalar >= 0."""
    x = check_real(name, value)
    if x < 0.0:
        raise DomainError(f"{name} must be >= 0; got {x}")
    return x


def check_damping(name: str, value, zero: bool = False) -> float:
    """A damping (unit of singular values) in [MIN_SCALE, MAX_MAGNITUDE], or 0 if ``zero``."""
    x = check_nonnegative(name, value) if zero else check_positive(name, value)
    if 0.0 < x < MIN_SCALE:
        raise DomainError(f"{name} must be {'0 or ' if zero else ''}at least {MIN_SCALE:g} (MIN_SCALE); got {x:g}")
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
