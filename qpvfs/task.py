"""What a law asks of the robot: weighted least-squares tasks and hard rows (no solving here).

A law is a list of :class:`Term`: a :class:`Task` min ||M qdot - r||^2 with its weight in the
main part of the command and its weight in the part due to the secondary motion g
(:mod:`qpvfs.formulations` turns terms into a command). :data:`Hard` is the form of the hard
constraints l <= C qdot <= u that :mod:`qpvfs.constraints` give.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from qpvfs.compiled import compiled
from qpvfs.errors import ShapeError
from qpvfs.kernels.laws import row_task_into
from qpvfs.operators import _norm_direction

__all__ = ["Hard", "Task", "Term", "empty_task", "identity", "norm_task", "row_task"]

#: hard constraints l <= C qdot <= u, as (C, l, u); None for none
Hard = tuple[np.ndarray, np.ndarray, np.ndarray] | None


class Task:
    """Least-squares task min ||M qdot - r||^2 (M (m, n), r (m,)); ``damping`` > 0 makes it the
    single damped problem min ||M qdot - r||^2 + damping ||qdot - g||^2 in every formulation
    (law (19)). A value: its arrays are read, never written (a task shares M and its
    factorisations with its r = 0 twin); a plain class with slots, built once per QP (a
    frozen dataclass costs twice as much)."""

    __slots__ = ("M", "_factorisations", "damping", "r")

    def __init__(self, M: np.ndarray, r: np.ndarray, damping: float = 0.0):
        if M.ndim != 2 or r.shape != M.shape[:1]:  # what the compiled formulations index as given
            raise ShapeError(f"Task: M must be (m, n) and r (m,); got shapes {M.shape} and {r.shape}")
        self.M, self.r, self.damping = M, r, damping
        self._factorisations = None

    def __repr__(self) -> str:
        return f"Task(M={self.M!r}, r={self.r!r}, damping={self.damping!r})"

    def factorisation(self, key, compute: Callable[[np.ndarray], object]):
        """``compute(M)``, computed once under ``key`` for this task and its r = 0 twin
        (:meth:`without_error`, of the same M): a formulation's factorisation of M (hqp's
        row space), shared by the command and its projector."""
        cache = self._shared()
        if key not in cache:
            cache[key] = compute(self.M)
        return cache[key]

    def factorised(self, key) -> bool:
        """Whether :meth:`factorisation` holds ``key`` already."""
        return self._factorisations is not None and key in self._factorisations

    def without_error(self) -> Task:
        """The same task with r = 0: its solution with g is the projected g."""
        task = Task(self.M, np.zeros_like(self.r), self.damping)
        task._factorisations = self._shared()
        return task

    def _shared(self) -> dict:
        if self._factorisations is None:
            self._factorisations = {}
        return self._factorisations


@dataclass(frozen=True)
class Term:
    """A task and its weights in the main and the secondary parts of the command."""

    task: Task
    main: float = 1.0
    secondary: float = 1.0


@lru_cache(maxsize=None)
def identity(n: int) -> np.ndarray:
    """The (n, n) identity, cached read-only."""
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def row_task(J: np.ndarray, e: np.ndarray, jac_rows: np.ndarray, err_rows: np.ndarray,
             gain: float, damping: float = 0.0) -> Task:
    """min ||diag(jac_rows) J qdot + gain diag(err_rows) e||^2: each row of J and of e
    weighted (by h, or by the binary H^ of seed 000 Sec. IV-A); on the compiled path by one
    kernel (:func:`~qpvfs.kernels.laws.row_task_into`, the same arrays bit for bit)."""
    if compiled():
        M, r = np.empty(J.shape), np.empty(J.shape[:1])
        if row_task_into(J, e, jac_rows, err_rows, gain, M, r):
            return Task(M, r, damping)
    if not e.shape == jac_rows.shape == err_rows.shape == J.shape[:1]:
        raise ShapeError(f"row_task: e, jac_rows and err_rows must have J's {J.shape[0]} rows; got shapes "
                         f"{e.shape}, {jac_rows.shape} and {err_rows.shape}")
    return Task(jac_rows[:, None] * J, -gain * (err_rows * e), damping)


def norm_task(J: np.ndarray, e: np.ndarray, gain: float) -> Task:
    """Seed 003's 1-row norm task e^T J qdot = -gain ||e||^2 (eqs. (8), (10)); no row where
    J^T e vanishes (its projector is then I)."""
    if _norm_direction(J, e) is None:
        return empty_task(J.shape[1])
    return Task((J.T @ e)[None, :], np.array([-gain * float(e @ e)]))


@lru_cache(maxsize=None)
def empty_task(n: int) -> Task:
    """The task of no row: its solution is g (or 0 without g); cached (it has no entry)."""
    return Task(np.zeros((0, n)), np.zeros(0))
