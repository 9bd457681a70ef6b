"""The ``proxsuite`` backend: dense ProxQP objects kept alive between calls.

One ``proxsuite.proxqp.dense.QP`` per dimension triple (n, n_eq, n_in), created on first
use and then only updated; each solve warm-starts from the previous result of the same
object (``WARM_START_WITH_PREVIOUS_RESULT``). A varying feature set that comes back to
an earlier size reuses the earlier object. ProxQP is its portable build (:func:`portable_proxqp`):
a solve's result depends only on its inputs and the object's history, not on the heap.
:meth:`ProxsuiteBackend.solve_task` is the formulations' compiled path to these objects.
"""

from __future__ import annotations

import importlib
import sys
import time
import types

import numpy as np

from qpvfs.backends.base import ATOL_FACTOR, DUAL_RTOL, MAX_QP_MAGNITUDE, PRIMAL_RTOL, QP, Backend, Solution
from qpvfs.backends.problem import _HIGH, _LOW, _SMALL, TINY
from qpvfs.kernels import qp as kernels

__all__ = ["ProxsuiteBackend"]

_EMPTY = np.zeros(0)
#: ProxQP's default proximal parameter, used by the retry of a failed solve: the proximal
#: point iterations still converge to the exact optimum, in a few more iterations
RETRY_RHO = 1e-6

#: ProxQP's outer (proximal) and inner (Newton) iteration limits: a solve costs at most
#: MAX_ITER (MAX_ITER_IN + 1) Newton steps in each of its three attempts at most
#: (:meth:`_forget`). Every verified solve measured at rho = 1e-12 (the test suite, the
#: reports, 3000 random well-posed QPs of up to 20 variables and 40 rows) took at most 25
#: outer iterations and 32 Newton steps in all; at rho = 1e-6 (the retries, casadi's
#: plugin) a wls QP with eps = 1e-6 took up to 238 outer iterations (the proximal step
#: contracts by rho / (rho + lambda_min(P)) = 1/2). ProxQP's own limits (10,000 outer,
#: 1500 Newton steps each) let an infeasible QP that its 1e-12 infeasibility tolerances do
#: not flag, or one whose iterates overflow to NaN, run 15 million steps (53 s)
MAX_ITER, MAX_ITER_IN = 1000, 50


def portable_proxqp():
    """``proxsuite.proxqp`` of ProxQP's portable build, rather than the AVX2 or AVX-512 build
    that ``import proxsuite`` picks on a CPU that has them (unless proxsuite is imported already:
    one build per process).

    The vectorised builds of ProxQP 0.8 round according to where malloc puts an object's
    storage, whose alignment they do not raise above malloc's 16 bytes (their LDL^T factor's
    ``SimdAlignedSystemAlloc::min_align`` is the smaller of 16 and the vector width): a fresh
    object given the same QP returns one of two results, by the address modulo 32 bytes, that
    is by the allocation history of the process. The portable build's 16-byte packets need no
    more than malloc guarantees; it is also faster at qpvfs's sizes (n = 7, 0-6 equalities:
    9-13 against 11-18 µs per update and solve)."""
    if "proxsuite" not in sys.modules:
        # proxsuite's __init__ asks proxsuite.instructionset which build to load
        cpu = sys.modules["proxsuite.instructionset"] = types.ModuleType("proxsuite.instructionset")
        cpu.has_AVX512F = cpu.has_AVX2 = lambda: False
        try:
            importlib.import_module("proxsuite")
        finally:
            del sys.modules["proxsuite.instructionset"]  # the real module loads on demand
    from proxsuite import proxqp

    return proxqp


try:
    proxqp = portable_proxqp()
    _SOLVED = proxqp.QPSolverOutput.PROXQP_SOLVED  # looked up once: the lookup costs 1 µs
except ImportError:  # pragma: no cover - the registry reports it
    proxqp = None


