"""numba kernels of :mod:`qpvfs.operators`: pseudo-inverses, the continuous inverse, projectors.

A (k, n) task Jacobian A is factorised through its nonzero rows A_r: the Householder QR
B = QR of B = A_r (of A_r^T when they are fewer than n), then one of three paths, each
taken only where it is certified to make the reference's rank decision:

1. the QR alone, A^+ = R^-1 Q^T, when kappa_F = ||R||_F ||R^-1||_F (>= sigma_max /
   sigma_min) is at most :data:`KAPPA_QR` and ``rtol`` kappa_F <= 1/2 (the reference, an
   SVD cut at rtol sigma_max, keeps every singular value too); the projector A^+ A is I
   (tall) or Q_1 Q_1^T (wide), within eps whatever kappa;
2. else the one-sided Jacobi SVD of R (:func:`_jacobi`: QR-preconditioned, 2 to 5 sweeps,
   accurate for the small singular values that decide the rank), when every singular
   value is clearly kept (>= max(2 rtol, 1 / KAPPA_QR) sigma_max) or clearly cut (<= rtol
   sigma_max / :data:`CUT_MARGIN`): the rank-deficient tasks of a redundant arm (8x7 of
   rank 6, sigma_7 ~ 1e-17 sigma_max) and rows of activation 1e-200; the damped inverse
   (19) too, where kappa_eta <= :data:`KAPPA_DAMPED`;
3. else LAPACK's gesdd, the reference's own SVD (numba calls the copy scipy links, as
   :func:`qpvfs.operators._svd` does: the same factors to the last bit), its rank cut and
   its BLAS products after it (scipy's OpenBLAS, numpy's products to the last bit here):
   inputs whose rounding decides a rank or a jump (a singular value near the cut, kappa
   beyond KAPPA_QR) see the reference's rounding.

Agreement with the reference (tests/test_kernels_laws.py): identical on path 3; on paths
1-2 within (64 + 8 kappa) eps of each result's size, kappa = sigma_1 / sigma_r of the
matrix factorised (measured at most 4.3 kappa eps beyond kappa = 100, so 1e-12 up to
KAPPA_QR), and 64 (1 + kappa_eta) eps for the damped inverse: both sides are backward
stable, so they differ by their own rounding, which grows as kappa eps. Cost per call
(kernel entry included, next to numpy's 12 us svd of an 8x6 matrix): the QR path 1.3 us
at 8x6; at 8x7 of rank 6, the Jacobi path 6 us (5 sweeps), gesdd's 8 us.

hqp's null-space basis (:func:`null_space_into`) takes the same paths on A at unit scale,
plus one between 1 and 2: a QR whose trailing block R22 is at the rounding level
(||R22||_F <= min(rtol, max(k, n) eps) / CUT_MARGIN times R's largest column norm) and
whose R11 certifies as path 1 with ||R||_F in place of ||R11||_F (:func:`_trailing_cut`):
the arm's 8x7 task of rank 6 in 2 us, against 6 us by the Jacobi path and numpy's 14 us
full SVD. Its projector N N^T is within (64 + 8 kappa) eps of the reference's
(tests/test_hqp_reduced.py).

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
    "cascade_parts_into",
    "continuous_inverse_into",
    "continuous_operators_into",
    "damped_pinv_into",
    "default_rtol",
    "extremes",
    "factored_pinv_into",
    "norm_direction",
    "norm_of",
    "norm_projector_into",
    "null_projector_into",
    "pinv_into",
    "projector_into",
    "null_parts",
    "null_space_into",
    "sum_into",
    "switching_weight",
    "task_in_range",
]

#: Kernel status: done; or declined (too many buffer rows, an overflow): the caller runs
#: the numpy reference, which raises its error.
OK, DECLINED = 0, 1

EPS = float(np.finfo(float).eps)
#: Largest certified condition number kappa_F for which the QR replaces the SVD.
KAPPA_QR = 1e3
#: A singular value counts as cut, certified, at or below rtol sigma_max / CUT_MARGIN
#: (the reference's gesdd computes it to about eps sigma_max: the cut is max(k, n) eps).
CUT_MARGIN = 8.0
#: Largest kappa_eta = s_max / sqrt(s_min^2 + eta^2) for which the Jacobi SVD replaces
#: gesdd in the damped inverse (measured against it: within 70 kappa_eta eps, 2e-13 at the
#: bound; 1.4e-12 up to 100).
KAPPA_DAMPED = 30.0
#: Sweeps of the Jacobi SVD before it gives up (QR-preconditioned, it takes 2 to 5).
JACOBI_SWEEPS = 12
#: the smallest normal float64: below it a square has lost precision
_NORMAL = float(np.finfo(float).tiny)
#: qpvfs.operators.NORM_RTOL (not imported: operators imports this module)
NORM_RTOL = 1e-12


@jit
def sum_into(main: np.ndarray, secondary: np.ndarray, qdot: np.ndarray) -> bool:
    """qdot <- main + secondary, the three of one length (numpy's sums); whether every entry
    is finite (:func:`qpvfs.command.guarded_command`)."""
    finite = True
    for i in range(qdot.shape[0]):
        qdot[i] = main[i] + secondary[i]
        finite &= math.isfinite(qdot[i])
    return finite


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
def _householder(A, rows, m, T, tau) -> None:
    """Householder QR of B = A_r (m >= n) or A_r^T (m < n), p x q with p >= q, A_r the m
    rows ``rows`` of A: T[j] (q, p) holds R's column j down to the diagonal and the
    reflector v_j below it (v_j[j] = 1 implicit), tau[j] its factor (0: no reflection, a
    column already zero)."""
    n = A.shape[1]
    tall = m >= n
    p, q = (m, n) if tall else (n, m)
    for j in range(q):
        for i in range(p):
            T[j, i] = A[rows[i], j] if tall else A[rows[j], i]
    for j in range(q):
        norm2 = 0.0
        for i in range(j, p):
            norm2 += T[j, i] * T[j, i]
        tau[j] = 0.0
        if norm2 == 0.0:
            continue
        x0 = T[j, j]
        alpha = -math.sqrt(norm2) if x0 >= 0.0 else math.sqrt(norm2)
        v0 = x0 - alpha
        tau[j] = -v0 / alpha
        for i in range(j + 1, p):
            T[j, i] /= v0
        T[j, j] = alpha
        for c in range(j + 1, q):
            d = T[c, j]
            for i in range(j + 1, p):
                d += T[j, i] * T[c, i]
            d *= tau[j]
            T[c, j] -= d
            for i in range(j + 1, p):
                T[c, i] -= d * T[j, i]


@jit
def _r_inverse(T, q, rtol, Y) -> bool:
    """Y[:q, :q] (zeros on entry) <- R^-1 from :func:`_householder`'s T, by back
    substitution; True when certified: kappa_F = ||R||_F ||R^-1||_F <= KAPPA_QR and
    rtol kappa_F <= 1/2 (module docstring)."""
    for c in range(q):
        if T[c, c] == 0.0:
            return False
    r_norm2 = inv_norm2 = 0.0
    for c in range(q - 1, -1, -1):  # R[r, c] = T[c, r] for r <= c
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
    return kappa <= KAPPA_QR and rtol * kappa <= 0.5  # also false for NaN


@jit
def _apply_q(T, tau, p, q, Y) -> None:
    """Row c of Y (., p) <- Q [Y[c, :q], 0]: the reflectors q-1, ..., 0 of :func:`_householder`."""
    for j in range(q - 1, -1, -1):
        if tau[j] == 0.0:
            continue
        for c in range(Y.shape[0]):
            d = Y[c, j]
            for i in range(j + 1, p):
                d += T[j, i] * Y[c, i]
            d *= tau[j]
            Y[c, j] -= d
            for i in range(j + 1, p):
                Y[c, i] -= d * T[j, i]


@jit
def _jacobi(T, q, W, V, s) -> bool:
    """SVD R = V^T diag(s) U^T of the q x q triangle R of :func:`_householder` by one-sided
    Jacobi rotations on the rows of R (QR-preconditioned: a few sweeps): W <- V R, whose
    row j is s_j u_j^T; V orthogonal. Rows of norm below eps ||R||_F / 64 are left as they
    are (s_j that small is cut by :func:`_kept_floor`). False when the sweeps do not converge."""
    for j in range(q):
        for c in range(q):
            W[j, c] = T[c, j] if c >= j else 0.0
            V[j, c] = 1.0 if c == j else 0.0
    frobenius2 = 0.0
    for j in range(q):
        acc = 0.0
        for c in range(q):
            acc += W[j, c] * W[j, c]
        s[j] = acc
        frobenius2 += acc
    tol = math.sqrt(q) * EPS
    negligible = (EPS / 64.0) ** 2 * frobenius2  # rows below: zero, left alone (< eps s_max / 8)
    if not (0.0 < negligible and frobenius2 < math.inf):  # squares underflowing or overflowing
        return False
    for _ in range(JACOBI_SWEEPS):
        rotated = False
        for i in range(q - 1):
            for j in range(i + 1, q):
                if s[i] <= negligible or s[j] <= negligible:
                    continue
                d = 0.0
                for c in range(q):
                    d += W[i, c] * W[j, c]
                if not abs(d) > tol * math.sqrt(s[i] * s[j]):
                    continue
                rotated = True
                zeta = (s[j] - s[i]) / (2.0 * d)  # the rotation orthogonalising rows i and j
                if abs(zeta) < 1e150:
                    t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                else:
                    t = 0.5 / zeta
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                a = b = 0.0
                for c in range(q):
                    wi, wj = W[i, c], W[j, c]
                    W[i, c] = x = cs * wi - sn * wj
                    W[j, c] = y = sn * wi + cs * wj
                    a += x * x
                    b += y * y
                    vi, vj = V[i, c], V[j, c]
                    V[i, c] = cs * vi - sn * vj
                    V[j, c] = sn * vi + cs * vj
                s[i], s[j] = a, b
        if not rotated:
            for j in range(q):  # the norms again, scaled: a negligible row's square may underflow
                s[j] = norm_of(W[j])
            return True
    return False


@jit
def _kept_floor(s, q, rtol) -> float:
    """The floor above which the reference's cut s > rtol s_max keeps a singular value,
    certified: max(2 rtol, 1 / KAPPA_QR) s_max, provided every s_j is at least that (kept)
    or at most rtol s_max / CUT_MARGIN (cut); -1 when one lies between."""
    top = 0.0
    for j in range(q):
        top = max(top, s[j])
    floor = max(2.0 * rtol, 1.0 / KAPPA_QR) * top
    for j in range(q):
        if not (s[j] >= floor or s[j] <= rtol * top / CUT_MARGIN):
            return -1.0
    return floor if top > 0.0 else -1.0


@jit
def _scatter_into(A, rows, m, Y, weight, out) -> None:
    """out (n, k) += weight B^+ from the rows of Y = B^+ (q, p) (:func:`_householder`'s layout)."""
    n = A.shape[1]
    tall = m >= n
    for i in range(m):
        for c in range(n):
            out[c, rows[i]] += weight * (Y[c, i] if tall else Y[i, c])


@jit
def _column_space_into(T, tau, p, q, E, weight, Pi) -> None:
    """Pi (p, p) += weight sum_j (Q e_j)(Q e_j)^T over the rows e_j of E (., p), padded
    vectors of length q on entry (overwritten)."""
    _apply_q(T, tau, p, q, E)
    for r in range(p):
        for c in range(p):
            acc = 0.0
            for j in range(E.shape[0]):
                acc += E[j, r] * E[j, c]
            Pi[r, c] += weight * acc


@jit
def factored_pinv_into(A, rows, m, rtol, weight, out, Pi) -> bool:
    """out (n, k) += weight A^+ and, unless Pi is empty, Pi (n, n) += weight A^+ A (the
    projector onto A's row space), for A whose nonzero rows are the m ``rows``: by the QR
    B = QR (:func:`_householder`) where certified (A^+ from R^-1 Q^T, the projector I for a
    tall A, Q_1 Q_1^T for a wide one: error about eps whatever kappa), else by the Jacobi
    SVD of R (:func:`_jacobi`) where its rank is certified (:func:`_kept_floor`; the projector
    from the singular vectors). False, nothing added, otherwise: the caller takes gesdd."""
    n = A.shape[1]
    tall = m >= n
    p, q = (m, n) if tall else (n, m)
    T, tau, Y = np.empty((q, p)), np.empty(q), np.zeros((q, p))
    _householder(A, rows, m, T, tau)
    if _r_inverse(T, q, rtol, Y):
        _apply_q(T, tau, p, q, Y)
        _scatter_into(A, rows, m, Y, weight, out)
        if Pi.size and tall:
            for r in range(n):
                Pi[r, r] += weight
        elif Pi.size:
            E = np.zeros((q, p))
            for j in range(q):
                E[j, j] = 1.0
            _column_space_into(T, tau, p, q, E, weight, Pi)
        return True
    W, V, s = np.empty((q, q)), np.empty((q, q)), np.empty(q)
    if not _jacobi(T, q, W, V, s):
        return False
    floor = _kept_floor(s, q, rtol)
    if floor < 0.0:
        return False
    # B = (Q V^T) S U^T, so B^+ = sum_j u_j (Q v_j)^T / s_j with v_j row j of V, u_j = W[j] / s_j
    Y[:, :] = 0.0
    E = np.zeros((q, p))  # rows: the kept v_j (the wide case's column space)
    at = 0
    for j in range(q):
        if s[j] >= floor:
            f = 1.0 / (s[j] * s[j])
            for c in range(q):
                E[at, c] = V[j, c]
                for x in range(q):
                    Y[c, x] += W[j, c] * V[j, x] * f
            if Pi.size and tall:
                for a in range(n):
                    for b in range(n):
                        Pi[a, b] += weight * W[j, a] * W[j, b] * f
            at += 1
    _apply_q(T, tau, p, q, Y)
    _scatter_into(A, rows, m, Y, weight, out)
    if Pi.size and not tall:
        _column_space_into(T, tau, p, q, E[:at], weight, Pi)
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
    out[:, :] = 0.0
    if m and not factored_pinv_into(A, rows, m, rtol, 1.0, out, np.empty((0, 0))):  # no projector
        _svd_pinv_into(A, rtol, out)


@jit
def _jacobi_damped_into(A, rows, m, eta, out) -> bool:
    """out (n, k) <- A^dagger = sum_j v_j s_j / (s_j^2 + eta^2) u_j^T by the Jacobi SVD of
    the QR of A's m nonzero rows ``rows`` (out zero on entry), where certified:
    kappa_eta = s_max / sqrt(s_min^2 + eta^2) <= KAPPA_DAMPED. False otherwise."""
    n = A.shape[1]
    tall = m >= n
    p, q = (m, n) if tall else (n, m)
    T, tau, Y = np.empty((q, p)), np.empty(q), np.zeros((q, p))
    W, V, s = np.empty((q, q)), np.empty((q, q)), np.empty(q)
    _householder(A, rows, m, T, tau)
    if not _jacobi(T, q, W, V, s):
        return False
    top, low = s.max(), s.min()
    if not top <= KAPPA_DAMPED * math.sqrt(low * low + eta * eta):
        return False
    # B = (Q V^T) S U^T: B^dagger = sum_j u_j (Q v_j)^T s_j / (s_j^2 + eta^2), u_j = W[j] / s_j;
    # s_j at or below the reference's cut counted as 0
    cut = max(m, n) * EPS * top
    for j in range(q):
        if s[j] <= cut:
            continue
        f = 1.0 / (s[j] * s[j] + eta * eta)
        for c in range(q):
            for x in range(q):
                Y[c, x] += W[j, c] * V[j, x] * f
    _apply_q(T, tau, p, q, Y)
    _scatter_into(A, rows, m, Y, 1.0, out)
    return True


@jit
def damped_pinv_into(A: np.ndarray, eta: float, out: np.ndarray) -> None:
    """out (n, k) <- V diag(s / (s^2 + eta^2)) U^T, seed 000 eqs. (31)-(32), from A's nonzero
    rows: by the Jacobi SVD where certified (:func:`_jacobi_damped_into`), else by gesdd as
    the reference (:func:`qpvfs.operators._damped_pinv`)."""
    out[:, :] = 0.0
    rows = np.empty(A.shape[0], dtype=np.int64)
    m = _nonzero_rows(A, rows)
    if m == 0 or _jacobi_damped_into(A, rows, m, eta, out):
        return
    out[:, :] = 0.0
    A_r = np.empty((m, A.shape[1]))  # the nonzero rows, as the reference
    for i in range(m):
        A_r[i] = A[rows[i]]
    u, s, vt = np.linalg.svd(A_r, full_matrices=False)
    X = np.empty(u.shape[::-1])  # diag(s / (s^2 + eta^2)) U^T, s at or below the cut as 0
    cut = max(m, A.shape[1]) * EPS * (s[0] if s.size else 0.0)
    for j in range(s.size):
        f = s[j] / (s[j] * s[j] + eta * eta) if s[j] > cut else 0.0
        for i in range(m):
            X[j, i] = f * u[i, j]
    X = np.dot(vt.T, X)
    for i in range(m):
        for c in range(A.shape[1]):
            out[c, rows[i]] = X[c, i]


@jit
def null_projector_into(A: np.ndarray, rtol: float, P: np.ndarray) -> bool:
    """P (n, n) <- I - A^+ A, the projector onto null(A), from the QR or the Jacobi SVD of
    A's nonzero rows where :func:`factored_pinv_into` certifies them (within about eps,
    whatever kappa, on the QR path); False, P undefined, otherwise: the caller takes gesdd."""
    n = A.shape[1]
    P[:, :] = 0.0
    rows = np.empty(A.shape[0], dtype=np.int64)
    m = _nonzero_rows(A, rows)
    if m and not factored_pinv_into(A, rows, m, rtol, -1.0, np.zeros((n, A.shape[0])), P):
        return False
    for i in range(n):
        P[i, i] += 1.0
    return True


@jit
def _kappa_frobenius(T, Y, q) -> float:
    """||R||_F ||R^-1||_F from :func:`_r_inverse`'s T and Y (>= sigma_max / sigma_min)."""
    r_norm2 = inv_norm2 = 0.0
    for c in range(q):
        for r in range(c + 1):
            r_norm2 += T[c, r] * T[c, r]
            inv_norm2 += Y[r, c] * Y[r, c]
    return math.sqrt(r_norm2) * math.sqrt(inv_norm2)


@jit
def _trailing_cut(T, q, rtol, cut, Y):
    """(r, kappa) for the q x q triangle R of :func:`_householder`'s T, R = [R11 R12; 0 R22]
    with R22 (q - r square) the largest trailing block of Frobenius norm at most ``cut``
    times R's largest column norm (a lower bound on sigma_max), where the rank r is
    certified: sigma_{r+1} <= ||R22||_F, sigma_r >= 1 / ||R11^-1||_F and sigma_max <=
    ||R||_F, so kappa = ||R||_F ||R11^-1||_F certifies as :func:`_r_inverse`'s. (-1, 0)
    otherwise, also where the squares underflow. Y[:r, :r] <- R11^-1 (Y zeros on entry)."""
    column = total = 0.0
    for c in range(q):
        acc = 0.0
        for i in range(c + 1):
            acc += T[c, i] * T[c, i]
        column, total = max(column, acc), total + acc
    limit = cut * cut * column
    if not (_NORMAL <= limit and total < math.inf):
        return -1, 0.0
    tail, r = 0.0, q
    for j in range(q - 1, 0, -1):  # tail: ||R[j:, j:]||_F^2, row j of R being T[j:, j]
        for c in range(j, q):
            tail += T[c, j] * T[c, j]
        if tail > limit:
            break
        r = j
    if r == q or not _r_inverse(T, r, rtol, Y):
        return -1, 0.0
    inv_norm2 = 0.0
    for c in range(r):
        for i in range(c + 1):
            inv_norm2 += Y[i, c] * Y[i, c]
    kappa = math.sqrt(total) * math.sqrt(inv_norm2)
    return (r, kappa) if kappa <= KAPPA_QR and rtol * kappa <= 0.5 else (-1, 0.0)


@jit
def _rows_qr(K, d):
    """(T, tau): :func:`_householder`'s QR of K[:d]^T (n, d), d < n."""
    T, tau = np.empty((d, K.shape[1])), np.empty(d)
    _householder(K, np.arange(d), d, T, tau)
    return T, tau


@jit
def _q_columns_into(T, tau, p, q, first, out) -> None:
    """Row i of ``out`` (., p) <- Q e_{first + i}: columns of :func:`_householder`'s Q."""
    out[:, :] = 0.0
    for i in range(out.shape[0]):
        out[i, first + i] = 1.0
    _apply_q(T, tau, p, q, out)


@jit
def _unit_scaled(A: np.ndarray) -> np.ndarray:
    """A 2^-b, b the exponent of its largest |entry| (in [0.5, 1) after; exact)."""
    top = 0.0
    for x in A.flat:
        top = max(top, abs(x))
    b = math.frexp(top)[1]
    B = np.empty(A.shape)
    for i in range(A.shape[0]):
        for c in range(A.shape[1]):
            B[i, c] = math.ldexp(A[i, c], -b)
    return B


@jit
def null_space_into(A: np.ndarray, rtol: float, Nt: np.ndarray):
    """Rows r.. of Nt (n, n) <- N^T, an orthonormal basis of the null space of A (k, n), r
    the reference's numerical rank: the count of the singular values s > rtol s_max of
    ``np.linalg.svd(A)`` (0 for a zero A: N = I), A finite. Returns (r, kappa), kappa = s_max / s_r
    (on the QR paths its bound ||R||_F ||R11^-1||_F; 1 for r = 0): the accuracy of N, whose
    directions are known to about kappa eps. Rows before r are left undefined.

    From the QR of A's nonzero rows at unit scale, as :func:`factored_pinv_into`, where certified: rank
    q by the QR alone (tall: N empty; wide: N = Q's last n - m columns), or the rank r < q
    of a triangle R = [R11 R12; 0 R22] whose trailing block R22 is at the rounding level
    (:func:`_trailing_cut`: the rank-deficient arm's 8 x 7; tall: N spans [-R11^-1 R12; I],
    wide: Q's last n - r columns); else by the Jacobi SVD of R (:func:`_kept_floor`; tall:
    the complement of the kept right singular vectors, wide: Q times the cut ones and Q's
    last n - m columns); else by the reference itself, LAPACK's gesdd of A and its full
    V^T (the same bits as numpy's). N may differ from the reference's by a rotation: the
    projectors N N^T agree, to (64 + 8 kappa) eps."""
    k, n = A.shape
    B = _unit_scaled(A)  # exact; no square overflows (data to 1e150)
    rows = np.empty(k, dtype=np.int64)
    m = _nonzero_rows(B, rows)
    if m == 0:
        Nt[:, :] = 0.0
        for i in range(n):
            Nt[i, i] = 1.0
        return 0, 1.0
    tall = m >= n
    p, q = (m, n) if tall else (n, m)
    T, tau, Y = np.empty((q, p)), np.empty(q), np.zeros((q, p))
    _householder(B, rows, m, T, tau)
    r, kappa = q, 0.0
    if _r_inverse(T, q, rtol, Y):
        kappa = _kappa_frobenius(T, Y, q)
    else:  # a trailing block of R at the rounding level?
        Y[:, :] = 0.0
        r, kappa = _trailing_cut(T, q, rtol, min(rtol, default_rtol(k, n)) / CUT_MARGIN, Y)
    if r > 0:
        if not tall:
            _q_columns_into(T, tau, p, q, r, Nt[r:])
        elif r < n:  # N spans the columns of [-R11^-1 R12; I]
            K = np.zeros((n - r, n))
            for j in range(n - r):
                for i in range(r):
                    acc = 0.0
                    for c in range(i, r):
                        acc += Y[i, c] * T[r + j, c]  # R12[c, j] = T[r + j, c]
                    K[j, i] = -acc
                K[j, r + j] = 1.0
            T2, tau2 = _rows_qr(K, n - r)
            _q_columns_into(T2, tau2, n, n - r, 0, Nt[r:])  # Q's first n - r columns span them
        return r, kappa
    W, V, s = np.empty((q, q)), np.empty((q, q)), np.empty(q)
    if _jacobi(T, q, W, V, s):
        floor = _kept_floor(s, q, rtol)
        if floor >= 0.0:
            # tall: A_r = Q V^T W, the kept right singular vectors u_j = W[j] / s_j; wide:
            # A_r = W^T V [I 0] Q^T, the right singular vectors Q [v_j; 0], v_j row j of V
            K, r, top, low = np.zeros((q, n)), 0, 0.0, math.inf
            for j in range(q):
                if s[j] >= floor:
                    top, low = max(top, s[j]), min(low, s[j])
                    r += 1
            at = 0 if tall else r  # wide: the cut v_j, as rows r.. of Nt
            for j in range(q):
                if tall and s[j] >= floor:
                    for c in range(n):
                        K[at, c] = W[j, c] / s[j]
                    at += 1
                elif not tall and s[j] < floor:
                    Nt[at, :] = 0.0
                    for c in range(q):
                        Nt[at, c] = V[j, c]
                    at += 1
            if tall and r < n:  # Q's columns from r on complete the kept ones
                T2, tau2 = _rows_qr(K, r)
                _q_columns_into(T2, tau2, n, r, r, Nt[r:])
            elif not tall:
                for i in range(q, p):
                    Nt[i, :] = 0.0
                    Nt[i, i] = 1.0
                _apply_q(T, tau, p, q, Nt[r:])
            return r, (top / low if r else 1.0)
    u, s, vt = np.linalg.svd(A)
    r = 0
    while r < s.size and s[r] > rtol * s[0]:
        r += 1
    Nt[r:] = vt[r:]
    return r, (s[0] / s[r - 1] if r else 1.0)


@jit
def null_parts(Nt: np.ndarray, x: np.ndarray, g: np.ndarray):
    """(x - N N^T x, N N^T g) for Nt = N^T (d, n) with orthonormal rows: the two parts of
    an hqp cascade's command, qdot_1 + N N^T (g - qdot_1) (:meth:`qpvfs.formulations.hqp.Hqp.split`)."""
    main, secondary = x.copy(), np.zeros(x.size)
    for j in range(Nt.shape[0]):
        a = b = 0.0
        for c in range(x.size):
            a += Nt[j, c] * x[c]
            b += Nt[j, c] * g[c]
        for c in range(x.size):
            main[c] -= a * Nt[j, c]
            secondary[c] += b * Nt[j, c]
    return main, secondary


@jit
def cascade_parts_into(M: np.ndarray, rtol: float, first: np.ndarray, g: np.ndarray, Nt: np.ndarray, out: np.ndarray):
    """An hqp cascade without hard rows once level 1 gave ``first`` (one call for
    :meth:`qpvfs.formulations.hqp.Hqp.split`): Nt <- M's null space by :func:`null_space_into`
    (rows r..), out[0], out[1] <- :func:`null_parts` (the main part first - N N^T first, the
    part due to g N N^T g). Returns (r, kappa) as :func:`null_space_into`."""
    r, kappa = null_space_into(M, rtol, Nt)
    out[0], out[1] = null_parts(Nt[r:], first, g)
    return r, kappa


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
def _weighted_svd_sum_into(J, rows, weights, rtol, out, P) -> None:
    """(out, P) <- (sum_S w_S (H_S J)^+, I - sum_S w_S V_S V_S^T) as
    :func:`qpvfs.operators._weighted_pinv_sum` (one gesdd per subset, one (n, m r) product
    for each): the reference to the last bit."""
    k, n = J.shape
    m, r = rows.shape[0], min(k, n)
    left_t = np.empty((m * r, n))
    kept_t = np.empty((m * r, n))
    vts = np.empty((m * r, n))
    right = np.empty((m * r, k))
    for S in range(m):
        u, s, vt = np.linalg.svd(_masked(J, rows[S]), full_matrices=False)
        for j in range(r):
            keep = s[j] > rtol * s[0]
            f = weights[S] * (1.0 / s[j] if keep else 0.0)
            for c in range(n):
                left_t[S * r + j, c] = vt[j, c] * f
                kept_t[S * r + j, c] = vt[j, c] * (weights[S] * keep)
                vts[S * r + j, c] = vt[j, c]
            for i in range(k):
                right[S * r + j, i] = u[i, j]
    out[:, :] = np.dot(left_t.T, right)
    if P.size:
        P[:, :] = -np.dot(kept_t.T, vts)
        for c in range(n):
            P[c, c] += 1.0


@jit
def _single_svd_into(A, rtol, out, P) -> None:
    """(out, P) <- (A^+, I - V_r V_r^T) by one gesdd, as the reference's b = 0 case."""
    u, s, vt = svd_rank(A, rtol)
    out[:, :] = np.dot(_scaled_rows_t(vt, s), u.T)
    if P.size:
        P[:, :] = -np.dot(vt.T, vt)
        for c in range(A.shape[1]):
            P[c, c] += 1.0


@jit
def continuous_operators_into(J, h, max_buffer: int, rtol: float, out, P) -> int:
    """(out (n, k), P (n, n)) <- (J^(+)H, I - J^(+)H J) of seed 000 eq. (40)
    (:func:`qpvfs.operators._continuous_operators`): out is the sum over the subsets S of
    the b buffer rows (0 < h < 1) of w_S (H_{A u S} J)^+, w_S = prod_{i in S} h_i
    prod_{i not in S} (1 - h_i), and P = I - sum_S w_S (H_S J)^+ H_S J; DECLINED when b >
    max_buffer. An empty P (0, 0): the inverse alone.

    Each subset by :func:`factored_pinv_into` where certified; if one is not, the
    reference's SVDs for all.
    """
    found = _subsets(h, max_buffer)
    if found is None:
        return DECLINED
    rows, weights = found
    k, n = J.shape
    index = np.empty(k, dtype=np.int64)
    out[:, :] = 0.0
    P[:, :] = 0.0  # (P empty: no projector)
    for S in range(rows.shape[0]):
        m = 0
        for i in range(k):
            if rows[S, i] != 0.0:
                index[m] = i
                m += 1
        if m and not factored_pinv_into(J, index, m, rtol, weights[S], out, P):
            if rows.shape[0] == 1:
                _single_svd_into(_masked(J, rows[0]), rtol, out, P)
            else:
                _weighted_svd_sum_into(J, rows, weights, rtol, out, P)
            return OK
    for r in range(P.shape[0]):  # P held sum_S w_S (H_S J)^+ H_S J
        for c in range(n):
            P[r, c] = (1.0 if r == c else 0.0) - P[r, c]
    return OK


@jit
def continuous_inverse_into(J: np.ndarray, h: np.ndarray, max_buffer: int, rtol: float, out: np.ndarray) -> int:
    """out (n, k) <- J^(+)H of seed 000 eq. (40) (:func:`qpvfs.operators.continuous_inverse`),
    by :func:`continuous_operators_into` without the projector; DECLINED when b > max_buffer."""
    return continuous_operators_into(J, h, max_buffer, rtol, out, np.empty((0, 0)))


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
