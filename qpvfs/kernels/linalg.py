"""numba kernels of :mod:`qpvfs.operators`: pseudo-inverses, the continuous inverse, projectors.

A (k, n) task Jacobian A has A^+ = R^-1 Q^T from the Householder QR A_r = QR of its
nonzero rows A_r (of A_r^T when they are fewer than n), whenever that matrix has full rank.
The QR is used when it is certified so: kappa_F = ||R||_F ||R^-1||_F >= sigma_max /
sigma_min is at most :data:`KAPPA_QR` and ``rtol`` kappa_F <= 1/2, so that the reference
(an SVD cut at rtol sigma_max) keeps every singular value too; there the two agree to
about kappa eps (measured: below 4e-16 kappa_F, 4e-13 at the bound). Otherwise (a rank
deficiency, a row of activation 1e-100, a kept singular value near the cut) the kernels
take the reference's own SVD, LAPACK's gesdd (numba calls the copy scipy links, as
:func:`qpvfs.operators._svd` does: the same factors to the last bit) and its rank cut
sigma > rtol sigma_max, with the reference's BLAS products after it (scipy's OpenBLAS,
which gives numpy's products to the last bit here: tested on every scenario input), so
that ill-conditioned inputs, whose rounding decides ranks and jumps, see the reference's
rounding. At k = 8, n = 6 the QR costs about 0.3 us, gesdd 3.5 us.

Every kernel writes into arrays the caller allocates (an (n, k) inverse, an (n, n)
projector) and takes ``rtol`` as a number (the reference's default is
:func:`default_rtol`).
"""

from __future__ import annotations

import math

import numpy as np

from qpvfs.compiled import jit

__all__ = [
    "DECLINED",
    "KAPPA_QR",
    "OK",
    "blend_into",
    "continuous_inverse_into",
    "damped_pinv_into",
    "default_rtol",
    "extremes",
    "norm_direction",
    "norm_of",
    "norm_projector_into",
    "pinv_into",
    "projector_into",
    "switching_weight",
    "task_in_range",
]

#: Kernel status: done; or declined (too many buffer rows, an overflow): the caller runs
#: the numpy reference, which raises its error.
OK, DECLINED = 0, 1

EPS = float(np.finfo(float).eps)
#: Largest certified condition number kappa_F for which the QR replaces the SVD.
KAPPA_QR = 1e3
#: The same for the subsets of the continuous inverse: its projector I - J^(+)H J applies
#: each (H_S J)^+ to the whole J, where the reference's rounding grows as kappa^2 eps
#: (measured on the scenarios' inputs: 1e-11 at kappa 1e3, 5e-13 below 300).
KAPPA_QR_SUBSETS = 3e2
#: qpvfs.operators.NORM_RTOL (not imported: operators imports this module)
NORM_RTOL = 1e-12


@jit
def extremes(a: np.ndarray):
    """(min, max) of the entries of a non-empty array, both NaN if one entry is NaN (the
    range checks of :mod:`qpvfs.validation` in one pass)."""
    lo = hi = a.flat[0]
    for x in a.flat:
        if x != x:
            return x, x
        lo, hi = min(lo, x), max(hi, x)
    return lo, hi


@jit
def task_in_range(J, e, h, g, max_magnitude: float, min_scale: float) -> bool:
    """True when the entries of J, e and g are finite and of magnitude at most
    ``max_magnitude``, J is zero or its largest |entry| is at least ``min_scale``, and h
    lies in [0, 1] (:func:`qpvfs.validation.check_task`'s fast path: one pass over the four)."""
    top = 0.0
    for x in J.flat:
        if not abs(x) <= max_magnitude:
            return False
        top = max(top, abs(x))
    if 0.0 < top < min_scale:
        return False
    for a in (e, g):
        for x in a:
            if not abs(x) <= max_magnitude:
                return False
    for x in h:
        if not 0.0 <= x <= 1.0:
            return False
    return True


@jit
def default_rtol(k: int, n: int) -> float:
    """The reference's singular-value threshold max(k, n) eps (numpy's)."""
    return max(k, n) * EPS


@jit
def _nonzero_rows(A: np.ndarray, rows: np.ndarray) -> int:
    """Writes the indices of the rows of A with a nonzero entry into ``rows``; their count."""
    m = 0
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if A[i, j] != 0.0:
                rows[m] = i
                m += 1
                break
    return m