class ProxsuiteBackend(Backend):
    """Dense ProxQP; settings in ``defaults`` (see ``docs/backends.md``)."""

    name = "proxsuite"
    #: ProxQP's duals are tested for complementarity too: it may report a non-optimal
    #: point as solved (:meth:`_forget`)
    complementary = True
    #: the retry in progress (:meth:`_forget`): 0 none, 1 fresh with the gap test, 2 fresh
    _cold = 0
    defaults = {"eps_abs": 1e-9, "eps_rel": 0.0, "eps_primal_inf": 1e-12,
                "eps_dual_inf": 1e-12, "max_iter": MAX_ITER, "max_iter_in": MAX_ITER_IN,
                "rho": 1e-12, "warm_start": True}
    positive = frozenset({"max_iter", "max_iter_in"})
    #: a solve of :meth:`solve_task` handed to the reference path (:meth:`_solve` reads it)
    _ran = None
    #: the µs of the last update and solve that :meth:`solve_task` returned itself (``qpvfs bench``)
    task_solve_us = 0.0

    def __init__(self, **settings):
        super().__init__(**settings)
        #: n -> (the array :meth:`solve_task` builds its QPs in, its views P and q)
        self._arrays: dict[int, tuple] = {}
        #: what :meth:`solve_task`'s kernels compare with: the data limits of the reference's
        #: checks (:meth:`QP.norms_quiet`, :func:`~qpvfs.backends.problem.unit_scales`), the
        #: verification's tolerances (:meth:`_verified`)
        self._limits = np.array([MAX_QP_MAGNITUDE, TINY, _SMALL, _LOW, _HIGH, ATOL_FACTOR * self.atol,
                                 PRIMAL_RTOL, DUAL_RTOL])

    def __getstate__(self) -> dict:
        """Without the solver objects nor :meth:`solve_task`'s arrays (a copy would part the
        views P and q from the array the kernels read): rebuilt on the next solve."""
        return {**super().__getstate__(), "_arrays": {}}

    @property
    def regularization(self) -> float:
        """ProxQP's primal proximal parameter rho."""
        return self.settings["rho"]

    def solve_task(self, M: np.ndarray, r: np.ndarray, weight: float, target: np.ndarray | None,
                   A: np.ndarray | None = None, b: np.ndarray | None = None) -> np.ndarray | None:
        """x of min ||M x - r||^2 + weight ||x - target||^2 s.t. A x = b (target None: 0; A
        None: no row), or None, without a solve, where :meth:`solve` must decide: no object
        of this shape yet, a retry pending, a data check failed or a QP to scale.

        :func:`qpvfs.formulations.qp.task_qp`'s QP solved as by ``solve(qp, built=True)``,
        the same data, solve and verdict bit for bit, in fewer steps: P and q are built in
        this shape's arrays and checked by one kernel (:func:`~qpvfs.kernels.qp.task_data`),
        solved by the kept object, the result verified
        by :func:`~qpvfs.kernels.qp.task_verified`; a failure goes to the reference path
        with this very solve (its message, its retries)."""
        n, n_eq = M.shape[1], 0 if A is None else A.shape[0]
        solver = self._objects.get((n, n_eq, 0))
        if solver is None or self._cold:
            return None
        arrays = self._arrays.get(n)
        if arrays is None:
            work = np.empty(n * n + n + 10)
            arrays = self._arrays[n] = (work, *kernels.workspace_parts(work, n)[:2])
        work, P, q = arrays
        free = A is None and target is None  # the common QP: the kernels of fewer arguments
        if not (kernels.free_task_data(work, n, M, r, weight, self._limits) if free else kernels.task_data(
                work, n, M, r, weight, _EMPTY if target is None else target, *_rows(A, b), self._limits)):
            return None
        start = time.perf_counter()
        solver.update(P, q, A, b, None, None, None)
        solver.solve()
        elapsed_us = (time.perf_counter() - start) * 1e6
        res, x = solver.results, np.empty(n)
        if res.info.status == _SOLVED and (
                kernels.free_task_verified(work, n, res.x, self._limits, x) if free else kernels.task_verified(
                    work, n, *_rows(A, b), res.x, res.y if n_eq else _EMPTY, self._limits, x)):
            self.task_solve_us = elapsed_us
            return x
        self._ran = solver, elapsed_us
        qp = QP(P.copy(), q.copy(), None if A is None else A.copy(), None if A is None else b.copy())
        stats = work[n * n + n:].copy()
        values = stats.tolist()
        return self._retried(qp, values[:5], values[5:], stats).x

    def _solve(self, qp: QP) -> Solution:
        ran, self._ran = self._ran, None  # a solve of solve_task's, for its verdict
        solver, elapsed_us = ran or self._run(qp)
        shape, res = qp.shape, solver.results
        info = res.info
        if info.status != _SOLVED:
            self.fail(qp, info.status.name, detail=f"{info.iter} iterations ({info.iter_ext} "
                      f"outer), primal residual {info.pri_res:.3g}, dual residual {info.dua_res:.3g}")
        # copies: the next solve overwrites the solver's result vectors
        y = res.y.copy() if shape[1] else _EMPTY
        z = res.z.copy() if shape[2] else _EMPTY
        return Solution(res.x.copy(), y, z, "solved", info.iter, elapsed_us, self.name)

    def _run(self, qp: QP) -> tuple:
        """(the object that solved ``qp``, the µs its update and solve took)."""
        shape = qp.shape
        solver = self._objects.get(shape)
        start = time.perf_counter()
        if self._cold:  # the retry of a failed solve (:meth:`_forget`): one object, not kept
            solver, self._cold = self._create(qp, retry=self._cold), 0
        elif solver is None:
            solver = self._keep(shape, self._create(qp))
        else:
            solver.update(qp.P, qp.q, qp.A, qp.b, qp.C, qp.l, qp.u)
        solver.solve()
        return solver, (time.perf_counter() - start) * 1e6

    def _create(self, qp: QP, retry: int = 0):
        """A ProxQP object for ``qp`` with the settings, or those of retry ``retry``
        (:meth:`_forget`)."""
        solver = proxqp.dense.QP(qp.n, qp.n_eq, qp.n_in)
        s, opts = solver.settings, self.settings
        for key in ("eps_abs", "eps_rel", "eps_primal_inf", "eps_dual_inf", "max_iter", "max_iter_in"):
            setattr(s, key, opts[key])
        for key, value in (duality_gap(opts) if retry == 1 else {}).items():
            setattr(s, key, value)
        s.verbose = False
        s.initial_guess = (proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS if retry
                           else self._guess())
        rho = max(opts["rho"], RETRY_RHO) if retry else opts["rho"]
        solver.init(qp.P, qp.q, qp.A, qp.b, qp.C, qp.l, qp.u, rho=rho)
        return solver

    def _guess(self):
        """The initial guess of the kept objects (the ``warm_start`` setting)."""
        return (proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                if self.settings["warm_start"] else proxqp.InitialGuess.NO_INITIAL_GUESS)

    def _forget(self, attempt: int = 1) -> bool:
        """Drop the objects; retry ``attempt`` (1 or 2) runs on one fresh object from
        ProxQP's equality-constrained initial guess with rho >= :data:`RETRY_RHO`, the
        first with ProxQP's own duality-gap test too (:func:`duality_gap`), the second
        without it (for the QPs the gap test declares infeasible). At rho = 1e-12,
        ProxQP 0.8 can stop after two or three iterations at a non-optimal point with
        multipliers on inactive rows, reported solved (the duality-gap check catches it)."""
        super()._forget()
        self._cold = attempt if attempt <= 2 else 0
        return bool(self._cold)


def _rows(A: np.ndarray | None, b: np.ndarray | None) -> tuple:
    """(A, b) for the kernels: the empty block for no equality row."""
    return (kernels.NO_ROWS, _EMPTY) if A is None else (A, b)


def duality_gap(settings: dict) -> dict:
    """ProxQP's settings testing its duality gap at its residual tolerances: without them
    ProxQP stops where the primal and dual residuals are small but multipliers sit on
    inactive rows, 0.08 to 0.5 off the optimum, also from its equality-constrained guess at
    rho = 1e-6 (found by the long fuzz profile). Set for the first retry only, not for the
    kept objects nor the last retry: the test makes ProxQP declare infeasible the nearly
    infeasible level-2 QPs of an hqp cascade within hard rows (which hold only to the primal
    tolerance); the last retry solves those without it (and is verified as every result)."""
    return {"check_duality_gap": True, "eps_duality_gap_abs": settings["eps_abs"],
            "eps_duality_gap_rel": settings["eps_rel"]}
