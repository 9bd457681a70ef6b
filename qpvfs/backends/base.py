"""The base class of every solver backend: settings, solver objects, the verified solve.

:meth:`Backend.solve` checks the data (:mod:`qpvfs.backends.problem`), solves a large QP at
unit scale, and verifies the result (:mod:`qpvfs.backends.verification`); a persistent
backend whose reused solver fails is retried once on fresh solver objects. On the
formulations' path (``built=True``) the check and the verification run as compiled kernels
(:mod:`qpvfs.kernels.qp`) unless :mod:`qpvfs.compiled` selects the numpy reference, which
decides whatever a kernel does not pass.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import ClassVar, NoReturn

import numpy as np

from qpvfs.backends.problem import MAX_QP_MAGNITUDE, QP, SYMMETRY_RTOL, TINY, Solution, unit_scales
from qpvfs.backends.verification import ATOL_FACTOR, DUAL_RTOL, PRIMAL_RTOL, verify
from qpvfs.compiled import compiled
from qpvfs.errors import BackendError, SolverError
from qpvfs.kernels import qp as kernels

__all__ = ["ATOL_FACTOR", "DUAL_RTOL", "MAX_QP_MAGNITUDE", "PRIMAL_RTOL", "QP", "SYMMETRY_RTOL",
           "Backend", "Solution"]


class Backend:
    """Base class: subclasses implement :meth:`_solve`; :meth:`solve` checks data and result.

    ``settings`` are the solver's tolerances and options (see ``docs/backends.md``);
    ``regularization`` is the solver-internal primal proximal weight (ProxQP's rho,
    OSQP's sigma), 0 when the solver adds none.
    """

    name: ClassVar[str] = ""
    defaults: ClassVar[dict] = {}
    #: numeric settings that must be > 0 (the others must be >= 0)
    positive: ClassVar[frozenset] = frozenset({"max_iter"})
    #: whether settings go unchecked to a third-party solver (qpsolvers:, casadi:)
    passthrough: ClassVar[bool] = False
    #: most solver objects a persistent backend keeps, one per problem shape
    max_objects: ClassVar[int] = 32
    #: the solver's own absolute feasibility tolerance where it has no ``eps_abs`` (0: exact)
    solver_atol: float = 0.0
    #: whether the solver's duals are complementary by construction (an active-set solver):
    #: then the duality gap is verified too (the proximal and ADMM solvers do not test it)
    complementary: bool = False

    def __init__(self, **settings):
        unknown = set(settings) - set(self.defaults)
        if unknown and not self.passthrough:
            raise BackendError(
                f"unknown setting(s) {sorted(unknown)} for backend {self.name!r}; "
                f"known: {sorted(self.defaults)}"
            )
        for key in set(settings) - unknown:  # a pass-through solver's known kinds too
            self._check_setting(key, settings[key])
        self.settings = {**self.defaults, **settings}
        self._objects: dict[tuple, object] = {}

    def _check_setting(self, key: str, value) -> None:
        """Refuse a value of the wrong kind for ``key``: where the default is a bool, a bool
        or an int >= 0 (a flag, or a mode such as osqp's adaptive_rho 0-3); else an int (a
        count) or a finite number (a tolerance), >= 0 or > 0 (``positive``); None too where
        None is the default. 0-d arrays count as their scalar."""
        default, low = self.defaults[key], "> 0" if key in self.positive else ">= 0"
        if isinstance(value, np.ndarray) and value.ndim == 0:
            value = value.item()
        if isinstance(default, bool):
            ok = isinstance(value, (bool, np.bool_)) or (isinstance(value, Integral) and value >= 0)
            want = "a bool or an int mode >= 0"
        elif default is None and value is None:
            return
        else:
            count = isinstance(default, Integral)
            kind = Integral if count else Real
            ok = isinstance(value, kind) and not isinstance(value, (bool, np.bool_))
            ok = ok and math.isfinite(value) and (value > 0 if key in self.positive else value >= 0)
            want = f"{'an int' if count else 'a finite number'} {low}"
            want += " or None" if default is None else ""
        if not ok:
            raise BackendError(f"backend {self.name!r}: setting {key!r} must be {want}; "
                               f"got {value!r}")

    def settings_error(self, err: Exception) -> BackendError:
        """The :class:`BackendError` of a pass-through solver that raised ``err`` on its
        first use: the settings are the likely culprit (raise it ``from err``); its
        ``status`` is the solver's exception, as in :meth:`raised`."""
        kind, _, text = _status(err).partition(": ")
        error = BackendError(f"backend {self.name!r} raised {kind} on its first use with the "
                             f"settings {self.settings}: {text}")
        error.status = _status(err)
        return error

    def raised(self, qp: QP, err: Exception) -> NoReturn:
        """Raise the :class:`SolverError` of a pass-through solver that raised ``err`` on
        ``qp`` (after a first successful use, or on a problem it refuses)."""
        self.fail(qp, f"raised {_status(err)}", err)

    def __getstate__(self) -> dict:
        """The backend without its live solver objects (rebuilt on the next solve): a backend,
        and a law holding it, pickles."""
        return {**vars(self), "_objects": {}}

    def _keep(self, shape: tuple, solver):
        """Remember ``solver`` for problems of ``shape`` (forgetting the oldest if full)."""
        if len(self._objects) >= self.max_objects:
            self._objects.pop(next(iter(self._objects)))
        self._objects[shape] = solver
        return solver

    @property
    def regularization(self) -> float:
        """Solver-internal primal regularisation added to P (0: none)."""
        return 0.0

    @property
    def eps_abs(self) -> float:
        """The ``eps_abs`` setting where qpvfs knows (and checked) it, else 0: a setting
        passed through unchecked to a solver without one is not read."""
        return float(self.settings["eps_abs"]) if "eps_abs" in self.defaults else 0.0

    @property
    def atol(self) -> float:
        """The solver's stated absolute tolerance on residuals: its ``eps_abs`` setting where
        qpvfs knows it, else :attr:`solver_atol`."""
        return self.eps_abs if "eps_abs" in self.defaults else self.solver_atol

    def solve(self, qp: QP, *, built: bool = False) -> Solution:
        """Solve ``qp`` and verify the result (module docstring); raise :class:`SolverError`
        (with problem, status and residuals) on failure. ``built``: ``qp`` comes from
        :func:`qpvfs.formulations.qp.task_qp` (:meth:`QP.norms_quiet`: the checks that hold
        by construction are skipped; the magnitudes and bounds are checked).

        A solve that fails, or whose result fails the verification, is retried while a
        retry can differ (:meth:`_forget`): a persistent backend's reused (warm-started)
        solver once on fresh solver objects, so that its answer does not depend on the
        call history; ProxQP and qrqp as their backends say.
        """
        stats = _built_stats(qp) if built and compiled() else None
        if stats is not None:  # the compiled checks passed: no numpy call to silence
            return self._retried(qp, *stats)
        with np.errstate(over="ignore", invalid="ignore"):  # data or results near overflow
            return self._retried(qp, qp.norms_quiet(built))  # are refused, without a warning

    def _retried(self, qp: QP, norms, rows=None, packed=None) -> Solution:
        """The verified solve of ``qp`` and its retries (:meth:`solve`); ``rows`` and
        ``packed`` (the norms and row statistics as one array) come from the compiled data
        check (None: the numpy reference path)."""
        scales = unit_scales(qp, norms, rows)
        attempt = 0
        while True:
            try:
                return self._verified(qp, scales, norms, packed)
            except SolverError:
                attempt += 1
                if not self._forget(attempt):
                    raise

    def _verified(self, qp: QP, scales: tuple | None, norms, packed=None) -> Solution:
        """One solve of ``qp``, verified: a failure raises :class:`SolverError`. ``packed``
        (the norms first): the compiled verification first (:func:`qpvfs.kernels.qp.verified`);
        what it does not pass goes to the reference, which names the failure."""
        if scales is not None and packed is not None:
            with np.errstate(over="ignore", invalid="ignore"):
                sol = self._solve_scaled(qp, scales)
        else:
            sol = self._solve_scaled(qp, scales)
        atol = ATOL_FACTOR * self.atol
        if packed is not None and _kernel_verified(qp, sol, packed, atol, self.complementary):
            return sol
        with np.errstate(over="ignore", invalid="ignore"):
            failure = verify(qp, sol, norms, atol, self.complementary)
        if failure is not None:
            self.fail(qp, f"{sol.status} but {failure}")
        return sol

    def _solve_scaled(self, qp: QP, scales: tuple | None) -> Solution:
        """:meth:`_solve` on ``qp``, or on its unit-scale copy (:func:`~qpvfs.backends.problem.unit_scales`)."""
        if scales is None:
            return self._solve(qp)
        # x = s x', objective / (c s^2), row i / its norm (eq, rows; None: unscaled): exact,
        # powers of two; the duals scale back by c s / row norm
        s, c, eq, rows = scales
        A, b = _rows_scaled(qp.A, eq, s, qp.b)
        C, l, u = _rows_scaled(qp.C, rows, s, qp.l, qp.u)
        sol = self._solve(QP(qp.P / c, qp.q / (c * s), A, b, C, l, u))
        y, z = (c * s) * sol.y, (c * s) * sol.z
        if eq is not None and y.size:
            y /= eq
        if rows is not None and z.size:
            z /= rows
        return sol._replace(x=s * sol.x, y=y, z=z)

    def _solve(self, qp: QP) -> Solution:
        raise NotImplementedError

    def _forget(self, attempt: int = 1) -> bool:
        """Prepare retry number ``attempt`` of a failed solve: drop the solver objects, so
        that the next solve starts from scratch; whether to retry (here: the first time,
        if objects were kept; a fresh solve would repeat the failed one)."""
        kept = bool(self._objects)
        self._objects.clear()
        return attempt == 1 and kept

    def fail(self, qp: QP, status: object, cause: Exception | None = None, *,
             detail: str = "") -> NoReturn:
        """Raise the :class:`SolverError` of a failed solve of ``qp``; ``detail`` (the
        solver's iterations and residuals) follows the status in the message."""
        raise SolverError(
            f"backend {self.name!r} failed on a QP with n={qp.n}, {qp.n_eq} equalities, "
            f"{qp.n_in} inequalities: status {status}{f' ({detail})' if detail else ''}",
            status=status,
            problem=qp,
        ) from cause

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.settings})"


