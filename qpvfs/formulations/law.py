"""A law solved by a formulation on a backend: the interface of :mod:`qpvfs.laws`.

``law.command(J, e, h=None, g=None, *, context=None) -> Command`` and ``law(J, e, h, g)``
behave as for the closed-form laws. ``Command.secondary`` is the part of qdot the QPs
give to g; ``Command.projector`` the matrix they apply to g (for the inequality laws, the
null-space projector of the task and of the hard rows active at qdot: a linearisation),
computed on first access only: commanding the robot does not need it.
``context`` carries the per-iteration state the inequality laws need (:class:`Context`);
the other laws ignore it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpvfs.errors import DomainError
from qpvfs.formulations.tasks import law_terms
from qpvfs.laws import Command, guarded_command
from qpvfs.validation import check_task

__all__ = ["Context", "FormulatedLaw", "TaskLaw"]


@dataclass(frozen=True)
class Context:
    """Per-iteration state beyond (J, e, h, g).

    Attributes
    ----------
    s : (k,) current features, interleaved normalised image coordinates (x1, y1, ...);
        needed by ``visibility`` (rows of J are their Jacobian).
    q : (n,) joint positions, rad; needed by ``joint_limits``.
    """

    s: np.ndarray | None = None
    q: np.ndarray | None = None


class FormulatedLaw:
    """Base class: validates the call, splits the command, guards the output.

    Subclasses implement :meth:`_parts`, returning the main and secondary velocities (None
    without g) and a function computing the projector applied to g.
    """

    def __init__(self, name: str, formulation, params: dict):
        self.name = name
        self.formulation = formulation
        self.params = {**params, **formulation.params, "backend": formulation.backend.name}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.formulation.name!r}, {self.params})"

    def command(self, J, e, h=None, g=None, *, context: Context | None = None) -> Command:
        """The command for Jacobian J (k, n), error e (k,), activation h (k,), motion g (n,)."""
        J, e, h, g = check_task(J, e, h, g)
        if not (context is None or isinstance(context, Context)):
            raise DomainError(f"context must be a qpvfs.formulations.Context or None; got {context!r}")
        return guarded_command(self.name, *self._parts(J, e, h, g, context))

    def __call__(self, J, e, h=None, g=None, *, context: Context | None = None) -> np.ndarray:
        return self.command(J, e, h, g, context=context).qdot

    def _parts(self, J, e, h, g, context):
        raise NotImplementedError


class TaskLaw(FormulatedLaw):
    """A closed-form law of :mod:`qpvfs.laws` rewritten as least-squares tasks."""

    def __init__(self, law, formulation):
        super().__init__(law.name, formulation, law.params)
        self.law = law
        self.equation = law.equation

    def _parts(self, J, e, h, g, context):
        n = J.shape[1]
        terms = law_terms(self.law, J, e, h)
        solve, projector = self.formulation.solve, self.formulation.projector
        main = _weighted_sum(((t.main, solve(t.task, None)) for t in terms if t.main), n)

        def P():
            return _weighted_sum(((t.secondary, projector(t.task)) for t in terms if t.secondary),
                                 (n, n))

        if g is None:
            return main, None, P
        secondary = _weighted_sum(((t.secondary, solve(t.task.without_error(), g))
                                   for t in terms if t.secondary), n)
        return main, secondary, P


def _weighted_sum(pairs, shape) -> np.ndarray:
    """The sum of w * a over the (w, a) pairs (zeros of ``shape`` if none); a weight of 1
    costs no product. Each ``a`` is a fresh array: the sum may be one of them."""
    total = None
    for w, a in pairs:
        a = a if w == 1.0 else w * a
        total = a if total is None else total + a
    return np.zeros(shape) if total is None else total
