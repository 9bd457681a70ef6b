"""A least-squares task and hard rows as one :class:`qpvfs.backends.QP`, solved with
``Backend.solve(qp, built=True)``: its float64 arrays, shapes and exactly symmetric P
(M^T M, summed symmetrically, plus a weight on the diagonal) hold by construction.
:func:`solve_task` takes a backend's compiled path to the same answer where it has one."""

from __future__ import annotations

import numpy as np

from qpvfs.backends import QP
from qpvfs.compiled import compiled
from qpvfs.kernels.qp import task_products
from qpvfs.task import Hard, Task, identity

__all__ = ["solve_task", "task_qp"]

_NO_TARGET = np.zeros(0)


def task_qp(task: Task, weight: float, target: np.ndarray | None, hard: Hard = None,
            A: np.ndarray | None = None, b: np.ndarray | None = None) -> QP:
    """min ||M qdot - r||^2 + weight ||qdot - target||^2 s.t. A qdot = b and ``hard``
    (target None: 0). M^T M and M^T r are summed row after row, in the rows' order (numpy's
    ``add.accumulate``), so that the compiled path (:func:`~qpvfs.kernels.qp.task_products`)
    builds the same QP to the last bit: a solver's answer moves by its tolerance, not by
    rounding, when P or q move in their last bit."""
    M, r, (m, n) = task.M, task.r, task.M.shape
    if compiled():
        P, q = np.empty((n, n)), np.empty(n)
        task_products(M, r, weight, _NO_TARGET if target is None else target, P, q)
    else:
        P = np.add.accumulate(M[:, :, None] * M[:, None, :])[-1] if m else np.zeros((n, n))
        P += weight * identity(n)
        q = -np.add.accumulate(M * r[:, None])[-1] if m else np.zeros(n)
        if target is not None:
            q -= weight * target
    C, l, u = hard or (None, None, None)
    return QP(P, q, A, b, C, l, u)


def solve_task(backend, task: Task, weight: float, target: np.ndarray | None, hard: Hard = None,
               A: np.ndarray | None = None, b: np.ndarray | None = None, *, fast: bool = False) -> np.ndarray:
    """The solution x of :func:`task_qp`'s QP on ``backend``; ``fast``: by the backend's
    compiled path without hard rows (:meth:`qpvfs.backends.proxsuite_.ProxsuiteBackend.solve_task`:
    the same x bit for bit), unless it declines."""
    if fast and hard is None:
        x = backend.solve_task(task.M, task.r, weight, target, A, b)
        if x is not None:
            return x
    return backend.solve(task_qp(task, weight, target, hard, A, b), built=True).x
