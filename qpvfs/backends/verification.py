"""What :meth:`qpvfs.backends.Backend.solve` checks on every result, whatever the solver says.

:func:`verify` (a few matrix-vector products) names what is wrong with a solution, or
returns None; the backend then raises :class:`~qpvfs.errors.SolverError` with it:

- primal: ``||A x - b||`` at most ``atol + PRIMAL_RTOL (||A|| ||x|| + ||b||)``, and each
  row's bound violation of ``C x`` at most ``atol + PRIMAL_RTOL (||C|| ||x|| + |bound_i|)``
  (Frobenius and 2-norms: the rounding scale of the products);
- stationarity, with the duals the solver reports: ``||P x + q + A^T y + C^T z||`` at most
  ``atol + DUAL_RTOL (||P|| ||x|| + ||q|| + ||A|| ||y|| + ||C|| ||z||)``;
- for the solvers whose duals are complementary (:attr:`Backend.complementary`: the
  active-set ones and ProxQP; OSQP's ADMM multipliers are not tested), the duality gap
  ``sum |z_i| slack_i`` at most ``atol ||z||_1 + DUAL_RTOL (|x^T P x| + |q^T x| +
  sum |z_i| (|C_i x| + |bound_i|))``, slack_i on the side z_i's sign names: an inactive
  row must have z_i ~ 0;

with ``atol`` = :data:`ATOL_FACTOR` times the backend's stated absolute tolerance
(:attr:`Backend.atol`: its ``eps_abs``, or the solver's documented feasibility tolerance,
0 for the exact ones). A persistent backend whose reused solver fails is retried once on
fresh solver objects. An absolute tolerance is the solver's contract: data far below it
in scale (||P||, ||q|| << eps_abs) are solved to that absolute accuracy only.
"""

from __future__ import annotations

import math

import numpy as np

from qpvfs.backends.problem import QP, Solution, finite, safe_norm

__all__ = ["ATOL_FACTOR", "DUAL_RTOL", "PRIMAL_RTOL", "verify"]

#: relative primal tolerance of the verification: 1e10 times the rounding of a product
PRIMAL_RTOL = 1e-6
#: relative stationarity and duality-gap tolerance of the verification
DUAL_RTOL = 1e-6
#: the verification allows this multiple of a backend's stated absolute tolerance (the
#: solvers test the infinity norm of scaled residuals; 10 covers the 2-norm of ~20 rows)
ATOL_FACTOR = 10.0


def verify(qp: QP, sol: Solution, norms: tuple, atol: float, gap: bool) -> str | None:
    """What is wrong with ``sol`` as a solution of ``qp`` (module docstring; the duality
    gap only if ``gap``), or None. ``norms``: of P, q, A, b, C (:meth:`QP.norms`).

    Five matrix-vector products and a handful of vector operations (measured in
    ``docs/backends.md``).
    """
    P, q, x, y, z = qp.P, qp.q, sol.x, sol.y, sol.z
    nP, nq, nA, nb, nC = norms
    if x.shape != (qp.n,) or not finite(x):
        return f"a non-finite x (or of shape {x.shape})"
    nx = _length(x)
    Px = P @ x
    r = Px + q
    scale = nP * nx + nq
    if qp.n_eq:
        A = qp.A
        res = A @ x - qp.b
        res, tol = math.sqrt(res.dot(res)), atol + PRIMAL_RTOL * (nA * nx + nb)
        if not res <= tol:
            return f"||A x - b|| = {res:.3g} > {tol:.3g}"
        if y.shape == (qp.n_eq,):
            r += A.T @ y
            scale += nA * _length(y)
    gap_sum = gap_tol = 0.0
    if qp.n_in:
        C, l, u = qp.C, qp.l, qp.u
        Cx = C @ x
        lo, hi = l - Cx, Cx - u
        base = atol + PRIMAL_RTOL * nC * nx
        if not np.maximum(lo, hi).max() <= base:  # allow each row its own bound's magnitude
            excess = np.maximum(lo - PRIMAL_RTOL * np.abs(l), hi - PRIMAL_RTOL * np.abs(u))
            i = int(np.argmax(excess))
            if not excess[i] <= base:
                side = l[i] if lo[i] > hi[i] else u[i]
                return (f"row {i} of C x is {Cx[i]:.6g}, outside [{l[i]:.6g}, {u[i]:.6g}] "
                        f"by {max(lo[i], hi[i]):.3g} > {base + PRIMAL_RTOL * abs(side):.3g}")
        if z.shape == (qp.n_in,):
            r += C.T @ z
            scale += nC * _length(z)
            if gap:
                gap_sum, gap_tol = _gap(x, Px, q, z, Cx, lo, hi, l, u, atol)
    stat, tol = math.sqrt(r.dot(r)), atol + DUAL_RTOL * scale
    if not stat <= tol:
        return f"||P x + q + A^T y + C^T z|| = {stat:.3g} > {tol:.3g} (not stationary)"
    if not gap_sum <= gap_tol:
        return (f"a duality gap sum |z_i| slack_i = {gap_sum:.3g} > {gap_tol:.3g} "
                f"(an inactive row with z_i != 0)")
    return None


def _length(v: np.ndarray) -> float:
    """||v||, also where its square overflows (an x of 1e186, the optimum of a QP with
    P ~ 1e-200: the norm was inf, and so every tolerance, which then passed anything)."""
    square = v.dot(v)
    return math.sqrt(square) if square < math.inf else safe_norm(v)


def _gap(x, Px, q, z, Cx, lo, hi, l, u, atol: float) -> tuple[float, float]:
    """The duality gap sum |z_i| slack_i (slack on the side of z_i's sign, capped at
    |C_i x| + |bound_i| so that a rounding-level z_i on an infinite side counts little) and
    its tolerance."""
    up = z > 0
    side = np.where(up, u, l)
    bound = np.where(np.isfinite(side), np.abs(side), 0.0)
    reach = np.abs(Cx) + bound
    slack = np.minimum(np.where(up, -hi, -lo), reach)
    az = np.abs(z)
    gap_sum = az.dot(np.maximum(slack, 0.0))
    return gap_sum, atol * az.sum() + DUAL_RTOL * (abs(x.dot(Px)) + abs(q.dot(x)) + az.dot(reach))
