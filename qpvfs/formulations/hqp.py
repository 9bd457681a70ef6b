"""``hqp``: each task of a law as a lexicographic cascade of QPs.

Level 1 is the law's task min ||M qdot - r||^2 (the active rows; or seed 003's 1-row norm
task e^T J qdot = -gain ||e||^2), within the hard rows of the constraints. Its optimum is then
held fixed by the standard elimination: M's rank r and an orthonormal basis N (n, n - r) of
its null space (:func:`row_space`: the singular values above ``rtol`` sigma_max span the
directions level 1 decides) make every later level a QP on the n - r coordinates left,
qdot = qdot_1 + N z, so that V_r^T qdot = V_r^T qdot_1 holds exactly, not to a solver's
tolerance. Level 2, min ||qdot - g||^2, is solved without hard rows: qdot_free = qdot_1 +
N N^T (g - qdot_1); within them it is the smallest correction of qdot_free in N,
qdot = qdot_free + N y with min ||y||^2 (the same objective up to a constant) within the
hard rows in y (:func:`held_rows`). The last level, min ||qdot||^2, is level 2 with g = 0
(it only acts without g). The cascade thus returns the closed form M^+ r + (I - M^+ M) g,
seed 003's (1)-(2) and (8) included, up to level 1's ridge (below). Solves whose answer is
known are skipped: level 1 of a task with r = 0 and no hard constraints (qdot_1 = 0), level
2 without hard rows (qdot_free), every later level once level 1 has rank n (nothing is left
to them); a task of rank 0 is one QP, min ||qdot - g||^2. Without hard rows a command with g
is one cascade (:meth:`Hqp.split`): its part due to g is N N^T g = (I - V_r^T V_r) g, the
matrix the cascade applies to g, and its main part the rest (within hard rows it is the
difference of the cascades with and without g, :mod:`qpvfs.formulations.base`).

``ridge`` (default 1e-12, unit of M^T M) is added to level 1's Hessian M^T M so that solvers
needing a positive-definite Hessian (quadprog, daqp) accept a rank-deficient task. Level 1
is then the damped least-squares problem: a direction of M with singular value sigma gets
sigma / (sigma^2 + ridge) instead of 1 / sigma; at a rank change the cascade is the damped
law (19) with eta = sqrt(ridge) (``effective_eta`` adds the solver's own regularisation;
docs/backends.md, hqp). A task with damping (law (19)) is one strictly convex level: it is
solved as its single damped QP, like ``wls``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from qpvfs.backends import Backend
from qpvfs.backends.problem import MAX_QP_MAGNITUDE
from qpvfs.compiled import compiled
from qpvfs.formulations.qp import solve_task
from qpvfs.formulations.wls import damped_projector
from qpvfs.kernels import linalg
from qpvfs.scaling import unit_rows
from qpvfs.task import Hard, Task, empty_task
from qpvfs.validation import check_nonnegative

__all__ = ["Hqp", "RowSpace", "held_rows", "row_space"]

_EPS = float(np.finfo(float).eps)


class RowSpace(NamedTuple):
    """The split of R^n level 1 makes: M's ``rank`` r (its singular values above the cut
    rtol sigma_max of :func:`row_space`) and ``nt`` = N^T (n - r, n), an orthonormal basis of
    its null space; ``kappa`` = sigma_max / sigma_r (or an upper bound): N is accurate to
    about kappa eps."""

    rank: int
    nt: np.ndarray
    kappa: float


def row_space(M: np.ndarray, rtol: float, kernels: bool = True) -> RowSpace:
    """M's :class:`RowSpace` at ``rtol``: from the numpy reference's SVD (``np.linalg.svd``:
    N^T the rows of its full V^T past the rank), or with ``kernels`` the compiled kernel
    :func:`qpvfs.kernels.linalg.null_space_into` (QR or Jacobi SVD where certified to make
    the reference's rank decision, gesdd otherwise): the same rank, an N that may differ by
    a rotation (the same projector N N^T)."""
    k, n = M.shape
    if not k:
        return RowSpace(0, np.eye(n), 1.0)
    if kernels:
        nt = np.empty((n, n))
        try:
            rank, kappa = linalg.null_space_into(M, rtol, nt)
            return RowSpace(rank, nt[rank:], kappa)
        except np.linalg.LinAlgError:  # gesdd did not converge: numpy's own error, below
            pass
    _, s, vt = np.linalg.svd(M)
    rank = int(np.count_nonzero(s > rtol * s[0])) if s[0] > 0.0 else 0
    return RowSpace(rank, vt[rank:], float(s[0] / s[rank - 1]) if rank else 1.0)


def held_rows(hard: Hard, nt: np.ndarray, first: np.ndarray, free: np.ndarray, noise: float) -> Hard:
    """``hard`` on y, qdot = free + N y (``nt`` = N^T): C N y within [min(l, C first) -
    C free, max(u, C first) - C free], the bounds widened to contain level 1's ``first``
    (which holds them to the backend's primal tolerance only: a level-2 QP that was
    feasible stays so), and by the rounding of the products (4 n eps |C| (|first| +
    |free|): where more rows than directions meet at ``first``, a vertex that blocks level
    2, it decided feasibility), kept within +-MAX_QP_MAGNITUDE. A row whose reach into N,
    ||C_i N||, is at most ``noise`` times ||C_i|| (the accuracy of N) lies in M's row
    space: level 1 fixed it, it is dropped (an exactly zero C_i N included; held at a
    widened bound it would cut y's space in half along a direction of rounding). None: no
    row left.

    In y rather than z = y + N^T (free - first): a level 2 that the rows block has z ~ 0,
    where the verification's primal tolerance (relative to ||C|| ||z|| and the bounds, there
    ~ 0) is below an exact solver's rounding; the bounds relative to ``free`` carry the
    rows' scale, as the bounds of a QP on qdot did."""
    if hard is None:
        return None
    C, l, u = hard
    unit = unit_rows(C)  # exact: peaks in [0.5, 1)
    keep = np.linalg.norm(unit @ nt.T, axis=1) > noise * np.linalg.norm(unit, axis=1)
    if not keep.any():
        return None
    if not keep.all():
        C, l, u = C[keep], l[keep], u[keep]
    at_first, at_free = C @ first, C @ free
    slack = 4.0 * C.shape[1] * _EPS * (np.abs(C) @ (np.abs(first) + np.abs(free)))
    lo = np.minimum(l, at_first) - at_free - slack
    hi = np.maximum(u, at_first) - at_free + slack
    np.maximum(lo, -MAX_QP_MAGNITUDE, out=lo, where=lo > -np.inf)
    np.minimum(hi, MAX_QP_MAGNITUDE, out=hi, where=hi < np.inf)
    return C @ nt.T, lo, hi


class Hqp:
    """The ``hqp`` formulation on ``backend``."""

    name = "hqp"
    defaults = {"ridge": 1e-12, "rtol": None}

    def __init__(self, backend: Backend, ridge: float = 1e-12, rtol: float | None = None):
        self.backend = backend
        self.params = self.check_params(ridge=ridge, rtol=rtol)
        self.ridge, self.rtol = self.params["ridge"], self.params["rtol"]
        #: whether the kernels are used (:func:`row_space`, the split), fixed at construction
        self.kernels = compiled()
        #: whether the backend's compiled path is taken (:func:`~qpvfs.formulations.qp.solve_task`)
        self.fast = self.kernels and hasattr(backend, "solve_task")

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
        n = task.M.shape[1]
        split = self._row_space(task)
        r = split.rank
        if not r:  # min ||qdot - g||^2
            return solve_task(backend, empty_task(n), 1.0, g, hard, fast=fast)
        first = self._first(task, hard)
        if r == n:  # level 1 fixes every direction: nothing left
            return first
        nt = split.nt
        free = first + (nt @ (-first if g is None else g - first)) @ nt  # level 2 without rows
        held = held_rows(hard, nt, first, free, max(task.M.shape) * _EPS * split.kappa)
        if held is None:
            return free
        return free + solve_task(backend, empty_task(n - r), 1.0, None, held, fast=fast) @ nt

    def split(self, task: Task, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(main, secondary) of the command of ``task`` with ``g``, without hard rows: the
        cascade with g is qdot = qdot_1 + N N^T (g - qdot_1) (level 1: one QP), linear in g:
        its part due to g is the projector's N N^T g, main the rest, qdot_1 - N N^T qdot_1.
        A damped task (one QP): the two QPs, without g and of its r = 0 twin with g."""
        if task.damping:
            return self.solve(task, None), self.solve(task.without_error(), g)
        key = self._key(task)
        if self.kernels and not task.factorised(key):
            parts = self._kernel_split(task, g, key)
            if parts is not None:
                return parts
        split = self._row_space(task)
        r, n = split.rank, g.shape[0]
        if not r:  # no row: min ||qdot - g||^2, whose answer is g
            return np.zeros(n), g.copy()
        if r == n:  # level 1 alone
            return self._first(task, None), np.zeros(n)
        first, nt = self._first(task, None), split.nt
        if self.kernels:
            return linalg.null_parts(nt, first, g)
        return first - (nt @ first) @ nt, (nt @ g) @ nt

    def projector(self, task: Task) -> np.ndarray:
        """The matrix the cascade applies to g: N N^T = I - V_r V_r^T (damped: as ``wls``)."""
        if task.damping:
            return damped_projector(task.M, task.damping)
        split = self._row_space(task)
        if not split.rank:
            return np.eye(task.M.shape[1])
        return split.nt.T @ split.nt

    def _first(self, task: Task, hard: Hard) -> np.ndarray:
        """Level 1's qdot_1: min ||M qdot - r||^2 + ridge ||qdot||^2 within ``hard``."""
        if hard is None and not task.r.any():  # min ||M qdot||^2: qdot_1 = 0 exactly
            return np.zeros(task.M.shape[1])
        return solve_task(self.backend, task, self.ridge, None, hard, fast=self.fast)

    def _kernel_split(self, task: Task, g: np.ndarray, key: tuple) -> tuple[np.ndarray, np.ndarray] | None:
        """:meth:`split` by one kernel after level 1 (:func:`~qpvfs.kernels.linalg.cascade_parts_into`:
        the row space, kept for the projector, and both parts; at r = n the part due to g is
        0; at r = 0, (0, g) as the reference's); None where gesdd did not converge (the
        reference's error follows). ``key``: the task's :meth:`_key`."""
        n = g.shape[0]
        first, Nt, out = self._first(task, None), np.empty((n, n)), np.empty((2, n))
        try:
            rank, kappa = linalg.cascade_parts_into(task.M, key[1], first, g, Nt, out)
        except np.linalg.LinAlgError:
            return None
        task.factorisation(key, lambda M: RowSpace(rank, Nt[rank:], kappa))
        return (out[0], out[1]) if rank else (np.zeros(n), g.copy())

    def _key(self, task: Task) -> tuple:
        """The task's :meth:`~qpvfs.task.Task.factorisation` key for its :class:`RowSpace`."""
        return "row_space", max(task.M.shape) * _EPS if self.rtol is None else self.rtol, self.kernels

    def _row_space(self, task: Task) -> RowSpace:
        """The task's :class:`RowSpace`, computed once for the task and its r = 0 twin (the
        part due to g, :meth:`~qpvfs.task.Task.factorisation`)."""
        key = self._key(task)
        return task.factorisation(key, lambda M: row_space(M, key[1], self.kernels))
