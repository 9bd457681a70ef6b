"""How a stack is solved: the closed-form recursion, the ``hqp`` cascade on a backend, daqp's
native hierarchical QP, and the weighted least-squares problem (closed form or ``wls``).

Each solver returns (main, secondary, projector) for :func:`qpvfs.command.guarded_command`:
the command without g, the part due to g (None without g) and the matrix applied to g.
``hards`` holds each level's hard rows (C, l, u) or None (:func:`qpvfs.constraints.stack`);
the rows of level i hold on levels i..L and on the part due to g.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from qpvfs.backends import Backend
from qpvfs.backends.problem import UNIT_SCALE_LOG2
from qpvfs.errors import SolverError
from qpvfs.formulations.base import FEASIBILITY_TOL, _active_projector
from qpvfs.formulations.closed_form import ClosedForm
from qpvfs.formulations.qp import task_qp
from qpvfs.formulations.wls import Wls, damped_projector
from qpvfs.hierarchy.methods import null_projector, projected_rtol
from qpvfs.scaling import row_exponents, unit_exponent, unit_rows
from qpvfs.task import Task

__all__ = ["KERNEL_TOL", "Blend", "Cascade", "DaqpNative", "WeightedWls", "closed_form", "weighted_closed_form"]

#: an eigenvalue of P_{i-1} at most this counts as a direction the levels above fix fully
KERNEL_TOL = 1e-10
#: 2^UNIT_SCALE_LOG2: rows whose peak lies beyond it (or below its inverse) are brought to unit scale
_LARGE = math.ldexp(1.0, UNIT_SCALE_LOG2)


def _residual(level, gain: float, qdot: np.ndarray) -> np.ndarray:
    """r_i = -gain_i e_i - J_i qdot_{i-1}."""
    return -gain * level.e - level.J @ qdot


def closed_form(method, levels, gains, g, hards, n):
    """The recursion of :mod:`qpvfs.hierarchy.methods` with its closed-form steps."""
    P, qdot, held = np.eye(n), np.zeros(n), np.zeros((0, n))
    for level, gain in zip(levels, gains):
        if level.J.shape[0]:
            Jt = level.J @ P
            dq, N = method.step(Jt, _residual(level, gain, qdot), level, projected_rtol(level, Jt))
            qdot, (P, held) = qdot + dq, _next_projector(method, level, P, N, held)
    return qdot, None if g is None else P @ g, P


def _next_projector(method, level, P, N, held):
    """(P_i, the rows held so far): the projector onto the null space of every row held
    (:func:`~qpvfs.hierarchy.methods.null_projector`), or P_{i-1} - N_i where the method
    holds no rows (the damped variant). A level whose ||J||_F lies beyond 2^+-16 of unit
    scale has its rows held at unit scale (divided by a power of two, exact): the one SVD of
    all of them then cuts each level's rows relative to that level's own, not to another's
    (a level at 1e15 above one at 1 cut it)."""
    rows = method.held(level)
    if rows is None:
        return P - N, held
    k = unit_exponent(level.norm)
    held = np.vstack([held, rows if abs(k) <= UNIT_SCALE_LOG2 else np.ldexp(rows, -k)])
    return (null_projector(held) if held.shape[0] else P), held


class Blend:
    """:class:`~qpvfs.hierarchy.methods.Continuous` on ``solver``: its classical solutions at
    the stack's binary patterns, blended by their weights (qdot, the part due to g, the
    projector). A convex combination keeps every hard row (each pattern's command does)."""

    def __init__(self, solver):
        self.solver = solver

    def __call__(self, method, levels, gains, g, hards, n):
        qdot, secondary, projectors = np.zeros(n), None if g is None else np.zeros(n), []
        for w, binary in method.patterns(levels):
            main, part, P = self.solver(method.classical, binary, gains, g, hards, n)
            qdot += w * main
            if part is not None:
                secondary += w * part
            projectors.append((w, P))
        return qdot, secondary, lambda: sum(w * (P() if callable(P) else P) for w, P in projectors)


def _merge(hard, rows):
    """The hard rows ``hard`` with ``rows`` appended (either may be None)."""
    if rows is None or hard is None:
        return hard if rows is None else rows
    return tuple(np.concatenate(pair) for pair in zip(hard, rows))


def _merged(hards):
    """Every level's hard rows stacked (None for none)."""
    return functools.reduce(_merge, hards, None)


def _active(hard, qdot: np.ndarray, tol: float = 1e-7) -> bool:
    """Whether a hard row is active at ``qdot`` (within tol (1 + |C qdot|))."""
    C, l, u = hard
    Cq = C @ qdot
    scale = tol * (1.0 + np.abs(Cq))
    return bool(np.any((np.abs(Cq - l) <= scale) | (np.abs(Cq - u) <= scale)))


def _including(C, l, u, y0):
    """(C, l, u) with each bound that y0 misses by rounding only (FEASIBILITY_TOL) moved to
    C y0: a command on several bounds stays exactly feasible (an active-set solver refuses a
    degenerate active set infeasible by 1e-17)."""
    v = C @ y0
    tol = FEASIBILITY_TOL * (1.0 + np.abs(v))
    return C, np.where((v < l) & (l - v <= tol), v, l), np.where((v > u) & (v - u <= tol), v, u)


def _within_rows(hard, qdot: np.ndarray) -> np.ndarray:
    """Each hard row holds at ``qdot`` to FEASIBILITY_TOL (1 + |C qdot|)."""
    C, l, u = hard
    Cq = C @ qdot
    slack = FEASIBILITY_TOL * (1.0 + np.abs(Cq))
    return (Cq >= l - slack) & (Cq <= u + slack)


def _feasible(hard, qdot: np.ndarray) -> bool:
    return bool(np.all(_within_rows(hard, qdot)))


def _free(P: np.ndarray) -> np.ndarray:
    """(n, m) orthonormal basis of the directions the levels above leave (eigenvalues of the
    symmetric P above :data:`KERNEL_TOL`); those they fix fully are its complement."""
    w, U = np.linalg.eigh(0.5 * (P + P.T))
    return U[:, w > KERNEL_TOL]


class Cascade:
    """``hqp``: each level as QPs on ``backend``, one per piece of the method (the level's
    least-squares problem min ||M z - t||^2 on its projected Jacobian, z the level's update).

    Without hard rows, the directions of null(M) are penalised as much as M's own: z = M^+ t,
    the closed form, from a well-conditioned QP whatever the solver. With hard rows (those
    of this level and the levels above), x = qdot_{i-1} + z moves in the directions the
    levels above leave, those they fix fully held (:meth:`_within`); ``ridge`` makes that QP
    strictly convex. ``eta`` > 0 (the damped variant) is the ridge eta^2: the QP's solution
    is then the damped inverse's, exactly.

    The QPs do not depend on the scale of the rows: ``ridge`` is relative, multiplied by
    4^k where 2^k is the power of two that brings max(|M|, eta) into [0.5, 1) (1e-12 of the
    largest entry of M, squared); where that scale lies beyond 2^+-8 of 1 (M^T M beyond
    2^+-16), M, t and eta are divided by 2^k, and a tiny answer is scaled up
    (:meth:`_update`). Every scaling is exact, and the answer is the closed
    form's at rows of 1e-8 as at 1e15; nearer unit scale the QP is the one solved before.
    """

    def __init__(self, backend: Backend, ridge: float):
        self.backend, self.ridge = backend, ridge

    @staticmethod
    def _row_space(M: np.ndarray, eta: float, rtol: float):
        """(V, N_M, null): rows spanning the row space of M (singular values above rtol
        sigma_max, :func:`~qpvfs.hierarchy.methods.projected_rtol`), N_M = M^+ M (damped:
        M^dagger M) and the rows spanning null(M) (None for none, and for eta > 0: the QP is
        then strictly convex)."""
        n = M.shape[1]
        _, s, vt = np.linalg.svd(M, full_matrices=True)
        rank = int(np.count_nonzero(s > rtol * s[0])) if s.size and s[0] > 0.0 else 0
        if eta:
            gain = np.zeros(n)
            gain[: s.size] = s * s / (s * s + eta * eta)
            return vt[:rank], (vt.T * gain) @ vt, None
        V = vt[:rank]
        return V, V.T @ V, (vt[rank:] if rank < n else None)

    def __call__(self, method, levels, gains, g, hards, n):
        P, qdot, hard, held = np.eye(n), np.zeros(n), None, np.zeros((0, n))
        exact = all(rows is None for rows in hards)  # no hard rows read the free directions of P
        for i, (level, gain, rows) in enumerate(zip(levels, gains, hards)):
            hard = _merge(hard, rows)
            if not level.J.shape[0]:
                continue
            Jt = level.J @ P
            pieces, rtol = method.pieces(Jt, _residual(level, gain, qdot), level), projected_rtol(level, Jt)
            free = None if hard is None else _free(P)
            dq, N = np.zeros(n), np.zeros((n, n))
            for w, M, t in pieces:
                k, eta = unit_exponent(max(np.abs(M).max(initial=0.0), method.eta)), method.eta
                scaled = 2 * abs(k) > UNIT_SCALE_LOG2  # exact; with M^T M within 2^+-16 the tolerances hold
                if scaled:
                    M, t, eta, k = np.ldexp(M, -k), np.ldexp(t, -k), math.ldexp(eta, -k), 0
                V, N_M, null = self._row_space(M, eta, rtol)
                if not V.shape[0]:
                    continue  # M = 0: nothing to solve, nothing held
                ridge = eta * eta if eta else math.ldexp(self.ridge, 2 * k)  # relative: ridge (2^k)^2
                try:
                    dq += w * (self._update(M, t, null, ridge, scaled) if hard is None
                               else self._within(M, t, null, ridge, hard, free, qdot))
                except SolverError as err:
                    raise _infeasible(err, f"levels[{i}]", hard) from err
                N += w * N_M
            if exact:
                qdot, (P, held) = qdot + dq, _next_projector(method, level, P, N, held)
            else:  # with hard rows, P - N: the exact projector left proxsuite's QP of the part due to g
                qdot, P = qdot + dq, P - N  # degenerate on test_hierarchy's inequality stacks (not root-caused)
        return self._last(qdot, P, g, hard)

    def _update(self, M, t, null, ridge, scaled: bool):
        """z = M^+ t: min ||M z - t||^2 + ||N z||^2, N the rows spanning null(M) (a
        well-conditioned QP on any solver). ``scaled``: M was brought to unit scale from far
        from it, and an answer below 2^-16 (rows at 1e15 asked for an error of 1 move by
        1e-15, where an absolute tolerance of 1e-9 would take 0) is solved for z 2^-j,
        exactly; a large one the backend brings to unit scale itself
        (:func:`qpvfs.backends.problem.unit_scales`)."""
        if null is not None:
            M, t = np.vstack([M, null]), np.r_[t, np.zeros(null.shape[0])]
        j = unit_exponent(np.abs(t).max(initial=0.0)) if scaled else 0
        j = j if j < -UNIT_SCALE_LOG2 else 0
        z = self.backend.solve(task_qp(Task(M, np.ldexp(t, -j) if j else t), ridge, None), built=True).x
        return np.ldexp(z, j) if j else z

    def _reduced(self, M, t, weight, hard, B, x0):
        """argmin ||M x - t||^2 + weight ||x - x0||^2 over x = x0 + B y within ``hard``, B (n, m)
        orthonormal. Solved as a QP in the coordinates B^T x of the free directions, the
        fixed part f = x0 - B B^T x0 a constant: no equality holds the fixed directions (a
        command the solver left a tolerance outside a bound in one of them does not make the
        QP infeasible), and the QP keeps the scale of x (its verification too). A row with
        C B = 0 is what f makes it: outside its bounds (beyond FEASIBILITY_TOL), a SolverError."""
        C, l, u = hard
        f = x0 - B @ (B.T @ x0)
        CB, Cf = C @ B, C @ f
        keep = np.abs(CB).max(axis=1, initial=0.0) > 1e-12 * (1.0 + np.abs(C).max(axis=1, initial=0.0))
        if not _feasible((C[~keep], l[~keep], u[~keep]), f):
            bad = int(np.flatnonzero(~keep)[~_within_rows((C[~keep], l[~keep], u[~keep]), f)][0])
            raise SolverError(f"hard row {bad} is {Cf[bad]:.6g}, outside [{l[bad]:.6g}, {u[bad]:.6g}], and the "
                              f"levels above fix it", status="infeasible")
        if not B.shape[1]:
            return f
        y0 = B.T @ x0
        rows = _including(CB[keep], (l - Cf)[keep], (u - Cf)[keep], y0) if keep.any() else None
        qp = task_qp(Task(M @ B, t - M @ f), weight, y0, rows)
        return f + B @ self.backend.solve(qp, built=True).x

    def _within(self, M, t, null, ridge, hard, B, qdot):
        """The cascade's level within the hard rows, on x = qdot + B y: the well-conditioned
        QP of :meth:`_update`, whose answer stands when no hard row is active at it (it is
        then the level's optimum); else min ||M x - (t + M qdot)||^2 + ridge ||x - qdot||^2
        (null(M) resolved to the ridge, as the hqp formulation's level 1). Returns x - qdot."""
        target = t + M @ qdot
        if null is not None:
            x = self._reduced(np.vstack([M, null]), np.r_[target, null @ qdot], ridge, hard, B, qdot)
            if not _active(hard, x):
                return x - qdot
        return self._reduced(M, target, ridge, hard, B, qdot) - qdot

    def _last(self, qdot, P, g, hard):
        """The part due to g: P_L g, or with hard rows the QP min ||z - P_L g||^2 within
        them in the directions the levels leave (also run without g when the levels'
        command leaves the rows)."""
        if hard is None:
            return qdot, None if g is None else P @ g, P
        B, n = _free(P), qdot.shape[0]
        eye = np.eye(n)

        def last(target):
            try:
                return self._reduced(eye, qdot + target, 0.0, hard, B, qdot) - qdot
            except SolverError as err:
                raise _infeasible(err, "the part due to g", hard) from err

        if not _feasible(hard, qdot):
            qdot = qdot + last(np.zeros(n))
        secondary = None if g is None else last(P @ g)
        total = qdot if secondary is None else qdot + secondary
        return qdot, secondary, lambda: _active_projector(eye - B @ B.T, hard, total)


def _infeasible(err: SolverError, where: str, hard) -> SolverError:
    """The cascade's error at ``where``: with ``hard`` rows, they may not hold with the levels above fixed."""
    why = (" (the hard rows of this level and the levels above may not hold with what the levels above fixed)"
           if hard is not None else "")
    return SolverError(f"hqp stack, {where}: {err}{why}", status=err.status, problem=err.problem)


#: daqp's exit flags of a solution: optimal, optimal with soft slack, no freedom left for
#: the levels below (the solution of the levels above)
_DAQP_SOLVED = (1, 2, 3)


class DaqpNative:
    """daqp's hierarchical QP (``daqp.solve`` with ``break_points``) for :class:`Classical`:
    level i is the block of rows H_i J_i qdot = -gain_i H_i e_i, preceded by its hard rows as
    a level of their own; daqp minimises each level's violations given the levels above, then
    ||qdot - g||. daqp measures each violation on its row scaled to unit norm: a level it
    cannot fully realise is solved in that metric (the weights h of its rows have no effect),
    the cascade in the Euclidean one; where every level is realisable they are equal. An
    infeasible hard level is relaxed by daqp (least-squares violation), not an error.
    """

    #: daqp's settings: a tight primal tolerance (its default soft weight rho_soft = 1e-6;
    #: 1e-12 made it stop short of a level's optimum under an inequality level)
    settings = {"primal_tol": 1e-12}

    @staticmethod
    def _system(blocks):
        """(A, lower, upper, break points, scaled) of the blocks' non-empty levels, or None:
        rows beyond 2^+-16 of unit scale brought to it with their bounds (each divided by a
        power of two, exact: daqp's tolerances are absolute); ``scaled`` says so."""
        rows = [(C, l, u) for C, l, u in blocks if C.shape[0]]
        if not rows:
            return None
        A = np.vstack([C for C, _, _ in rows])
        lower, upper = np.concatenate([l for _, l, _ in rows]), np.concatenate([u for _, _, u in rows])
        peaks = np.abs(A).max(axis=1)
        scaled = not (1.0 / _LARGE <= peaks.min() and peaks.max() <= _LARGE)
        if scaled:
            k = row_exponents(A)
            A, lower, upper = np.ldexp(A, -k[:, None]), np.ldexp(lower, -k), np.ldexp(upper, -k)
        breaks = np.cumsum([0] + [C.shape[0] for C, _, _ in rows]).astype(np.int32)
        return A, lower, upper, breaks, scaled

    def _solve(self, system, target: np.ndarray) -> np.ndarray:
        """The hierarchy's point nearest ``target``; with scaled rows, the bounds relative to
        ``target`` divided by one more power of two (their largest finite one into [0.5, 1))."""
        import daqp

        if system is None:
            return target.copy()
        A, lower, upper, breaks, scaled = system
        At = A @ target
        lower, upper, j = lower - At, upper - At, 0
        if scaled:
            j = unit_exponent(max(np.abs(b[np.isfinite(b)]).max(initial=0.0) for b in (lower, upper)))
            lower, upper = np.ldexp(lower, -j), np.ldexp(upper, -j)
        x, _, flag, _ = daqp.solve(None, None, A, upper, lower, np.zeros(A.shape[0], dtype=np.int32), breaks,
                                   **self.settings)
        if flag not in _DAQP_SOLVED or not np.all(np.isfinite(x)):
            raise SolverError(f"daqp's hierarchical QP failed on {breaks.size - 1} levels of {A.shape[0]} rows, "
                              f"n={A.shape[1]}: exit flag {flag}", status=flag)
        return target + (np.ldexp(x, j) if j else x)

    def __call__(self, method, levels, gains, g, hards, n):
        blocks = []
        for level, gain, rows in zip(levels, gains, hards):
            if rows is not None:
                blocks.append(rows)
            keep = (level.relative_weights > 0.0) & (np.abs(level.J).max(axis=1, initial=0.0) > 0.0)
            d = -gain * level.e[keep]
            blocks.append((level.J[keep], d, d))
        system = self._system(blocks)
        main = self._solve(system, np.zeros(n))
        secondary = None if g is None else self._solve(system, g) - main
        hard = _merged(hards)

        def projector():  # read on demand only
            tasks = np.vstack([unit_rows(level.relative_weights[:, None] * level.J) for level in levels])
            if hard is None:
                return np.eye(n) - np.linalg.pinv(tasks) @ tasks
            return _active_projector(tasks, hard, main if g is None else main + secondary)

        return main, secondary, projector


_CLOSED_FORM = ClosedForm()


def weighted_closed_form(method, levels, gains, g, hards, n):
    """(M^T M + d I)^-1 (M^T t + d g) for the stacked weighted task (M, t) of ``method``."""
    task = method.task(levels, gains)
    P = damped_projector(task.M, task.damping)
    return _CLOSED_FORM.solve(task, None), None if g is None else P @ g, P


class WeightedWls:
    """The weighted task as one ``wls`` QP on ``backend``, within every level's hard rows."""

    def __init__(self, backend: Backend):
        self.formulation = Wls(backend)

    def __call__(self, method, levels, gains, g, hards, n):
        task, hard = method.task(levels, gains), _merged(hards)
        main = self.formulation.solve(task, None, hard)
        if hard is None:
            secondary = None if g is None else self.formulation.solve(task.without_error(), g)
            return main, secondary, lambda: damped_projector(task.M, task.damping)
        secondary = None if g is None else self.formulation.solve(task, g, hard) - main
        return main, secondary, lambda: _active_projector(task.M, hard, main if g is None else main + secondary)
