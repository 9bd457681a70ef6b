"""Matrix operators of the two papers: pseudo-inverses, the continuous inverse, projectors.

- :func:`pinv`, :func:`damped_pinv`: Moore-Penrose and damped least-squares inverses
  (seed 000 eqs. (31)-(32)).
- :func:`continuous_inverse`: J^(+)H of seed 000, Definition 5.3, eq. (40), evaluated on
  the buffer rows only; :func:`continuous_inverse_reference` follows Algorithms 1-2.
- :func:`projector`, :func:`norm_projector`, :func:`switched_projector`: P_e, P_||e||
  (seed 003 eq. (9)) and P_lambda (eq. (24)).

Shapes: J is (k, n) (k feature rows, n >= 1 degrees of freedom, k = 0 allowed), e and h
are (k,), the inverses are (n, k) and the projectors (n, n). Accepted data: real, finite,
|entries| <= MAX_MAGNITUDE, J zero or max |J| >= MIN_SCALE (:mod:`qpvfs.validation`);
results are finite, else :class:`~qpvfs.errors.QpvfsError` (a threshold rtol near 0
keeping a singular value whose inverse overflows).

The public functions run the kernels of :mod:`qpvfs.kernels.linalg` unless the numpy
reference is selected (:mod:`qpvfs.compiled`); the private ``_pinv``, ``_projector``...
are the reference.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.linalg import lapack

from qpvfs.activation import switching_weight
from qpvfs.compiled import compiled
from qpvfs.errors import BufferTooLargeError, DomainError, QpvfsError
from qpvfs.kernels import linalg as kernels
from qpvfs.scaling import unit_exponent
from qpvfs.validation import (
    as_activation,
    as_jacobian,
    as_vector,
    check_count,
    check_damping,
    check_nonnegative,
    check_thresholds,
)

__all__ = [
    "DEFAULT_MAX_BUFFER",
    "DEFAULT_MAX_REFERENCE_ROWS",
    "NORM_RTOL",
    "continuous_inverse",
    "continuous_inverse_reference",
    "coupling_matrices",
    "damped_pinv",
    "norm_projector",
    "pinv",
    "projector",
    "switched_projector",
]

#: Largest number b of buffer rows (0 < h < 1) the fast continuous inverse blends:
#: it inverts 2^b matrices, so b = 12 costs 4096 pseudo-inverses (a few ms).
DEFAULT_MAX_BUFFER = 12
#: Largest k the literal Algorithms 1-2 accept: they cost 2^k inverses and 3^k sums.
DEFAULT_MAX_REFERENCE_ROWS = 12


_EPS = float(np.finfo(float).eps)


def _default_rtol(shape: tuple[int, ...]) -> float:
    return max(shape[-2:]) * _EPS


@lru_cache(maxsize=None)
def _identity(n: int) -> np.ndarray:
    """The read-only n x n identity, built once per n (the projectors' I)."""
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def _svd(a: np.ndarray):
    """Thin SVD of one matrix or of a stack (..., k, n).

    One matrix goes straight to LAPACK's gesdd (half the call overhead of numpy's
    wrapper at k = 8, n = 6), with gesvd as the fallback should gesdd not converge.
    """
    if a.ndim > 2 or a.size == 0:
        return np.linalg.svd(a, full_matrices=False)
    for driver in (lapack.dgesdd, lapack.dgesvd):
        u, s, vt, info = driver(a, full_matrices=0)
        if info == 0:
            return u, s, vt
    raise QpvfsError(f"the SVD of a {a.shape} matrix did not converge (LAPACK info {info})")


def _inverse_factors(a: np.ndarray, rtol: float | None):
    """SVD of a stack (m, k, n) with 1/sigma where sigma is kept, 0 elsewhere."""
    u, s, vt = _svd(a)
    keep = s > (_default_rtol(a.shape) if rtol is None else rtol) * s[..., :1]
    return u, np.divide(1.0, s, out=np.zeros_like(s), where=keep), vt


def _rank_factors(a: np.ndarray, rtol: float | None):
    """Thin SVD of one (k, n) matrix cut to its numerical rank r: (k, r), (r,), (r, n)."""
    u, s, vt = _svd(a)
    if not s.size:
        return u, s, vt
    cutoff = (_default_rtol(a.shape) if rtol is None else rtol) * s[0]
    if s[-1] > cutoff:  # full rank, the common case: no cut
        return u, s, vt
    r = int(np.count_nonzero(s > cutoff))
    return u[:, :r], s[:r], vt[:r]


def _check_rtol(rtol) -> float | None:
    """A public ``rtol``: None (the default threshold) or a finite number >= 0."""
    return None if rtol is None else check_nonnegative("rtol", rtol)


def _pinv(a: np.ndarray, rtol: float | None) -> np.ndarray:
    """Pseudo-inverse of one (k, n) matrix, no input checks."""
    u, s, vt = _rank_factors(a, rtol)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is raised as an error by the callers
        return (vt.T / s) @ u.T


def _weighted_pinv_sum(stack: np.ndarray, weights: np.ndarray, rtol: float | None):
    """(sum_s w_s X_s, I - sum_s w_s X_s A_s) for a stack A (m, k, n), X_s = A_s^+ and w the
    ``weights`` (summing to 1), each as one (n, m r) x (m r, ...) product; X_s A_s is
    V_s V_s^T over the kept singular values (not the product: see :func:`_continuous_operators`)."""
    u, s_inv, vt = _inverse_factors(stack, rtol)
    m, r, n = vt.shape
    left = (vt * (weights[:, None] * s_inv)[:, :, None]).reshape(m * r, n).T
    kept = (vt * (weights[:, None] * (s_inv != 0.0))[:, :, None]).reshape(m * r, n).T
    return left @ u.transpose(0, 2, 1).reshape(m * r, -1), _identity(n) - kept @ vt.reshape(m * r, n)


def pinv(J, rtol: float | None = None) -> np.ndarray:
    """Moore-Penrose pseudo-inverse J^+ with an explicit singular-value threshold.

    Singular values sigma_i <= rtol * sigma_max are treated as zero. The default
    ``rtol = max(k, n) * machine epsilon`` (about 1.8e-15 for k = 8) is numpy's. A zero
    matrix has a zero pseudo-inverse.
    """
    rtol = _check_rtol(rtol)
    J = as_jacobian("J", J)
    return _finite_result("pinv(J)", _compiled_pinv(J, rtol) if compiled() else _pinv(J, rtol), rtol)


def _compiled(kernel, reference, out: np.ndarray, *args) -> np.ndarray:
    """``out`` filled by ``kernel(*args, out)``; the reference's result, or its error, where
    the kernel declines or LAPACK's gesdd does not converge (the reference then tries gesvd)."""
    try:
        if kernel(*args, out) in (None, kernels.OK):
            return out
    except np.linalg.LinAlgError:
        pass
    return reference()


def _compiled_pinv(J: np.ndarray, rtol: float | None) -> np.ndarray:
    return _compiled(kernels.pinv_into, lambda: _pinv(J, rtol), np.empty(J.shape[::-1]),
                     J, _default_rtol(J.shape) if rtol is None else rtol)


def _finite_result(what: str, out: np.ndarray, rtol: float | None) -> np.ndarray:
    """``out`` if finite: a kept singular value below ~1e-308 (rtol near 0) overflows its inverse."""
    if not np.isfinite(out).all():
        raise QpvfsError(f"{what} is not finite in float64: J has a singular value kept by "
                         f"rtol={rtol} whose inverse overflows; raise rtol")
    return out


def _damped_pinv(J: np.ndarray, eta: float, rtol: float | None = None) -> np.ndarray:
    """V diag(s / (s^2 + eta^2)) U^T from the SVD of J's nonzero rows (a zero row's column
    is zero), its singular values at or below :func:`pinv`'s cut (max(k, n) eps s_max)
    counted as 0: zero rows, and the rank deficiency of a rank-deficient J (an arm's 8 x 7
    camera task of rank 6), leave singular values of rounding size, ~eps ||J||, which
    s / eta^2 amplifies (at eta = 1e-9, up to 440x the result; at eta = 1e-6, 1e-4 of it,
    a noise that changes with h and read as a jump in a Table I sweep); ``rtol`` replaces
    that relative cut (a projected task's, :func:`qpvfs.hierarchy.methods.projected_rtol`)."""
    rows = np.flatnonzero(np.any(J != 0.0, axis=1))
    if rows.size < J.shape[0]:
        out = np.zeros(J.shape[::-1])
        if rows.size:
            out[:, rows] = _damped_pinv(J[rows], eta, rtol)
        return out
    u, s, vt = _svd(J)
    cut = (_default_rtol(J.shape) if rtol is None else rtol) * s[:1]
    gain = np.where(s > cut, s / (s * s + eta * eta), 0.0)
    return vt.T @ (gain[:, None] * u.T)


def damped_pinv(J, eta: float) -> np.ndarray:
    """Damped least-squares inverse J^dagger = V Sigma^dagger U^T, seed 000 eqs. (31)-(32).

    sigma_i^dagger = sigma_i / (sigma_i^2 + eta^2). ``eta`` >= 0 is in the unit of the
    singular values of J, 0 or in [MIN_SCALE, MAX_MAGNITUDE] (qpvfs.validation); eta = 0
    gives :func:`pinv`.
    """
    J = as_jacobian("J", J)
    eta = check_damping("eta", eta, zero=True)
    if not compiled():
        return _pinv(J, None) if eta == 0.0 else _damped_pinv(J, eta)
    if eta == 0.0:
        return _compiled_pinv(J, None)
    return _compiled(kernels.damped_pinv_into, lambda: _damped_pinv(J, eta), np.empty(J.shape[::-1]), J, eta)


@lru_cache(maxsize=None)
def _subset_table(b: int) -> np.ndarray:
    """Row s holds the bits of integer s: the subsets of b buffer rows, (2^b, b) bool."""
    return ((np.arange(2**b)[:, None] >> np.arange(b)) & 1).astype(bool)


def _continuous_subsets(J: np.ndarray, h: np.ndarray, max_buffer: int):
    """The subsets of :func:`continuous_inverse`: the stack (2^b, k, n) of H_{A u S} J and
    their weights (2^b,), summing to 1."""
    buffer = np.flatnonzero((h > 0.0) & (h < 1.0))
    b = buffer.size
    if b > max_buffer:
        raise BufferTooLargeError(
            f"continuous_inverse: {b} rows have 0 < h < 1, more than max_buffer={max_buffer}; "
            f"the cost grows as 2^b pseudo-inverses (raise max_buffer to allow it)"
        )
    rows, weights = _subset_rows(h, buffer)
    return rows[:, :, None] * J, weights


def _subset_rows(h: np.ndarray, buffer: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The binary activations (2^b, k) of the multilinear interpolation of (40) over the
    subsets S of the ``buffer`` rows (0 < h < 1), and their weights (2^b,)
    prod_{i in S} h_i prod_{i in B minus S} (1 - h_i), summing to 1."""
    subsets = _subset_table(buffer.size)
    hb = h[buffer]
    weights = np.where(subsets, hb, 1.0 - hb).prod(axis=1)
    rows = np.repeat((h >= 1.0).astype(float)[None, :], subsets.shape[0], axis=0)
    rows[:, buffer] = subsets
    return rows, weights


def _continuous_inverse(J: np.ndarray, h: np.ndarray, max_buffer: int, rtol) -> np.ndarray:
    """J^(+)H without input checks (see :func:`continuous_inverse`)."""
    stack, weights = _continuous_subsets(J, h, max_buffer)
    if weights.size == 1:
        return _pinv(stack[0], rtol)
    return _weighted_pinv_sum(stack, weights, rtol)[0]


def _continuous_operators(J: np.ndarray, h: np.ndarray, max_buffer: int, rtol):
    """(J^(+)H, I - J^(+)H J) without input checks, the projector of law (43) as
    sum_S w_S (I - (H_S J)^+ H_S J) = I - sum_S w_S V_S V_S^T (the weights sum to 1, and
    (H_S J)^+ J = (H_S J)^+ H_S J): within about eps of the exact one however ill
    conditioned the subsets, where I - J^(+)H J rounds to about kappa^2 eps."""
    stack, weights = _continuous_subsets(J, h, max_buffer)
    if weights.size > 1:
        return _weighted_pinv_sum(stack, weights, rtol)
    u, s, vt = _rank_factors(stack[0], rtol)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is raised by the caller
        return (vt.T / s) @ u.T, _identity(J.shape[1]) - vt.T @ vt


def continuous_inverse(J, h=None, *, max_buffer: int = DEFAULT_MAX_BUFFER, rtol=None):
    """Continuous inverse J^(+)H of seed 000, Definition 5.3, eq. (40).

    J^(+)H = sum over subsets P of prod_{i in P} h_i X_P is the unique multilinear
    polynomial in h that equals (H_P J)^+ at every binary H (Theorem 5.1). Rows with
    h = 0 or h = 1 fix their coordinate of the hypercube, so the polynomial is evaluated
    on the b buffer rows (0 < h < 1) alone, as the multilinear interpolation

        J^(+)H = sum_{S subset of B} prod_{i in S} h_i prod_{i in B minus S} (1 - h_i)
                 (H_{A union S} J)^+,

    with A the fully active rows: 2^b pseudo-inverses in one batched SVD, whatever k.

    Parameters
    ----------
    J : (k, n) task Jacobian.
    h : (k,) activations in [0, 1]; default all ones (then J^(+)H = J^+).
    max_buffer : cap on b, an integer >= 0 (a float, even 3.0, is refused); a larger b
        raises :class:`~qpvfs.errors.BufferTooLargeError`.
    rtol : singular-value threshold of each pseudo-inverse, as in :func:`pinv`.

    Returns
    -------
    (n, k) matrix; the law (43) is qdot = -gain J^(+)H e.
    """
    J = as_jacobian("J", J)
    h = as_activation("h", h, J.shape[0])
    max_buffer, rtol = check_count("max_buffer", max_buffer), _check_rtol(rtol)
    if compiled():
        out = _compiled(kernels.continuous_inverse_into, lambda: _continuous_inverse(J, h, max_buffer, rtol),
                        np.empty(J.shape[::-1]), J, h, max_buffer, _default_rtol(J.shape) if rtol is None else rtol)
    else:
        out = _continuous_inverse(J, h, max_buffer, rtol)
    return _finite_result("continuous_inverse(J, h)", out, rtol)


def coupling_matrices(J, rtol=None) -> list[np.ndarray]:
    """Coupling matrices X_P of seed 000, Definition 5.2, eq. (39), by Algorithm 2.

    X_P = (H_P J)^+ - sum over proper subsets Q of P of X_Q, with X_{} = 0. The list is
    indexed by the bit mask of P (bit i set when row i belongs to P), as the paper
    suggests; there are 2^k matrices of shape (n, k) and 3^k subtractions.
    """
    J, rtol = as_jacobian("J", J), _check_rtol(rtol)
    k = J.shape[0]
    X = [np.zeros((J.shape[1], k))]
    for mask in range(1, 2**k):
        rows = np.array([(mask >> i) & 1 for i in range(k)], dtype=float)
        x = _pinv(rows[:, None] * J, rtol)
        sub = (mask - 1) & mask
        while sub:
            x = x - X[sub]
            sub = (sub - 1) & mask
        X.append(x)
    return X


def continuous_inverse_reference(
    J, h=None, *, max_rows: int = DEFAULT_MAX_REFERENCE_ROWS, rtol=None
) -> np.ndarray:
    """J^(+)H by the literal Algorithms 1 and 2 of seed 000 (all 2^k subsets).

    Kept as the reference of :func:`continuous_inverse` in tests and benchmarks; its cost
    grows as 3^k, so ``k > max_rows`` raises :class:`~qpvfs.errors.BufferTooLargeError`.
    """
    J = as_jacobian("J", J)
    k = J.shape[0]
    h = as_activation("h", h, k)
    if k > check_count("max_rows", max_rows):
        raise BufferTooLargeError(
            f"continuous_inverse_reference: J has k={k} rows, more than max_rows={max_rows}; "
            f"Algorithms 1-2 cost 3^k operations"
        )
    X = coupling_matrices(J, rtol)
    R = np.zeros((J.shape[1], k))
    for mask, x in enumerate(X):
        prod = 1.0
        for i in range(k):
            if (mask >> i) & 1:
                prod *= h[i]
        R += prod * x
    return _finite_result("continuous_inverse_reference(J, h)", R, rtol)


def projector(J, rtol=None) -> np.ndarray:
    """Classical null-space projector P_e = I - J^+ J, seed 003 eq. (2); rank n - rank J."""
    rtol = _check_rtol(rtol)
    J = as_jacobian("J", J)
    return _finite_result("projector(J)", _compiled_projector(J, rtol) if compiled() else _projector(J, rtol), rtol)


def _projector(J: np.ndarray, rtol) -> np.ndarray:
    return _identity(J.shape[1]) - _pinv(J, rtol) @ J


def _compiled_projector(J: np.ndarray, rtol) -> np.ndarray:
    P = np.empty((J.shape[1], J.shape[1]))
    kernels.projector_into(_compiled_pinv(J, rtol), J, P)
    return P


#: ||J^T e|| / ||e|| at or below this fraction of ||J||_F counts as zero (see norm_projector).
NORM_RTOL = 1e-12


def _norm(e: np.ndarray) -> float:
    """||e||, computed on 2^-b e (exact) so that e^T e neither underflows nor overflows."""
    b = unit_exponent(float(np.abs(e).max(initial=0.0)))
    return math.ldexp(float(np.linalg.norm(np.ldexp(e, -b))), b)


def _norm_direction(J: np.ndarray, e: np.ndarray):
    """The norm task J_||e|| = e^T J / ||e|| (eq. (5)), with e rescaled to unit magnitude.

    e is scaled by a power of two, 2^-b e (exact in floating point), so that ||J^T e||^2
    neither underflows nor overflows for any e and J in the accepted range
    (qpvfs.validation). Returns w = J^T 2^-b e, ||w||^2, ||2^-b e||^2 and b, or None where
    J_||e|| vanishes: the test ||J^T e|| <= NORM_RTOL ||J||_F ||e|| is scale-invariant,
    and so is its evaluation.
    """
    b = unit_exponent(float(np.abs(e).max(initial=0.0)))
    e = np.ldexp(e, -b)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is the DomainError below
        w = J.T @ e
        w2 = float(w @ w)
        floor = (NORM_RTOL * np.linalg.norm(J) * np.linalg.norm(e)) ** 2
    if not w2 < math.inf:  # only a J beyond MAX_MAGNITUDE, on the unchecked path
        raise DomainError(f"e^T J J^T e overflows float64 (|J| up to {np.abs(J).max():.3g}, beyond "
                          f"MAX_MAGNITUDE): rescale the task")
    if w2 <= floor:
        return None
    return w, w2, float(e @ e), b


def _norm_projector(J: np.ndarray, e: np.ndarray) -> np.ndarray:
    direction = _norm_direction(J, e)
    if direction is None:
        return np.eye(J.shape[1])
    w, w2, _, _ = direction
    return _identity(J.shape[1]) - np.outer(w, w) / w2


def norm_projector(J, e) -> np.ndarray:
    """Large projection operator P_||e|| = I - J^T e e^T J / (e^T J J^T e), seed 003 eq. (9).

    The null-space projector of the 1 x n Jacobian J_||e|| = e^T J / ||e|| of the norm
    task (eq. (5)): symmetric, idempotent, of rank n - 1 (n where J_||e|| = 0).

    Singular set: at e = 0 or where J^T e = 0 the division of eq. (9) is 0/0. There
    J_||e|| is the zero row, whose Moore-Penrose inverse is zero, so P_||e|| = I (and the
    norm-task velocity (10) is zero). "Zero" means ||J^T e|| <= NORM_RTOL ||J||_F ||e||.
    """
    J = as_jacobian("J", J)
    e = as_vector("e", e, J.shape[0])
    if compiled():
        n = J.shape[1]
        return _compiled(kernels.norm_projector_into, lambda: _norm_projector(J, e), np.empty((n, n)), J, e)
    return _norm_projector(J, e)


def _blend_projectors(J: np.ndarray, e: np.ndarray, P_e: np.ndarray, lam: float) -> np.ndarray:
    """P_lambda = lam P_||e|| + (1 - lam) P_e (eq. (24)) from a computed P_e."""
    if lam == 0.0:
        return P_e
    P_norm = _norm_projector(J, e)
    return P_norm if lam == 1.0 else lam * P_norm + (1.0 - lam) * P_e


def switched_projector(J, e, e0: float, e1: float, rtol=None) -> np.ndarray:
    """P_lambda = lambda-bar P_||e|| + (1 - lambda-bar) P_e, seed 003 eq. (24).

    lambda-bar = :func:`~qpvfs.activation.switching_weight` (||e||, e0, e1): the large
    projector above e1, the classical one below e0, a convex blend in between.
    """
    J = as_jacobian("J", J)
    e = as_vector("e", e, J.shape[0])
    if not compiled():
        lam = switching_weight(_norm(e), e0, e1)
        rtol = _check_rtol(rtol)
        return _finite_result("switched_projector(J, e)", _blend_projectors(J, e, _projector(J, rtol), lam), rtol)
    lam = kernels.switching_weight(kernels.norm_of(e), *check_thresholds(e0, e1))  # ||e|| >= 0
    rtol = _check_rtol(rtol)
    P_e = _finite_result("switched_projector(J, e)", _compiled_projector(J, rtol), rtol)
    return _compiled(kernels.blend_into, lambda: _blend_projectors(J, e, P_e, lam), np.empty(P_e.shape), J, e, P_e, lam)
