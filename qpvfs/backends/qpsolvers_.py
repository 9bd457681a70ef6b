"""The ``qpsolvers:<solver>`` backends: any solver qpsolvers finds, one-shot per call.

qpsolvers builds the problem and calls the solver from scratch at every solve: this is
the reference point of the persistent backends. Two-sided rows ``l <= C x <= u`` become
``G x <= h`` rows for their finite bounds. Settings are passed to the solver unchanged
(those in the defaults table are checked by kind when the backend is made); an exception
the solver raises before its first successful solve becomes a :class:`BackendError`
naming the settings, afterwards (or a ``qpsolvers.ProblemError`` at any time) a
:class:`SolverError` carrying the problem; both have the exception as ``status``.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from qpvfs.backends.base import QP, Backend, Solution
from qpvfs.backends.proxsuite_ import MAX_ITER, RETRY_RHO, duality_gap

__all__ = ["QpsolversBackend", "qpsolvers_names"]

try:
    import qpsolvers
    from scipy import sparse
except ImportError:  # pragma: no cover - the registry reports it
    qpsolvers = None

_DEFAULTS = {  # the persistent backends' tolerances, for a like-for-like comparison
    "osqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12,
             "max_iter": 20_000, "sigma": 1e-12, "polishing": False},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "rho": 1e-12, "max_iter": MAX_ITER},
}
#: the solvers' own absolute feasibility tolerances (DAQP's primal_tol; quadprog is exact)
_ATOL = {"daqp": 1e-6}
#: the solvers whose duals are tested for complementarity: the active-set ones, and ProxQP
#: (it returned x 0.5 off the optimum, feasible and stationary with multipliers on inactive
#: rows, as verified: found by the long fuzz profile)
_COMPLEMENTARY = {"daqp", "quadprog", "qpoases", "proxqp"}


def qpsolvers_names() -> list[str]:
    """Backend names ``qpsolvers:<solver>`` of the solvers qpsolvers finds installed."""
    return [] if qpsolvers is None else [f"qpsolvers:{s}" for s in qpsolvers.available_solvers]


class QpsolversBackend(Backend):
    """``qpsolvers.solve_problem`` with the solver ``solver``; settings go to the solver."""

    passthrough = True

    def __init__(self, solver: str, **settings):
        self.name = f"qpsolvers:{solver}"
        self.solver = solver
        self.defaults = _DEFAULTS.get(solver, {})
        self.solver_atol = _ATOL.get(solver, 0.0)
        self.complementary = solver in _COMPLEMENTARY
        super().__init__(**settings)
        self._used = False  # until a first solve returns, an exception blames the settings
        self._retry: dict = {}  # the settings of the retry of a failed solve (:meth:`_forget`)

    def _solve(self, qp: QP) -> Solution:
        G, h, rows, signs = _one_sided(qp)
        P, A = qp.P, qp.A
        if self.solver not in qpsolvers.dense_solvers:  # sparse-only: avoid its warning
            P, G, A = (None if m is None else sparse.csc_matrix(m) for m in (P, G, A))
        with warnings.catch_warnings():  # a failure raises SolverError below instead
            warnings.simplefilter("ignore")
            start = time.perf_counter()
            problem = qpsolvers.Problem(P, qp.q, G, h, A, qp.b)
            try:
                settings, self._retry = {**self.settings, **self._retry}, {}
                sol = qpsolvers.solve_problem(problem, self.solver, **settings)
            except Exception as err:
                if self._used or isinstance(err, qpsolvers.ProblemError):  # e.g. P not definite
                    self.raised(qp, err)
                raise self.settings_error(err) from err  # an unknown or ill-typed setting
            elapsed_us = (time.perf_counter() - start) * 1e6
        self._used = True
        if not sol.found or sol.x is None:
            self.fail(qp, "not found")
        z = np.zeros(qp.n_in)
        if rows.size and sol.z is not None:
            np.add.at(z, rows, signs * sol.z)
        y = sol.y if sol.y is not None and qp.n_eq else np.zeros(qp.n_eq)
        return Solution(np.asarray(sol.x, dtype=float), y, z, "solved", 0, elapsed_us, self.name)

    def _forget(self, attempt: int = 1) -> bool:
        """ProxQP's failed solve is retried once at rho >= RETRY_RHO with its duality-gap
        test, as on the persistent ``proxsuite`` backend; the other solvers would repeat it."""
        if self.solver != "proxqp" or attempt > 1:
            return False
        rho = max(self.settings.get("rho", 0.0), RETRY_RHO)
        self._retry = {"rho": rho, **duality_gap(self.settings)}
        return True


def _one_sided(qp: QP):
    """``l <= C x <= u`` as ``G x <= h`` (finite bounds only), with each row's origin."""
    if not qp.n_in:
        return None, None, np.zeros(0, dtype=int), np.zeros(0)
    up, lo = np.flatnonzero(np.isfinite(qp.u)), np.flatnonzero(np.isfinite(qp.l))
    if not up.size + lo.size:
        return None, None, np.zeros(0, dtype=int), np.zeros(0)
    G = np.vstack([qp.C[up], -qp.C[lo]])
    h = np.concatenate([qp.u[up], -qp.l[lo]])
    return G, h, np.concatenate([up, lo]), np.concatenate([np.ones(up.size), -np.ones(lo.size)])
