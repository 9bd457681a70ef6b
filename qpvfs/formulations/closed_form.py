"""``closed_form``: each task solved by its pseudo-inverse, x(g) = M^+ r + (I - M^+ M) g.

M^+ is the Moore-Penrose inverse (rank cut at the default relative tolerance of
:mod:`qpvfs.operators`), or the damped inverse (M^T M + d I)^-1 M^T of a task with damping
d (law (19)). :func:`derived_command` is the command of a law derived from its terms (the
generic path, :class:`~qpvfs.formulations.base.FormulatedLaw`); a law with a hand-written
closed form uses that instead (qpvfs.laws.base.Law.command_unchecked). A closed form
takes no hard constraint.
"""

from __future__ import annotations

import math

import numpy as np

from qpvfs.command import Command
from qpvfs.errors import DomainError
from qpvfs.formulations.base import FormulatedLaw
from qpvfs.operators import _damped_pinv, _identity, _pinv
from qpvfs.task import Hard, Task

__all__ = ["ClosedForm", "derived_command"]


class ClosedForm:
    """The ``closed_form`` formulation (no backend, no parameter)."""

    name = "closed_form"
    defaults: dict = {}
    backend = None

    def __init__(self):
        self.params: dict = {}

    def solve(self, task: Task, g: np.ndarray | None, hard: Hard = None) -> np.ndarray:
        """M^+ r + (I - M^+ M) g (0 for g None)."""
        if hard is not None:
            raise DomainError("the closed_form formulation takes no constraint; use 'wls' or 'hqp'")
        M = task.M
        if not M.shape[0]:
            return np.zeros(M.shape[1]) if g is None else g.copy()
        M_inv = self._inverse(task)
        x = M_inv @ task.r
        return x if g is None else x + (g - M_inv @ (M @ g))

    def projector(self, task: Task) -> np.ndarray:
        """I - M^+ M: the matrix the solution applies to g."""
        if not task.M.shape[0]:
            return np.eye(task.M.shape[1])
        return _identity(task.M.shape[1]) - self._inverse(task) @ task.M

    @staticmethod
    def _inverse(task: Task) -> np.ndarray:
        if task.damping:
            return _damped_pinv(task.M, math.sqrt(task.damping))
        return _pinv(task.M, None)


_CLOSED_FORM = ClosedForm()


def derived_command(law, J: np.ndarray, e: np.ndarray, h: np.ndarray, g) -> Command:
    """The closed-form command of ``law`` derived from its terms (trusted inputs)."""
    return FormulatedLaw(law, _CLOSED_FORM).command_unchecked(J, e, h, g)
