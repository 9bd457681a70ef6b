"""How a stack is solved: the closed-form recursion, the ``hqp`` cascade on a backend, daqp's
native hierarchical QP, and the weighted least-squares problem (closed form or ``wls``).

Each solver returns (main, secondary, projector) for :func:`qpvfs.command.guarded_command`:
the command without g, the part due to g (None without g) and the matrix applied to g.
``hards`` holds each level's hard rows (C, l, u) or None (:func:`qpvfs.constraints.stack`);
the rows of level i hold on levels i..L and on the part due to g.
"""

from __future__ import annotations

import numpy as np

from qpvfs.backends import Backend
from qpvfs.errors import SolverError
from qpvfs.formulations.base import FEASIBILITY_TOL, _active_projector
from qpvfs.formulations.closed_form import ClosedForm
from qpvfs.formulations.qp import task_qp
from qpvfs.formulations.wls import Wls, damped_projector
from qpvfs.task import Task, empty_task

__all__ = ["KERNEL_TOL", "Cascade", "DaqpNative", "closed_form", "weighted_closed_form", "weighted_wls"]

#: an eigenvalue of P_{i-1} at most this counts as a direction the levels above fix fully
KERNEL_TOL = 1e-10
_EPS = float(np.finfo(float).eps)


def _residual(level, gain: float, qdot: np.ndarray) -> np.ndarray:
    """r_i = -gain_i e_i - J_i qdot_{i-1}."""
    return -gain * level.e - level.J @ qdot


def closed_form(method, levels, gains, g, hards, n):
    """The recursion of :mod:`qpvfs.hierarchy.methods` with its closed-form steps."""
    P, qdot = np.eye(n), np.zeros(n)
    for level, gain in zip(levels, gains):
        if level.J.shape[0]:
            dq, N = method.step(level.J @ P, _residual(level, gain, qdot), level)
            qdot, P = qdot + dq, P - N
    return qdot, None if g is None else P @ g, P


def _merge(hard, rows):
    """The hard rows ``hard`` with ``rows`` appended (either may be None)."""
    if rows is None or hard is None:
        return hard if rows is None else rows
    return tuple(np.concatenate(pair) for pair in zip(hard, rows))


def _shifted(hard, qdot: np.ndarray):
    """``hard`` on the update z = x - qdot: l - C qdot <= C z <= u - C qdot."""
    if hard is None:
        return None
    C, l, u = hard
    Cq = C @ qdot
    return C, l - Cq, u - Cq


def _feasible(hard, qdot: np.ndarray) -> bool:
    C, l, u = hard
    Cq = C @ qdot
    slack = FEASIBILITY_TOL * (1.0 + np.abs(Cq))
    return bool(np.all((Cq >= l - slack) & (Cq <= u + slack)))


def _fixed(P: np.ndarray) -> np.ndarray | None:
    """The directions the levels above fix fully, rows (m, n): eigenvalues of P at most
    :data:`KERNEL_TOL` (P is symmetric); None for none."""
    w, U = np.linalg.eigh(0.5 * (P + P.T))
    kernel = U[:, w <= KERNEL_TOL].T
    return kernel if kernel.shape[0] else None


class Cascade:
    """``hqp``: each level as QPs on ``backend``, one per piece of the method (the level's
    least-squares problem min ||M z - t||^2 on its projected Jacobian, z the level's update).

    Without hard rows, the directions of null(M) are penalised as much as M's own (z = M^+ t,
    the closed form, from a well-conditioned QP whatever the solver). With hard rows, z moves in every direction the
    levels above leave (those they fix fully are held, the equality of a lexicographic
    cascade) and within the rows of this level and the levels above; ``ridge`` (unit of
    M^T M) makes the QP strictly convex. ``eta`` > 0 (the damped variant) is the ridge
    eta^2: the QP's solution is then the damped inverse's, exactly.
    """

    def __init__(self, backend: Backend, ridge: float):
        self.backend, self.ridge = backend, ridge

    @staticmethod
    def _row_space(M: np.ndarray, eta: float):
        """(rank of M, N_M = M^+ M (damped: M^dagger M), rows spanning null(M) or None)."""
        n = M.shape[1]
        _, s, vt = np.linalg.svd(M, full_matrices=True)
        rank = int(np.count_nonzero(s > max(M.shape) * _EPS * s[0])) if s.size and s[0] > 0.0 else 0
        if eta:
            gain = np.zeros(n)
            gain[: s.size] = s * s / (s * s + eta * eta)
            return rank, (vt.T * gain) @ vt, None
        V = vt[:rank]
        return rank, V.T @ V, (vt[rank:] if rank < n else None)

    def __call__(self, method, levels, gains, g, hards, n):
        P, qdot, hard = np.eye(n), np.zeros(n), None
        ridge = method.eta**2 if method.eta else self.ridge
        for level, gain, rows in zip(levels, gains, hards):
            hard = _merge(hard, rows)
            if not level.J.shape[0]:
                continue
            pieces = method.pieces(level.J @ P, _residual(level, gain, qdot), level)
            fixed, shifted = (None, None) if hard is None else (_fixed(P), _shifted(hard, qdot))
            dq, N = np.zeros(n), np.zeros((n, n))
            for w, M, t in pieces:
                rank, N_M, null = self._row_space(M, method.eta)
                if not rank:
                    continue  # M = 0: nothing to solve, nothing held
                dq += w * self._update(M, t, null, ridge, shifted, fixed)
                N += w * N_M
            qdot, P = qdot + dq, P - N
        return self._last(qdot, P, g, hard)

    def _update(self, M, t, null, ridge, hard, fixed):
        """The level's update z: min ||M z - t||^2 + ||N z||^2, N the rows spanning null(M)
        (so that z = M^+ t, from a well-conditioned QP on any solver); with hard rows,
        min ||M z - t||^2 + ridge ||z||^2 within them, holding the ``fixed`` directions."""
        if hard is None:
            task = Task(M, t) if null is None else Task(np.vstack([M, null]), np.r_[t, np.zeros(null.shape[0])])
            return self.backend.solve(task_qp(task, ridge, None), built=True).x
        b = None if fixed is None else np.zeros(fixed.shape[0])
        return self.backend.solve(task_qp(Task(M, t), ridge, None, hard, fixed, b), built=True).x

    def _last(self, qdot, P, g, hard):
        """The part due to g: P_L g, or with hard rows the QP min ||z - P_L g||^2 within
        them, holding the fully fixed directions (also run without g when the levels'
        command leaves the rows)."""
        if hard is None:
            return qdot, None if g is None else P @ g, P
        fixed, n = _fixed(P), qdot.shape[0]
        b = None if fixed is None else np.zeros(fixed.shape[0])

        def last(target):
            qp = task_qp(empty_task(n), 1.0, target, _shifted(hard, qdot), fixed, b)
            return self.backend.solve(qp, built=True).x

        if not _feasible(hard, qdot):
            qdot = qdot + last(np.zeros(n))
        secondary = None if g is None else last(P @ g)
        total = qdot if secondary is None else qdot + secondary
        held = np.zeros((0, n)) if fixed is None else fixed
        return qdot, secondary, lambda: _active_projector(held, hard, total)


