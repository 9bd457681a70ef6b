"""Compiled kernels of the QP path: the data statistics and the result verification of
:meth:`qpvfs.backends.Backend.solve`, each one pass over the data; and those of the
formulations' path to ProxQP (:meth:`qpvfs.backends.proxsuite_.ProxsuiteBackend.solve_task`):
a task's QP built in place (:func:`task_data`, by :func:`task_products`: the reference's
products bit for bit) and its result verified (:func:`task_verified`).

The numpy code stays the reference (:meth:`qpvfs.backends.problem.QP.norms_quiet`,
:func:`qpvfs.backends.problem.unit_scales`, :func:`qpvfs.backends.verification.verify`):
a kernel only says whether everything passes; a failure, or anything unusual, goes to the
reference, which decides and names the culprit. Absent blocks are passed as empty arrays.
"""

from __future__ import annotations

import math

import numpy as np

from qpvfs.compiled import jit

__all__ = ["NO_ROWS", "NO_VECTOR", "free_task_data", "free_task_verified", "qp_stats", "task_data",
           "task_products", "task_verified", "verified", "workspace_parts"]

#: an absent block, for the kernels
NO_ROWS, NO_VECTOR = np.zeros((0, 0)), np.zeros(0)


@jit
def _sq(a) -> float:
    total = 0.0
    for v in a.ravel():
        total += v * v
    return total


@jit
def _squares(a, tiny: float) -> float:
    """The sum of squares of ``a``, NaN where it underflowed (below ``tiny`` on a nonzero
    ``a``), as the reference ``_sq``."""
    total = _sq(a)
    if total > tiny:
        return total
    for v in a.ravel():
        if v != 0.0:
            return math.nan
    return total


@jit
def _row_range(M, out, at: int) -> None:
    """out[at], out[at + 1] = min and max of the squared row norms of M (0, 0 if no row)."""
    lo, hi = math.inf, 0.0
    for i in range(M.shape[0]):
        s = 0.0
        for j in range(M.shape[1]):
            s += M[i, j] * M[i, j]
        lo, hi = min(lo, s), max(hi, s)
    out[at], out[at + 1] = (lo, hi) if M.shape[0] else (0.0, 0.0)


@jit
def qp_stats(P, q, A, b, C, l, u, limit: float, tiny: float, out) -> bool:
    """Whether every check of a built QP passes: the bounds ordered and within +-``limit``
    (or infinite on their side), the sums of squares of P, q, A, b, C not underflowed and
    their total within ``limit``^2. out = the Frobenius norms of P, q, A, b, C, then the
    min and max squared row norms of A and of C, and the largest finite |bound| (0 if
    none): :meth:`QP.norms_quiet` and :func:`row_stats` of the reference."""
    out[0], out[1], out[2] = _squares(P, tiny), _squares(q, tiny), _squares(A, tiny)
    out[3], out[4] = _squares(b, tiny), _squares(C, tiny)
    if not out[0] + out[1] + out[2] + out[3] + out[4] <= limit * limit:  # false on NaN
        return False
    for k in range(5):
        out[k] = math.sqrt(out[k])
    _row_range(A, out, 5)
    _row_range(C, out, 7)
    top = 0.0
    for i in range(l.shape[0]):
        lo, hi = l[i], u[i]
        if not lo <= hi or lo > limit or hi < -limit or (-math.inf < lo < -limit) or (limit < hi < math.inf):
            return False
        if lo > -math.inf:
            top = max(top, abs(lo))
        if hi < math.inf:
            top = max(top, abs(hi))
    out[9] = top
    return True


@jit
def _length(v) -> float:
    """||v||, at unit scale where its square overflows."""
    square = _sq(v)
    if square < math.inf:
        return math.sqrt(square)
    peak = 0.0
    for x in v:
        peak = max(peak, abs(x))
    return peak * math.sqrt(_sq(v / peak)) if peak > 0.0 else 0.0


@jit
def _dot(a, b) -> float:
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * b[i]
    return total


@jit
def _times(M, x):
    """M @ x, as loops (no BLAS call: faster at these sizes)."""
    out = np.empty(M.shape[0])
    for i in range(M.shape[0]):
        out[i] = _dot(M[i], x)
    return out


@jit
def _add_transposed(r, M, y) -> None:
    """r += M^T y."""
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            r[j] += M[i, j] * y[i]


