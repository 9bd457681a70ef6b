"""``wls``: each task of a law as one weighted least-squares QP.

    min_qdot  ||M qdot - r||^2 + eps ||qdot - g||^2      (g = 0 without a secondary task)

subject to the hard rows of the constraints, if any. Its solution is the damped least-squares
law qdot = -gain M^dagger V e + (I - M^dagger M) g with eta = sqrt(eps): the wls form of
(18) *is* (19) with eta^2 = eps, and tends to the closed form as eps -> 0. ``eps`` (unit of
the squared singular values of M) is explicit: the default 1e-6 (eta = 1e-3) keeps the QP's
condition number ||M||^2 / eps within what an iterative solver reaches with its default
tolerance; the bias on the closed form is about eps / sigma_min(M)^2 in relative terms.
The damped law (19) itself uses eps = eta^2 and ignores ``eps``.
"""

from __future__ import annotations

import numpy as np

from qpvfs.backends import Backend
from qpvfs.compiled import compiled
from qpvfs.formulations.qp import solve_task
from qpvfs.task import Hard, Task
from qpvfs.validation import check_positive

__all__ = ["Wls", "damped_projector"]


class Wls:
    """The ``wls`` formulation on ``backend`` with regularisation ``eps`` (> 0)."""

    name = "wls"
    defaults = {"eps": 1e-6}

    def __init__(self, backend: Backend, eps: float = 1e-6):
        self.backend = backend
        self.params = self.check_params(eps=eps)
        self.eps = self.params["eps"]
        #: whether the backend's compiled path is taken (:func:`~qpvfs.formulations.qp.solve_task`)
        self.fast = compiled() and hasattr(backend, "solve_task")

    @staticmethod
    def check_params(eps: float = 1e-6) -> dict:
        """The formulation's parameters, checked (before any backend is built)."""
        return {"eps": check_positive("eps", eps)}

    @property
    def effective_eta(self) -> float:
        """Damping of the equivalent law (19): sqrt(eps + the solver's own regularisation)."""
        return float(np.sqrt(self.eps + self.backend.regularization))

    def solve(self, task: Task, g: np.ndarray | None, hard: Hard = None) -> np.ndarray:
        """qdot minimising ||M qdot - r||^2 + eps ||qdot - g||^2 within ``hard``."""
        return solve_task(self.backend, task, task.damping or self.eps, g, hard, fast=self.fast)

    def projector(self, task: Task) -> np.ndarray:
        """The matrix the unconstrained solution applies to g: eps (M^T M + eps I)^-1."""
        return damped_projector(task.M, task.damping or self.eps)


def damped_projector(M: np.ndarray, eps: float) -> np.ndarray:
    """I - M^dagger M = V diag(eps / (sigma^2 + eps)) V^T, M^dagger the damped inverse."""
    n = M.shape[1]
    if not M.shape[0]:
        return np.eye(n)
    _, s, vt = np.linalg.svd(M)
    sigma2 = np.zeros(n)
    sigma2[: s.size] = s[:n] ** 2
    return (vt.T * (eps / (sigma2 + eps))) @ vt