def _built_stats(qp: QP):
    """(norms, row statistics) of a built QP from the compiled data check, or None when a
    check fails there (the reference then decides: :meth:`QP.norms_quiet`)."""
    out = np.empty(10)
    A, b = (_NO_ROWS, _NO_VECTOR) if qp.A is None else (qp.A, qp.b)
    C, l, u = (_NO_ROWS, _NO_VECTOR, _NO_VECTOR) if qp.C is None else (qp.C, qp.l, qp.u)
    if not kernels.qp_stats(qp.P, qp.q, A, b, C, l, u, MAX_QP_MAGNITUDE, TINY, out):
        return None
    values = out.tolist()
    return values[:5], values[5:], out


def _kernel_verified(qp: QP, sol: Solution, norms: np.ndarray, atol: float, gap: bool) -> bool:
    """Whether the compiled verification passes ``sol`` (False: ask the reference);
    ``norms``: of P, q, A, b, C first."""
    x, y, z = sol.x, sol.y, sol.z
    if not (x.dtype == _F64 and x.shape == (qp.n,) and y.dtype == _F64 and z.dtype == _F64
            and y.ndim == 1 and z.ndim == 1):
        return False
    A, b = (_NO_ROWS, _NO_VECTOR) if qp.A is None else (qp.A, qp.b)
    C, l, u = (_NO_ROWS, _NO_VECTOR, _NO_VECTOR) if qp.C is None else (qp.C, qp.l, qp.u)
    return kernels.verified(qp.P, qp.q, A, b, C, l, u, x, y, z, norms, atol, PRIMAL_RTOL,
                            DUAL_RTOL, gap)


_NO_ROWS, _NO_VECTOR = kernels.NO_ROWS, kernels.NO_VECTOR
_F64 = np.dtype(np.float64)


def _rows_scaled(M, norms, s: float, *bounds):
    """The rows ``M`` (None: none) and their ``bounds`` at unit scale: each row divided by
    its norm (``norms``; None: rows unchanged), each bound by the norm times ``s``."""
    if M is None:
        return (M, *bounds)
    if norms is None:
        return (M, *(v / s for v in bounds))
    return (M / norms[:, None], *(v / (norms * s) for v in bounds))


def _status(err: Exception) -> str:
    """``Type: message`` of a solver's exception, its first and last lines if longer."""
    lines = str(err).strip().splitlines() or [""]
    text = lines[0] if len(lines) == 1 else f"{lines[0]} ... {lines[-1]}"
    return f"{type(err).__name__}: {text}"