@jit
def verified(P, q, A, b, C, l, u, x, y, z, norms, atol: float, primal_rtol: float,
             dual_rtol: float, gap: bool) -> bool:
    """Whether ``x``, ``y``, ``z`` pass every check of the reference ``verify`` (finite x,
    the equalities, each bound, stationarity, the duality gap if ``gap``)."""
    nP, nq, nA, nb, nC = norms[0], norms[1], norms[2], norms[3], norms[4]
    for v in x:
        if not math.isfinite(v):
            return False
    nx = _length(x)
    Px = _times(P, x)
    r = Px + q
    scale = nP * nx + nq
    if A.shape[0]:
        res = _times(A, x) - b
        if not math.sqrt(_sq(res)) <= atol + primal_rtol * (nA * nx + nb):
            return False
        if y.shape[0] == A.shape[0]:
            _add_transposed(r, A, y)
            scale += nA * _length(y)
    gap_sum = gap_tol = 0.0
    if C.shape[0]:
        Cx = _times(C, x)
        base = atol + primal_rtol * nC * nx
        for i in range(C.shape[0]):  # each row allowed its own bound's magnitude
            if not (l[i] - Cx[i] - primal_rtol * abs(l[i]) <= base
                    and Cx[i] - u[i] - primal_rtol * abs(u[i]) <= base):
                return False
        if z.shape[0] == C.shape[0]:
            _add_transposed(r, C, z)
            scale += nC * _length(z)
            if gap:
                abs_z = reach_z = 0.0
                for i in range(C.shape[0]):
                    side = u[i] if z[i] > 0.0 else l[i]
                    bound = abs(side) if math.isfinite(side) else 0.0
                    reach = abs(Cx[i]) + bound
                    slack = min(u[i] - Cx[i] if z[i] > 0.0 else Cx[i] - l[i], reach)
                    gap_sum += abs(z[i]) * max(slack, 0.0)
                    abs_z += abs(z[i])
                    reach_z += abs(z[i]) * reach
                gap_tol = atol * abs_z + dual_rtol * (abs(_dot(x, Px)) + abs(_dot(q, x)) + reach_z)
    if not math.sqrt(_sq(r)) <= atol + dual_rtol * scale:
        return False
    return gap_sum <= gap_tol


@jit
def workspace_parts(work, n: int):
    """P (n, n), q (n) and the statistics (10) of :meth:`ProxsuiteBackend.solve_task`'s QP: views
    of one array (the kernels take it whole: numba's dispatch costs about 50 ns an argument)."""
    return work[: n * n].reshape((n, n)), work[n * n: n * n + n], work[n * n + n: n * n + n + 10]


@jit
def task_products(M, r, weight: float, target, P, q) -> None:
    """P <- M^T M + weight I, q <- -M^T r - weight target (an empty target: none): the QP of
    :func:`qpvfs.formulations.qp.task_qp` by its reference's floating-point operations, bit
    for bit: each entry summed over the rows of M in their order from the first row's
    product (``np.add.accumulate``), then weight I added to every entry (+0.0 off the
    diagonal); q negated, then weight target subtracted."""
    m, n = M.shape
    for i in range(n):
        for j in range(i, n):
            acc = M[0, i] * M[0, j] if m else 0.0
            for k in range(1, m):
                acc += M[k, i] * M[k, j]
            P[i, j] = acc + weight * (1.0 if i == j else 0.0)
            P[j, i] = acc + weight * (1.0 if i == j else 0.0)
        acc = M[0, i] * r[0] if m else 0.0
        for k in range(1, m):
            acc += M[k, i] * r[k]
        q[i] = -acc
        if target.shape[0]:
            q[i] -= weight * target[i]


@jit
def task_data(work, n: int, M, r, weight: float, target, A, b, limits) -> bool:
    """:func:`task_products` of the task min ||M x - r||^2 in ``work``'s P and q
    (:func:`workspace_parts`); then whether :func:`qp_stats` passes the QP with the
    equalities A x = b (the statistics as its ``out``) and
    :func:`qpvfs.backends.problem.unit_scales` leaves it as it is (its common case: 0 < ||P||
    < small, ||q|| / ||P|| and ||b|| / ||A|| below small, the squared row norms of A within
    (low, high)). ``limits``: the largest magnitude, tiny, small, low, high."""
    P, q, out = workspace_parts(work, n)
    task_products(M, r, weight, target, P, q)
    if not qp_stats(P, q, A, b, NO_ROWS, NO_VECTOR, NO_VECTOR, limits[0], limits[1], out):
        return False
    nP, nA, small = out[0], out[2], limits[2]
    if not 0.0 < nP < small:
        return False
    rows_in_range = not A.shape[0] or (limits[3] < out[5] and out[6] < limits[4])
    return max(out[1] / nP, out[3] / nA if nA else 0.0) < small and rows_in_range


@jit
def task_verified(work, n: int, A, b, x, y, limits, out) -> bool:
    """Whether :func:`verified` passes ``x``, ``y`` as a solution of the QP of ``work`` (after
    :func:`task_data`) and A x = b; if so, x is copied into ``out``. ``limits[5:8]``: atol and
    the primal and dual relative tolerances."""
    P, q, stats = workspace_parts(work, n)
    if not verified(P, q, A, b, NO_ROWS, NO_VECTOR, NO_VECTOR, x, y, NO_VECTOR, stats, limits[5],
                    limits[6], limits[7], False):
        return False
    out[:] = x
    return True


@jit
def free_task_data(work, n: int, M, r, weight: float, limits) -> bool:
    """:func:`task_data` of a QP without target nor equality rows (``wls`` without g, level 1
    of ``hqp``), in fewer arguments: numba's dispatch costs about 0.1 µs an array."""
    return task_data(work, n, M, r, weight, NO_VECTOR, NO_ROWS, NO_VECTOR, limits)


@jit
def free_task_verified(work, n: int, x, limits, out) -> bool:
    """:func:`task_verified` of :func:`free_task_data`'s QP."""
    return task_verified(work, n, NO_ROWS, NO_VECTOR, x, NO_VECTOR, limits, out)
