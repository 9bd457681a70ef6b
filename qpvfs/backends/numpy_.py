"""The ``numpy`` reference backend: exact null-space solution, no iterative solver.

Among all minimisers it returns the one of minimum norm, as a pseudo-inverse does; so a
cascade of least-squares levels on it is exact lexicographic least squares. A reduced
Hessian that is numerically positive definite (see :data:`PD_FACTOR`) is solved by
Cholesky, so that a small ridge or damping is kept; a singular one by least squares, which
treats a ridge below its rounding as zero (the range where the damping of law (19) is
kept: docs/backends.md, numpy). Inequality
rows with ``l == u`` are equalities; the other inequalities must be inactive at the
equality-constrained optimum (a reference, not an active-set solver): if one is violated
the solve fails with status ``"inequality active"``.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.lapack import dpocon

from qpvfs.backends.base import QP, Backend, Solution

__all__ = ["NumpyBackend"]

#: a Hessian counts as positive definite when LAPACK's estimate of its reciprocal condition
#: number exceeds PD_FACTOR n eps (the measurements behind it: docs/backends.md, numpy)
PD_FACTOR = 2.0
_EPS = float(np.finfo(float).eps)


class NumpyBackend(Backend):
    """Null-space method with SVD rank decisions at relative tolerance ``rtol``."""

    name = "numpy"
    complementary = True
    defaults = {"rtol": 1e-12, "feas_tol": 1e-9, "residual_rtol": 1e-6}

    def _solve(self, qp: QP) -> Solution:
        start = time.perf_counter()
        A, b = _equalities(qp)
        x, y, status = _null_space(qp.P, qp.q, A, b, self.settings["rtol"],
                                   self.settings["residual_rtol"])
        z = np.zeros(qp.n_in)
        if status == "solved" and qp.n_in:
            Cx, tol = qp.C @ x, self.settings["feas_tol"]
            if np.any(Cx < qp.l - tol) or np.any(Cx > qp.u + tol):
                status = "inequality active"
        if status != "solved":
            self.fail(qp, status)
        return Solution(x, y[: qp.n_eq], z, status, 1, (time.perf_counter() - start) * 1e6,
                        self.name)


def _equalities(qp: QP) -> tuple[np.ndarray, np.ndarray]:
    """Equality rows of ``qp``: ``A x = b`` plus the inequality rows with ``l == u``."""
    A = qp.A if qp.n_eq else np.zeros((0, qp.n))
    b = qp.b if qp.n_eq else np.zeros(0)
    if qp.n_in:
        tight = qp.l == qp.u
        A, b = np.vstack([A, qp.C[tight]]), np.concatenate([b, qp.l[tight]])
    return A, b


def _null_space(P, q, A, b, rtol: float, residual_rtol: float):
    """Minimum-norm minimiser of 1/2 x'Px + q'x on {Ax = b}, its duals and a status.

    Singular values of A, and of a singular reduced Hessian, at or below ``rtol`` times the
    largest count as zero; a residual above ``residual_rtol`` (relative) means an
    infeasible or unbounded problem.
    """
    n = q.shape[0]
    if A.shape[0]:
        U, s, Vt = np.linalg.svd(A)
        r = int(np.sum(s > rtol * s[0]))
        xp = Vt[:r].T @ ((U[:, :r].T @ b) / s[:r])
        if _large(A @ xp - b, s[0] * np.linalg.norm(xp) + np.linalg.norm(b), residual_rtol):
            return xp, np.zeros(A.shape[0]), "primal infeasible"
        N = Vt[r:].T
    else:
        xp, N = np.zeros(n), np.eye(n)
    H, g = N.T @ P @ N, N.T @ (P @ xp + q)
    z = _minimiser(H, g, rtol)
    if _large(H @ z + g, np.linalg.norm(H) * np.linalg.norm(z) + np.linalg.norm(g), residual_rtol):
        return xp, np.zeros(A.shape[0]), "dual infeasible (unbounded)"
    x = xp + N @ z
    y = np.linalg.lstsq(A.T, -(P @ x + q), rcond=None)[0] if A.shape[0] else np.zeros(0)
    return x, y, "solved"


def _minimiser(H: np.ndarray, g: np.ndarray, rtol: float) -> np.ndarray:
    """Minimum-norm minimiser of 1/2 z'Hz + g'z: -H^-1 g by Cholesky when H is positive
    definite (see :data:`PD_FACTOR`), else least squares at relative tolerance ``rtol``
    (which would drop a ridge below ``rtol`` ||H||)."""
    try:
        factor = cho_factor(H, check_finite=False)
    except LinAlgError:  # not positive definite
        factor = None
    if factor is not None and g.size:
        rcond, _ = dpocon(factor[0], np.abs(H).sum(axis=0).max())
        if rcond > PD_FACTOR * g.size * _EPS:
            return -cho_solve(factor, g, check_finite=False)
    return -np.linalg.lstsq(H, g, rcond=rtol)[0]


def _large(residual: np.ndarray, scale: float, rtol: float) -> bool:
    """Whether ``residual`` exceeds ``rtol`` times the ``scale`` of its terms."""
    return bool(np.linalg.norm(residual) > rtol * scale)
