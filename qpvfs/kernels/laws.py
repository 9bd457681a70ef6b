"""numba kernels of the closed-form laws (:mod:`qpvfs.laws.seed000`, :mod:`qpvfs.laws.seed003`).

Each computes one law's command in a single call: ``kernel(J, e, h, g, *params, qdot,
secondary, P) -> status``, with ``g`` of size 0 for no secondary motion and the outputs
(n,), (n,), (n, n) allocated by the caller. It returns OK, or DECLINED (a non-finite
command, more buffer rows than allowed, an overflow) and the law then runs its numpy
reference, which raises the reference's error. The operators are those of
:mod:`qpvfs.kernels.linalg`, in the reference's order of operations wherever an SVD is
taken.
"""

from __future__ import annotations

import math

import numpy as np

from qpvfs.compiled import jit
from qpvfs.kernels.linalg import (
    DECLINED,
    OK,
    _nonzero_rows,
    blend_into,
    continuous_operators_into,
    damped_pinv_into,
    default_rtol,
    factored_pinv_into,
    norm_direction,
    norm_of,
    pinv_into,
    projector_into,
    svd_rank,
    switching_weight,
)

__all__ = ["classical", "continuous", "inverse", "norm", "row_task_into", "switched"]

#: :class:`qpvfs.laws.seed003._SwitchedLaw` kinds: the main part of eqs. (27), (29), (31)
NORM_SWITCHED, LARGE_PROJECTION, ADAPTIVE = 0, 1, 2


@jit
def _finish(P: np.ndarray, g: np.ndarray, qdot: np.ndarray, secondary: np.ndarray) -> int:
    """qdot (holding the main part) += secondary = P g (0 without g, P g by BLAS as numpy's);
    DECLINED unless qdot is finite."""
    secondary[:] = 0.0
    if g.size:
        secondary[:] = np.dot(P, g)
    for r in range(qdot.size):
        qdot[r] += secondary[r]
        if not math.isfinite(qdot[r]):
            return DECLINED
    return OK


@jit
def _active(J: np.ndarray, e: np.ndarray, h: np.ndarray):
    """(HJ, He), seed 000 eq. (9)."""
    k, n = J.shape
    A = np.empty((k, n))
    ee = np.empty(k)
    for i in range(k):
        ee[i] = h[i] * e[i]
        for c in range(n):
            A[i, c] = h[i] * J[i, c]
    return A, ee


@jit
def row_task_into(J, e, jac_rows, err_rows, gain: float, M, r) -> bool:
    """M <- diag(jac_rows) J, r <- -gain diag(err_rows) e: :func:`qpvfs.task.row_task`'s
    arrays by numpy's floating-point operations (the same bits); False, nothing written,
    unless e, jac_rows, err_rows and r have J's k rows and M is J's shape."""
    k, n = J.shape
    if not (e.shape[0] == jac_rows.shape[0] == err_rows.shape[0] == r.shape[0] == k and M.shape == J.shape):
        return False
    for i in range(k):
        r[i] = -gain * (err_rows[i] * e[i])
        for c in range(n):
            M[i, c] = jac_rows[i] * J[i, c]
    return True


@jit
def _classical_into(A: np.ndarray, e: np.ndarray, gain: float, main: np.ndarray, P: np.ndarray) -> None:
    """main <- -gain A^+ e, P <- I - A^+ A, seed 003 eq. (2): by the QR where certified (P
    from its Q), else by the SVD as the reference (((e U_r) / S_r) V_r^T and I - V_r^T V_r,
    its BLAS products)."""
    k, n = A.shape
    rows = np.empty(k, dtype=np.int64)
    m = _nonzero_rows(A, rows)
    M = np.zeros((n, k))
    P[:, :] = 0.0
    if m and factored_pinv_into(A, rows, m, default_rtol(k, n), 1.0, M, P):
        for c in range(n):
            acc = 0.0
            for i in range(m):
                acc += M[c, rows[i]] * e[rows[i]]
            main[c] = -gain * acc
            for r in range(n):
                P[c, r] = (1.0 if c == r else 0.0) - P[c, r]
        return
    main[:] = 0.0
    if m:
        u, s, vt = svd_rank(A, default_rtol(k, n))
        main[:] = np.dot(np.dot(e, u) / s, vt)
        main *= -gain
        P[:, :] = -np.dot(vt.T, vt)
    for r in range(n):
        P[r, r] += 1.0