@jit
def qr_pinv_into(A: np.ndarray, rows: np.ndarray, m: int, rtol: float, out: np.ndarray,
                 kappa_max: float = KAPPA_QR) -> bool:
    """out (n, k) <- A^+ from the QR of the m rows ``rows`` of A (the others are zero).

    B = A_r (m >= n) or A_r^T (m < n), p x q with p >= q, is factored as QR by Householder
    reflections; B^+ = R^-1 Q^T. Returns False, ``out`` unspecified, unless the QR is
    certified (module docstring, with kappa_F <= ``kappa_max``): the caller then takes the SVD.
    """
    n = A.shape[1]
    tall = m >= n
    p, q = (m, n) if tall else (n, m)
    T = np.empty((q, p))  # T[j] is column j of B, then the reflector v_j below R's row j
    for j in range(q):
        for i in range(p):
            T[j, i] = A[rows[i], j] if tall else A[rows[j], i]
    tau = np.empty(q)
    for j in range(q):
        norm2 = 0.0
        for i in range(j, p):
            norm2 += T[j, i] * T[j, i]
        if norm2 == 0.0:
            return False
        x0 = T[j, j]
        alpha = -math.sqrt(norm2) if x0 >= 0.0 else math.sqrt(norm2)
        v0 = x0 - alpha
        tau[j] = -v0 / alpha
        for i in range(j + 1, p):
            T[j, i] /= v0
        T[j, j] = alpha  # R[j, j]; v_j[j] = 1 is implicit
        for c in range(j + 1, q):
            d = T[c, j]
            for i in range(j + 1, p):
                d += T[j, i] * T[c, i]
            d *= tau[j]
            T[c, j] -= d
            for i in range(j + 1, p):
                T[c, i] -= d * T[j, i]
    # R[r, c] = T[c, r] for r <= c; Y[c, :q] <- row c of R^-1 (back substitution)
    Y = np.zeros((q, p))
    r_norm2 = 0.0
    inv_norm2 = 0.0
    for c in range(q - 1, -1, -1):
        Y[c, c] = 1.0 / T[c, c]
        for r in range(c - 1, -1, -1):
            acc = 0.0
            for t in range(r + 1, c + 1):
                acc += T[t, r] * Y[t, c]
            Y[r, c] = -acc / T[r, r]
        for r in range(c + 1):
            r_norm2 += T[c, r] * T[c, r]
            inv_norm2 += Y[r, c] * Y[r, c]
    kappa = math.sqrt(r_norm2) * math.sqrt(inv_norm2)
    if not (kappa <= kappa_max and rtol * kappa <= 0.5):  # also false for NaN
        return False
    # row c of B^+ = R^-1 Q^T is Q applied to [row c of R^-1, 0]: reflectors q-1, ..., 0
    for j in range(q - 1, -1, -1):
        for c in range(q):
            d = Y[c, j]
            for i in range(j + 1, p):
                d += T[j, i] * Y[c, i]
            d *= tau[j]
            Y[c, j] -= d
            for i in range(j + 1, p):
                Y[c, i] -= d * T[j, i]
    out[:, :] = 0.0
    for i in range(m):
        for c in range(n):
            out[c, rows[i]] = Y[c, i] if tall else Y[i, c]
    return True


@jit
def svd_rank(A: np.ndarray, rtol: float):
    """Thin SVD u (k, r), s (r,), vt (r, n) of A cut to its numerical rank r (s > rtol
    s_max), by LAPACK's gesdd as :func:`qpvfs.operators._rank_factors`."""
    u, s, vt = np.linalg.svd(A, full_matrices=False)
    if s[-1] > rtol * s[0]:
        return np.ascontiguousarray(u), s, np.ascontiguousarray(vt)
    r = 0
    while s[r] > rtol * s[0]:
        r += 1
    return np.ascontiguousarray(u[:, :r]), s[:r].copy(), np.ascontiguousarray(vt[:r])


@jit
def _scaled_rows_t(vt: np.ndarray, s: np.ndarray) -> np.ndarray:
    """vt^T / s, (n, r)."""
    X = np.empty((vt.shape[1], vt.shape[0]))
    for j in range(vt.shape[0]):
        for c in range(vt.shape[1]):
            X[c, j] = vt[j, c] / s[j]
    return X


@jit
def _svd_pinv_into(A: np.ndarray, rtol: float, out: np.ndarray) -> None:
    """out <- (V_r / S_r) U_r^T by BLAS: :func:`qpvfs.operators._pinv` to the last bit
    (scipy's BLAS and numpy's give the same products here, as the tests check)."""
    u, s, vt = svd_rank(A, rtol)
    out[:, :] = np.dot(_scaled_rows_t(vt, s), u.T)


