"""A law solved by a formulation within constraints: the generic derivation of its command.

A law is a list of terms (:meth:`qpvfs.laws.base.Law.terms`), each a task t with weights
main_t and secondary_t; a formulation solves one task as x_t(g) = solve(task_t, g, hard)
(closed form, ``wls`` or ``hqp``; ``g`` None: no secondary motion). The command is

- without constraints: qdot = sum_t main_t x_t(None) + sum_t secondary_t x_t'(g), t' the task
  t with r = 0 (x_t' is the projection of g on the null space of the task: linear in g); a
  law of one task of unit weights takes the formulation's ``split(task, g)`` where it has
  one (``hqp``: one cascade with g, and its projector applied to g);
- with hard rows (C, l, u) stacked from the constraints: qdot = sum_t main_t x_t(None) +
  sum_t secondary_t (x_t(g) - x_t(None)) (the tasks are no longer linear in g).

When main_t = secondary_t for every t and the weights sum to 1 (every law but the switched
ones of seed 003), the constrained command is a convex combination of feasible points: it
is feasible. Otherwise a blend (main part, then the whole command) that violates a hard row
by more than :data:`FEASIBILITY_TOL` (relative) is replaced by its projection on the
constraints, min ||qdot - blend||^2 within them (one more QP).

``Command.projector`` is sum_t secondary_t times the projector of task t: the formulation's
matrix without constraints; with them, I - R^+ R for R = [M_t; the hard rows active at
x_t] (a linearisation), computed on first access only.
"""

from __future__ import annotations

import numpy as np

from qpvfs.command import Command, Context, guarded_command
from qpvfs.constraints import stack
from qpvfs.errors import DomainError
from qpvfs.scaling import unit_rows
from qpvfs.task import Hard, empty_task
from qpvfs.validation import check_task

__all__ = ["FEASIBILITY_TOL", "FormulatedLaw"]

#: relative violation of a hard row (of 1 + |C qdot|) beyond which a blend is projected
FEASIBILITY_TOL = 1e-7


