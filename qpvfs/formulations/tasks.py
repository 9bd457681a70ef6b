"""Transitional: :class:`qpvfs.task.Task` with its former ``qp`` method, for
qpvfs/solver_bench.py until it calls :func:`qpvfs.formulations.qp.task_qp`."""

from __future__ import annotations

from qpvfs.formulations.qp import task_qp
from qpvfs.task import Hard, Term
from qpvfs.task import Task as _Task

__all__ = ["Hard", "Task", "Term"]


class Task(_Task):
    """A :class:`qpvfs.task.Task` with ``qp(...)`` = :func:`task_qp` of itself."""

    def qp(self, weight, target, hard=None, A=None, b=None):
        return task_qp(self, weight, target, hard, A, b)