@jit
def pinv_into(A: np.ndarray, rtol: float, out: np.ndarray) -> None:
    """out (n, k) <- A^+, singular values at or below rtol sigma_max cut (a zero A: 0)."""
    rows = np.empty(A.shape[0], dtype=np.int64)
    m = _nonzero_rows(A, rows)
    if m == 0:
        out[:, :] = 0.0
    elif not qr_pinv_into(A, rows, m, rtol, out):
        _svd_pinv_into(A, rtol, out)


@jit
def damped_pinv_into(A: np.ndarray, eta: float, out: np.ndarray) -> None:
    """out (n, k) <- V diag(s / (s^2 + eta^2)) U^T, seed 000 eqs. (31)-(32) (gesdd)."""
    out[:, :] = 0.0
    if A.shape[0] == 0:
        return
    u, s, vt = np.linalg.svd(A, full_matrices=False)
    X = np.empty(u.shape[::-1])  # diag(s / (s^2 + eta^2)) U^T
    for j in range(s.size):
        f = s[j] / (s[j] * s[j] + eta * eta)
        for i in range(A.shape[0]):
            X[j, i] = f * u[i, j]
    out[:, :] = np.dot(vt.T, X)


@jit
def projector_into(M: np.ndarray, A: np.ndarray, P: np.ndarray) -> None:
    """P (n, n) <- I - M A, M (n, k), A (k, n): the null-space projector of a task whose
    inverse is M (M A by BLAS, as the reference: it cancels where M is large)."""
    n = A.shape[1]
    P[:, :] = 0.0
    if A.shape[0]:
        P[:, :] = -np.dot(M, A)
    for r in range(n):
        P[r, r] += 1.0