@jit
def classical(J, e, h, g, gain, norm_gain, qdot, secondary, P) -> int:
    """Seed 003 eqs. (1)-(2) on (HJ, He): qdot = -gain J^+ e + (I - J^+ J) g; ``norm_gain``:
    the gain is gain ||He|| (:class:`qpvfs.laws.seed003.Classical`)."""
    A, ee = _active(J, e, h)
    if norm_gain:
        gain *= math.sqrt(_dot(ee, ee))
    _classical_into(A, ee, gain, qdot, P)
    return _finish(P, g, qdot, secondary)


@jit
def _dot(a, b) -> float:
    acc = 0.0
    for i in range(a.size):
        acc += a[i] * b[i]
    return acc


@jit
def _norm_velocity_into(w, w2, e2, b, gain, out) -> None:
    """out <- -gain ||e||^2 J^T e / (e^T J J^T e), seed 003 eq. (10), from the norm direction."""
    f = -gain * e2 / w2
    for c in range(w.size):
        out[c] = math.ldexp(f * w[c], b)


@jit
def norm(J, e, h, g, gain, qdot, secondary, P) -> int:
    """Seed 003 eqs. (8), (10) on (HJ, He): qdot = qdot_||e|| + P_||e|| g."""
    A, ee = _active(J, e, h)
    n = J.shape[1]
    w = np.empty(n)
    found, w2, e2, b = norm_direction(A, ee, w)
    if found < 0:
        return DECLINED
    for r in range(n):
        qdot[r] = 0.0
        for c in range(n):
            P[r, c] = (1.0 if r == c else 0.0) - (w[r] * w[c] / w2 if found else 0.0)
    if found:
        _norm_velocity_into(w, w2, e2, b, gain, qdot)
    return _finish(P, g, qdot, secondary)


@jit
def switched(J, e, h, g, gain, e0, e1, kind, qdot, secondary, P) -> int:
    """Seed 003 eqs. (24)-(31) on (HJ, He): the main part of (27), (29) or (31) (``kind``)
    and P_lambda = lambda-bar P_||e|| + (1 - lambda-bar) P_e."""
    A, ee = _active(J, e, h)
    n = J.shape[1]
    norm_e = norm_of(ee)
    lam = switching_weight(norm_e, e0, e1)
    P_e = np.empty((n, n))
    _classical_into(A, ee, gain, qdot, P_e)
    if kind == ADAPTIVE:
        beta = 1.0 - lam + norm_e * lam
        for c in range(n):
            qdot[c] *= beta
    elif kind == NORM_SWITCHED and lam != 0.0:
        w = np.empty(n)
        velocity = np.zeros(n)
        found, w2, e2, b = norm_direction(A, ee, w)
        if found < 0:
            return DECLINED
        if found:
            _norm_velocity_into(w, w2, e2, b, gain, velocity)
        for c in range(n):
            qdot[c] = lam * velocity[c] + (1.0 - lam) * qdot[c]
    if blend_into(A, ee, P_e, lam, P) != OK:
        return DECLINED
    return _finish(P, g, qdot, secondary)


@jit
def inverse(J, e, h, g, gain, jac_binary, err_binary, eta, qdot, secondary, P) -> int:
    """Seed 000 eqs. (17)-(21): qdot = -gain A^inv V e + (I - A^inv A) g, A = diag(jac) J,
    V = diag(err), jac and err h or its binary H^ (``*_binary``); A^inv is A^+, or the
    damped inverse of eqs. (31)-(32) when eta > 0 (law (19))."""
    k, n = J.shape
    A = np.empty((k, n))
    for i in range(k):
        weight = (1.0 if h[i] != 0.0 else 0.0) if jac_binary else h[i]
        for c in range(n):
            A[i, c] = weight * J[i, c]
    A_inv = np.empty((n, k))
    if eta > 0.0:
        damped_pinv_into(A, eta, A_inv)
    else:
        pinv_into(A, default_rtol(k, n), A_inv)
    M = np.empty((n, k))
    for i in range(k):
        weight = (1.0 if h[i] != 0.0 else 0.0) if err_binary else h[i]
        for c in range(n):
            M[c, i] = A_inv[c, i] * weight
    qdot[:] = 0.0
    if k:
        qdot[:] = -gain * np.dot(M, e)
    projector_into(A_inv, A, P)
    return _finish(P, g, qdot, secondary)


@jit
def continuous(J, e, h, g, gain, max_buffer, qdot, secondary, P) -> int:
    """Seed 000 eq. (43): qdot = -gain J^(+)H e + (I - J^(+)H J) g."""
    k, n = J.shape
    M = np.empty((n, k))
    if continuous_operators_into(J, h, max_buffer, default_rtol(k, n), M, P) != OK:
        return DECLINED
    for c in range(n):
        acc = 0.0
        for i in range(k):
            acc += M[c, i] * e[i]
        qdot[c] = -gain * acc
    return _finish(P, g, qdot, secondary)
