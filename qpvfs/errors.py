"""The library's one exception hierarchy.

Every error qpvfs raises on bad input or a failed computation derives from
:class:`QpvfsError`. Input errors also derive from :class:`ValueError`, so code that
already catches ``ValueError`` keeps working. Messages name the argument, what was
expected and what came.
"""

from __future__ import annotations

__all__ = [
    "BackendError",
    "BufferTooLargeError",
    "DomainError",
    "QpvfsError",
    "ScenarioError",
    "ShapeError",
    "SolverError",
    "UnknownNameError",
    "WorkerError",
]


class QpvfsError(Exception):
    """Base class of every error raised by qpvfs."""


class ShapeError(QpvfsError, ValueError):
    """An array argument has the wrong number of dimensions or the wrong size."""


class DomainError(QpvfsError, ValueError):
    """A value is outside its allowed range: NaN, inf, h outside [0, 1], a negative gain..."""


class UnknownNameError(QpvfsError, KeyError):
    """A registry lookup (law, backend, formulation, scenario) found no such name."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class BufferTooLargeError(QpvfsError, ValueError):
    """The continuous inverse was asked to blend more buffer rows than its cap allows."""


class ScenarioError(QpvfsError, ValueError):
    """A scenario or comparison file is invalid: a key is missing or has a wrong value."""


class BackendError(QpvfsError):
    """A solver backend is unknown, not installed or misconfigured."""


class WorkerError(QpvfsError, RuntimeError):
    """A worker process died or failed: of a parallel sweep (killed, out of memory, a crash;
    what the sweep had written stays on disk, and rerunning the command resumes it), or a
    variant's process of the sensitivity probe (its last lines of stderr in the message)."""


class SolverError(QpvfsError, RuntimeError):
    """A solve failed or the problem is infeasible; carries the problem and the status."""

    def __init__(self, message: str, *, status: object = None, problem: object = None):
        super().__init__(message)
        self.status = status
        self.problem = problem