@jit
def _masked(J: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """H_S J for the 0/1 row weights ``inside`` (the reference's product, signed zeros included)."""
    A = np.empty(J.shape)
    for i in range(J.shape[0]):
        for c in range(J.shape[1]):
            A[i, c] = inside[i] * J[i, c]
    return A


@jit
def _subsets(h: np.ndarray, max_buffer: int):
    """The subsets S of the b buffer rows (0 < h < 1) as 0/1 row weights of H_{A u S}
    (2^b, k), and their weights prod_{i in S} h_i prod_{i not in S} (1 - h_i); None where
    b > max_buffer."""
    k = h.size
    b = 0
    for i in range(k):
        b += 0.0 < h[i] < 1.0
    if b > max_buffer:
        return None
    rows = np.empty((1 << b, k))
    weights = np.ones(1 << b)
    for mask in range(1 << b):
        bit = 0
        for i in range(k):
            if 0.0 < h[i] < 1.0:
                inside = (mask >> bit) & 1
                rows[mask, i] = inside
                weights[mask] *= h[i] if inside else 1.0 - h[i]
                bit += 1
            else:
                rows[mask, i] = 1.0 if h[i] >= 1.0 else 0.0
    return rows, weights


@jit
def _weighted_svd_sum_into(J, rows, weights, rtol, out) -> None:
    """out <- sum_S w_S (H_S J)^+ as :func:`qpvfs.operators._weighted_pinv_sum`: one SVD per
    subset and one (n, m r) x (m r, k) product, to the last bit."""
    k, n = J.shape
    m, r = rows.shape[0], min(k, n)
    left_t = np.empty((m * r, n))
    right = np.empty((m * r, k))
    for S in range(m):
        u, s, vt = np.linalg.svd(_masked(J, rows[S]), full_matrices=False)
        for j in range(r):
            f = weights[S] * (1.0 / s[j] if s[j] > rtol * s[0] else 0.0)
            for c in range(n):
                left_t[S * r + j, c] = vt[j, c] * f
            for i in range(k):
                right[S * r + j, i] = u[i, j]
    out[:, :] = np.dot(left_t.T, right)


@jit
def continuous_inverse_into(J: np.ndarray, h: np.ndarray, max_buffer: int, rtol: float, out: np.ndarray) -> int:
    """out (n, k) <- J^(+)H of seed 000 eq. (40) (:func:`qpvfs.operators.continuous_inverse`):
    the sum over the subsets S of the b buffer rows (0 < h < 1) of prod_{i in S} h_i
    prod_{i not in S} (1 - h_i) (H_{A u S} J)^+; DECLINED when b > max_buffer.

    Each (H_S J)^+ by the QR where certified; if one is not, the reference's SVDs for all.
    """
    found = _subsets(h, max_buffer)
    if found is None:
        return DECLINED
    rows, weights = found
    k, n = J.shape
    index = np.empty(k, dtype=np.int64)
    X = np.empty((n, k))
    out[:, :] = 0.0
    for S in range(rows.shape[0]):
        m = 0
        for i in range(k):
            if rows[S, i] != 0.0:
                index[m] = i
                m += 1
        if m and not qr_pinv_into(J, index, m, rtol, X, KAPPA_QR_SUBSETS):
            if rows.shape[0] == 1:
                _svd_pinv_into(_masked(J, rows[0]), rtol, out)
            else:
                _weighted_svd_sum_into(J, rows, weights, rtol, out)
            return OK
        if m:
            for c in range(n):
                for i in range(k):
                    out[c, i] += weights[S] * X[c, i]
    return OK


@jit
def _exponent(a: np.ndarray) -> int:
    """x such that max |a| 2^-x lies in [0.5, 1) (0 for a zero or empty array)."""
    top = 0.0
    for x in a:
        top = max(top, abs(x))
    return math.frexp(top)[1]


@jit
def _dot(a: np.ndarray, b: np.ndarray) -> float:
    acc = 0.0
    for i in range(a.size):
        acc += a[i] * b[i]
    return acc


@jit
def norm_of(e: np.ndarray) -> float:
    """||e|| computed on 2^-b e (:func:`qpvfs.operators._norm`)."""
    b = _exponent(e)
    acc = 0.0
    for x in e:
        y = math.ldexp(x, -b)
        acc += y * y
    return math.ldexp(math.sqrt(acc), b)


@jit
def norm_direction(J: np.ndarray, e: np.ndarray, w: np.ndarray):
    """The norm task of seed 003 eq. (5) (:func:`qpvfs.operators._norm_direction`):
    w <- J^T 2^-b e; returns (found, ||w||^2, ||2^-b e||^2, b), found 1, 0 where J_||e||
    vanishes, -1 where ||w||^2 overflows.

    The products are BLAS's, as numpy's: the norm law (8) is unstable at e = 0 and
    amplifies any difference of rounding along a run.
    """
    b = _exponent(e)
    es = np.empty(e.size)
    for i in range(e.size):
        es[i] = math.ldexp(e[i], -b)
    w[:] = 0.0
    if e.size:
        w[:] = np.dot(J.T, es)
    flat = np.ascontiguousarray(J).ravel()
    w2, e2 = np.dot(w, w), np.dot(es, es)
    floor = (NORM_RTOL * math.sqrt(np.dot(flat, flat)) * math.sqrt(e2)) ** 2
    if not w2 < math.inf:
        return -1, w2, e2, b
    return (1 if w2 > floor else 0), w2, e2, b


@jit
def norm_projector_into(J: np.ndarray, e: np.ndarray, P: np.ndarray) -> int:
    """P <- I - w w^T / ||w||^2, seed 003 eq. (9) (I where J^T e = 0); DECLINED on overflow."""
    n = J.shape[1]
    w = np.empty(n)
    found, w2, _, _ = norm_direction(J, e, w)
    if found < 0:
        return DECLINED
    for r in range(n):
        for c in range(n):
            P[r, c] = (1.0 if r == c else 0.0) - (w[r] * w[c] / w2 if found else 0.0)
    return OK


@jit
def _sigmoid(x: float, e0: float, e1: float) -> float:
    return 1.0 / (1.0 + math.exp(-12.0 * (x - e0) / (e1 - e0) + 6.0))


@jit
def switching_weight(norm_e: float, e0: float, e1: float) -> float:
    """lambda-bar of seed 003 eq. (25) (:func:`qpvfs.activation._switching_weight`)."""
    if norm_e <= e0:
        return 0.0
    if norm_e >= e1:
        return 1.0
    lam0, lam1 = _sigmoid(e0, e0, e1), _sigmoid(e1, e0, e1)
    return (_sigmoid(norm_e, e0, e1) - lam0) / (lam1 - lam0)


@jit
def blend_into(J: np.ndarray, e: np.ndarray, P_e: np.ndarray, lam: float, P: np.ndarray) -> int:
    """P <- lam P_||e|| + (1 - lam) P_e, seed 003 eq. (24) (P may be P_e); DECLINED on overflow."""
    if lam == 0.0:
        P[:, :] = P_e
        return OK
    n = J.shape[1]
    P_norm = np.empty((n, n))
    if norm_projector_into(J, e, P_norm) != OK:
        return DECLINED
    for r in range(n):
        for c in range(n):
            P[r, c] = P_norm[r, c] if lam == 1.0 else lam * P_norm[r, c] + (1.0 - lam) * P_e[r, c]
    return OK