class FormulatedLaw:
    """``law`` (its :meth:`terms`) solved by ``formulation`` within ``constraints``.

    ``name`` and ``params`` default to the law's (plus the formulation's parameters and the
    backend's name); a shorthand gives its own.
    """

    def __init__(self, law, formulation, constraints=(), *, name: str | None = None,
                 params: dict | None = None):
        self.law, self.formulation, self.constraints = law, formulation, tuple(constraints)
        self.name = law.name if name is None else name
        self.equation = law.equation + "".join(f" s.t. {c.kind}" for c in self.constraints)
        backend = {} if formulation.backend is None else {"backend": formulation.backend.name}
        self.params = {**(law.params if params is None else params), **formulation.params, **backend}
        #: whether a constraint reads context.s or context.q
        self.needs_context = any(c.needs for c in self.constraints)
        #: a law of one task (:attr:`~qpvfs.laws.base.Law.task`) without constraints
        self._one_task = law.task is not None and not self.constraints
        #: whether the formulation's solutions are verified finite (a QP on a backend)
        self._verified = formulation.backend is not None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.formulation.name!r}, {self.params})"

    def command(self, J, e, h=None, g=None, *, context: Context | None = None) -> Command:
        """The command for Jacobian J (k, n), error e (k,), activation h (k,), motion g (n,);
        ``context`` carries what the constraints read (:class:`~qpvfs.command.Context`)."""
        J, e, h, g = check_task(J, e, h, g)
        if not (context is None or isinstance(context, Context)):
            raise DomainError(f"context must be a qpvfs.command.Context or None; got {context!r}")
        return self.command_unchecked(J, e, h, g, context)

    def command_unchecked(self, J, e, h, g, context: Context | None = None) -> Command:
        """:meth:`command` on inputs already known valid (the closed loop's hot path); the
        output is still guarded."""
        if self._one_task:  # no list of terms, nothing to sum
            task = self.law.task(J, e, h)
            if g is None and self._verified:  # one QP's solution, verified finite: nothing to guard
                return Command(self.formulation.solve(task, None), np.zeros(J.shape[1]),
                               lambda: self.formulation.projector(task))
            return guarded_command(self.name, *self._parts(task, g))
        terms = self.law.terms(J, e, h)
        hard = stack(self.constraints, J, e, h, context)
        parts = self._free(terms, g, J.shape[1]) if hard is None else self._within(terms, g, hard, J.shape[1])
        return guarded_command(self.name, *parts)

    def __call__(self, J, e, h=None, g=None, *, context: Context | None = None) -> np.ndarray:
        return self.command(J, e, h, g, context=context).qdot

    def _parts(self, task, g):
        """(main, secondary, projector) of one task of unit weights without hard rows: the
        formulation's own parts where it has them (hqp's ``split``), else its solutions without
        g and of the task's r = 0 twin with g."""
        solve, projector = self.formulation.solve, self.formulation.projector
        split = getattr(self.formulation, "split", None)
        if g is not None and split is not None:
            return (*split(task, g), lambda: projector(task))
        return solve(task, None), None if g is None else solve(task.without_error(), g), lambda: projector(task)

    def _free(self, terms, g, n):
        if _unit(terms):  # one task of unit weights: no sums to form
            return self._parts(terms[0].task, g)
        solve, projector = self.formulation.solve, self.formulation.projector
        main = _weighted_sum(((t.main, solve(t.task, None)) for t in terms if t.main), n)

        def P():
            return _weighted_sum(((t.secondary, projector(t.task)) for t in terms if t.secondary), (n, n))

        if g is None:
            return main, None, P
        secondary = _weighted_sum(((t.secondary, solve(t.task.without_error(), g))
                                   for t in terms if t.secondary), n)
        return main, secondary, P

    def _within(self, terms, g, hard: Hard, n):
        solve = self.formulation.solve
        fixed = [solve(t.task, None, hard) if t.main or (t.secondary and g is not None) else None
                 for t in terms]
        moved = fixed if g is None else [solve(t.task, g, hard) if t.secondary else None for t in terms]
        main = _weighted_sum(((t.main, x) for t, x in zip(terms, fixed) if t.main), n)

        def P():  # the hard rows active where each term's solve ends (a term of g only, without g: its own)
            return _weighted_sum(((t.secondary, _active_projector(t.task.M, hard, solve(t.task, None, hard)
                                                                  if x is None else x))
                                  for t, x in zip(terms, moved) if t.secondary), (n, n))

        convex = all(t.main == t.secondary for t in terms) and abs(sum(t.main for t in terms) - 1.0) <= 1e-12
        if g is None:
            return (main if convex else self._feasible(main, hard)), None, P
        secondary = _weighted_sum(((t.secondary, y - x) for t, x, y in zip(terms, fixed, moved)
                                   if t.secondary), n)
        if not convex:
            blend = main + secondary
            main = self._feasible(main, hard)
            secondary = self._feasible(blend, hard) - main
        return main, secondary, P

    def _feasible(self, qdot: np.ndarray, hard: Hard) -> np.ndarray:
        """``qdot`` if within ``hard`` (to FEASIBILITY_TOL), else its projection on it."""
        C, l, u = hard
        Cq = C @ qdot
        slack = FEASIBILITY_TOL * (1.0 + np.abs(Cq))
        if np.all((Cq >= l - slack) & (Cq <= u + slack)):
            return qdot
        return self.formulation.solve(empty_task(qdot.shape[0]), qdot, hard)


def _unit(terms) -> bool:
    """Whether the law is one task of unit weights (most laws)."""
    return len(terms) == 1 and terms[0].main == 1.0 and terms[0].secondary == 1.0


def _active_projector(M: np.ndarray, hard: Hard, qdot: np.ndarray, tol: float = 1e-7):
    """I - R^+ R for R = [M; the hard rows active at qdot]: the directions left to g."""
    C, l, u = hard
    Cq = C @ qdot
    scale = tol * (1.0 + np.abs(Cq))
    active = (np.abs(Cq - l) <= scale) | (np.abs(Cq - u) <= scale)
    R = np.vstack([M, C[active]])
    peak = np.abs(R).max(axis=1, initial=0.0)
    # rows scaled by powers of two to a peak in [0.5, 1) (exact; I - R^+ R does not change),
    # zero rows dropped: a subnormal row (J^T e at a tiny e) would make the pinv NaN
    R = unit_rows(R[peak > 0.0])
    return np.eye(M.shape[1]) - np.linalg.pinv(R) @ R


def _weighted_sum(pairs, shape) -> np.ndarray:
    """The sum of w * a over the (w, a) pairs (zeros of ``shape`` if none); a weight of 1
    costs no product. Each ``a`` is a fresh array: the sum may be one of them."""
    total = None
    for w, a in pairs:
        a = a if w == 1.0 else w * a
        total = a if total is None else total + a
    return np.zeros(shape) if total is None else total
