"""``hqp``: each task of a law as a lexicographic cascade of QPs.

Level 1 is the law's task min ||M qdot - r||^2 (the active rows; or seed 003's 1-row norm
task e^T J qdot = -gain ||e||^2), within the hard rows of the constraints. Its optimum is then held
fixed: every later level keeps V_r^T qdot = V_r^T qdot_1, V_r the right singular vectors of
M with singular values above ``rtol`` sigma_max (M's row space, the directions level 1
decides), to the backend's primal tolerance. Level 2 is min ||qdot - g||^2 and the last
level min ||qdot||^2: level 2 is strictly convex, so the last level only acts without g,
where it is level 2 with g = 0. The cascade thus returns the closed form
M^+ r + (I - M^+ M) g, seed 003's (1)-(2) and (8) included, up to level 1's ridge (below).
Two solves are skipped because their answer is known: level 1 of a task with r = 0 and no
hard constraints (qdot_1 = 0), and every later level once level 1 has rank n (nothing is
left to them). Without hard rows a command with g is one cascade (:meth:`Hqp.split`): its
part due to g is (I - V_r^T V_r) g, the matrix the cascade applies to g, and its main part
the rest (within hard rows it is the difference of the cascades with and without g,
:mod:`qpvfs.formulations.base`).

``ridge`` (default 1e-12, unit of M^T M) is added to level 1's Hessian M^T M so that solvers
needing a positive-definite Hessian (quadprog, daqp) accept a rank-deficient task. Level 1
is then the damped least-squares problem: a direction of M with singular value sigma gets
sigma / (sigma^2 + ridge) instead of 1 / sigma; at a rank change the cascade is the damped
law (19) with eta = sqrt(ridge) (``effective_eta`` adds the solver's own regularisation;
docs/backends.md, hqp). A task with damping (law (19)) is one strictly convex level: it is
solved as its single damped QP, like ``wls``.
"""

from __future__ import annotations

import numpy as np

from qpvfs.backends import Backend
from qpvfs.compiled import compiled
from qpvfs.formulations.qp import solve_task
from qpvfs.task import Hard, Task, empty_task
from qpvfs.formulations.wls import damped_projector
from qpvfs.validation import check_nonnegative

__all__ = ["Hqp"]


class Hqp:
    """The ``hqp`` formulation on ``backend``."""

    name = "hqp"
    defaults = {"ridge": 1e-12, "rtol": None}

    def __init__(self, backend: Backend, ridge: float = 1e-12, rtol: float | None = None):
        self.backend = backend
        self.params = self.check_params(ridge=ridge, rtol=rtol)
        self.ridge, self.rtol = self.params["ridge"], self.params["rtol"]
        #: whether the backend's compiled path is taken (:func:`~qpvfs.formulations.qp.solve_task`)
        self.fast = compiled() and hasattr(backend, "solve_task")

    @staticmethod
    def check_params(ridge: float = 1e-12, rtol: float | None = None) -> dict:
        """The formulation's parameters, checked (before any backend is built)."""
        return {"ridge": check_nonnegative("ridge", ridge),
                "rtol": None if rtol is None else check_nonnegative("rtol", rtol)}

    @property
    def effective_eta(self) -> float:
        """Damping felt at a rank change: sqrt(ridge + the solver's own regularisation)."""
        return float(np.sqrt(self.ridge + self.backend.regularization))

    def solve(self, task: Task, g: np.ndarray | None, hard: Hard = None) -> np.ndarray:
        """The cascade's qdot for ``task``, secondary motion ``g`` and hard constraints."""
        backend, fast = self.backend, self.fast
        if task.damping:
            return solve_task(backend, task, task.damping, g, hard, fast=fast)
        Vr = self._row_space(task)
        last = empty_task(task.M.shape[1])  # min ||qdot - g||^2
        if not Vr.shape[0]:
            return solve_task(backend, last, 1.0, g, hard, fast=fast)
        if hard is None and not task.r.any():  # min ||M qdot||^2: qdot_1 = 0 exactly
            first = np.zeros(task.M.shape[1])
        else:
            first = solve_task(backend, task, self.ridge, None, hard, fast=fast)
        if Vr.shape[0] == task.M.shape[1]:  # level 1 fixes every direction: nothing left
            return first
        return solve_task(backend, last, 1.0, g, hard, Vr, Vr @ first, fast=fast)

    def split(self, task: Task, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(main, secondary) of the command of ``task`` with ``g``, without hard rows: qdot is
        the cascade with g (level 1, then level 2 with g: two QPs), its part due to g the
        projector's (I - V_r^T V_r) g (the cascade is linear in g), main the rest. A damped
        task (one QP): the two QPs, without g and of its r = 0 twin with g."""
        if task.damping:
            return self.solve(task, None), self.solve(task.without_error(), g)
        qdot, Vr = self.solve(task, g), self._row_space(task)
        secondary = np.zeros(g.shape[0]) if Vr.shape[0] == g.shape[0] else g - Vr.T @ (Vr @ g)
        return qdot - secondary, secondary

    def projector(self, task: Task) -> np.ndarray:
        """The matrix the cascade applies to g: I - V_r V_r^T (damped: as ``wls``)."""
        if task.damping:
            return damped_projector(task.M, task.damping)
        Vr = self._row_space(task)
        return np.eye(task.M.shape[1]) - Vr.T @ Vr

    def _row_space(self, task: Task) -> np.ndarray:
        """V_r^T (r, n): an orthonormal basis of the row space of the task's M (its SVD
        computed once for the task and its r = 0 twin, the part due to g)."""
        M = task.M
        if not M.shape[0]:
            return M
        s, vt = task.row_factors
        rtol = max(M.shape) * _EPS if self.rtol is None else self.rtol
        # the singular values are in descending order: the rows kept are a prefix
        return vt[: np.count_nonzero(s > rtol * s[0])] if s[0] > 0.0 else vt[:0]


_EPS = float(np.finfo(float).eps)
