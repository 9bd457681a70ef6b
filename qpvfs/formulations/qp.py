"""A least-squares task and hard rows as one :class:`qpvfs.backends.QP`, solved with
``Backend.solve(qp, built=True)``: its float64 arrays, shapes and exactly symmetric P
(M^T M, a symmetric BLAS product, plus a weight on the diagonal) hold by construction.
:func:`solve_task` takes a backend's compiled path to the same answer where it has one."""

from __future__ import annotations

import numpy as np

from qpvfs.backends import QP
from qpvfs.task import Hard, Task, identity

__all__ = ["solve_task", "task_qp"]


def task_qp(task: Task, weight: float, target: np.ndarray | None, hard: Hard = None,
            A: np.ndarray | None = None, b: np.ndarray | None = None) -> QP:
    """min ||M qdot - r||^2 + weight ||qdot - target||^2 s.t. A qdot = b and ``hard``
    (target None: 0)."""
    P = task.M.T @ task.M
    P += weight * identity(P.shape[0])
    q = -(task.M.T @ task.r)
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