class DaqpNative:
    """daqp's hierarchical QP (``daqp.solve`` with ``break_points``) for :class:`Classical`:
    level i is the block of rows H_i J_i qdot = -gain_i H_i e_i, preceded by its hard rows as
    a level of their own; daqp minimises each level's violations given the levels above, then
    ||qdot - g||. daqp measures each violation on its row scaled to unit norm: a level it
    cannot fully realise is solved in that metric (the weights h of its rows have no effect),
    the cascade in the Euclidean one; where every level is realisable they are equal. An
    infeasible hard level is relaxed by daqp (least-squares violation), not an error.
    """

    name = "daqp"
    #: daqp's settings: tight primal tolerance, soft-constraint weight and no proximal term
    settings = {"primal_tol": 1e-12, "rho_soft": 1e-12, "eps_prox": 0.0}

    def _solve(self, blocks, target: np.ndarray) -> np.ndarray:
        import daqp

        rows = [(C, l, u) for C, l, u in blocks if C.shape[0]]
        if not rows:
            return target.copy()
        A = np.vstack([C for C, _, _ in rows])
        At = A @ target
        lower = np.concatenate([l for _, l, _ in rows]) - At
        upper = np.concatenate([u for _, _, u in rows]) - At
        breaks = np.cumsum([0] + [C.shape[0] for C, _, _ in rows]).astype(np.int32)
        x, _, flag, info = daqp.solve(None, None, A, upper, lower, np.zeros(A.shape[0], dtype=np.int32),
                                      breaks, **self.settings)
        if flag not in (1, 2) or not np.all(np.isfinite(x)):
            raise SolverError(f"daqp's hierarchical QP failed on {len(rows)} levels of {A.shape[0]} rows, "
                              f"n={A.shape[1]}: exit flag {flag}", status=flag)
        return target + x

    def __call__(self, method, levels, gains, g, hards, n):
        blocks = []
        for level, gain, rows in zip(levels, gains, hards):
            if rows is not None:
                blocks.append(rows)
            w = level.weights
            keep = (w > 0.0) & (np.abs(level.J).max(axis=1, initial=0.0) > 0.0)
            d = -gain * level.e[keep]
            blocks.append((level.J[keep], d, d))
        main = self._solve(blocks, np.zeros(n))
        secondary = None if g is None else self._solve(blocks, g) - main
        tasks = np.vstack([level.weights[:, None] * level.J for level in levels])
        return main, secondary, lambda: np.eye(n) - np.linalg.pinv(tasks) @ tasks


_CLOSED_FORM = ClosedForm()


def weighted_closed_form(method, levels, gains, g, hards, n):
    """(M^T M + d I)^-1 (M^T t + d g) for the stacked weighted task (M, t) of ``method``."""
    task = method.task(levels, gains)
    P = damped_projector(task.M, task.damping)
    return _CLOSED_FORM.solve(task, None), None if g is None else P @ g, P


class weighted_wls:  # noqa: N801 (a solver, called like the functions beside it)
    """The weighted task as one ``wls`` QP on ``backend``, within every level's hard rows."""

    def __init__(self, backend: Backend):
        self.formulation = Wls(backend)

    def __call__(self, method, levels, gains, g, hards, n):
        task, hard = method.task(levels, gains), None
        for rows in hards:
            hard = _merge(hard, rows)
        main = self.formulation.solve(task, None, hard)
        if hard is None:
            secondary = None if g is None else self.formulation.solve(task.without_error(), g)
            return main, secondary, lambda: damped_projector(task.M, task.damping)
        secondary = None if g is None else self.formulation.solve(task, g, hard) - main
        return main, secondary, lambda: _active_projector(task.M, hard, main if g is None else main + secondary)
