"""The ``casadi:<plugin>`` backends: casadi's ``conic`` interface, built once per shape.

A ``casadi.conic`` function is created per (n, n_eq + n_in) dense sparsity pattern on
first use and called with new values afterwards: the conic function and its plugin
instance are reused instead of being rebuilt at every control iteration. Equalities are
rows with ``lba = uba``. Settings are passed to the plugin's own options (those in the
defaults table are checked by kind when the backend is made); casadi's error on an
unknown or ill-typed one (at creation, or at the first call for highs) becomes a
:class:`BackendError` naming the settings, a later one a :class:`SolverError`.

HiGHS's QP solver returns its starting point as ``Optimal`` after 0 iterations on some
problems with fewer constraint rows than variables (31 of 200 random integer least-squares
problems with 0-3 rows; any unconstrained one with an integer Jacobian of rank < n): the
``highs`` backend appends the n rows ``-inf <= x <= inf`` (the identity, free), on which it
solves all of them.

qpOASES hot-starts every call after the first from the previous working set and can
return a non-optimal point as solved (a ``decrease`` law called with e, then e = 0, then a
g that already decreases ||e|| returned 8/7 g with a stale multiplier); the verification
of :meth:`Backend.solve` detects it (the duality gap) and solves again on a fresh
function.
"""

from __future__ import annotations

import time

import numpy as np

from qpvfs.backends.base import QP, Backend, Solution
from qpvfs.c_output import captured_fd
from qpvfs.errors import BackendError

__all__ = ["CasadiBackend", "casadi_names"]

try:
    import casadi
except ImportError:  # pragma: no cover - the registry reports it
    casadi = None

#: the plugins' own absolute tolerances: DAQP's primal_tol, qpOASES's termination tolerance
#: (5e6 eps), qrqp's constr_viol_tol; HiGHS's QP: measured (stationarity to 2.2e-6 on the
#: wls problems of tests/test_formulations.py, its feasibility tolerances being 1e-7)
_ATOL = {"daqp": 1e-6, "highs": 1e-6, "qpoases": 1e-9, "qrqp": 1e-8}
#: the active-set plugins: complementary duals (Backend.complementary)
_ACTIVE_SET = {"daqp", "highs", "qpoases", "qrqp"}

# plugin -> (its quiet options, its default tolerances); licensed plugins are left out
_PLUGINS = {
    "daqp": ({}, {}),
    "highs": ({"highs": {"output_flag": False}}, {"qp_regularization_value": 1e-12}),
    "osqp": ({"osqp": {"verbose": False}},
             {"eps_abs": 1e-9, "eps_rel": 0.0, "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12,
              "max_iter": 20_000, "sigma": 1e-12, "polishing": False}),
    "proxqp": ({"proxqp": {}}, {"eps_abs": 1e-9, "eps_rel": 0.0}),
    "qpoases": ({"printLevel": "none"}, {}),
    "qrqp": ({"print_iter": False, "print_header": False, "print_info": False}, {}),
}


def casadi_names() -> list[str]:
    """Backend names ``casadi:<plugin>`` of the conic plugins casadi can load."""
    if casadi is None:
        return []
    return [f"casadi:{p}" for p in _PLUGINS if casadi.has_conic(p)]


class CasadiBackend(Backend):
    """``casadi.conic(plugin)``; settings go to the plugin's options."""

    passthrough = True

    def __init__(self, plugin: str, **settings):
        self.name = f"casadi:{plugin}"
        self.plugin = plugin
        quiet, self.defaults = _PLUGINS.get(plugin, ({}, {}))
        self.solver_atol = _ATOL.get(plugin, 0.0)
        self.complementary = plugin in _ACTIVE_SET
        super().__init__(**settings)
        self._options = _options(plugin, quiet, self.settings)
        self._used = False  # until a first call returns, an exception blames the settings

    def _solve(self, qp: QP) -> Solution:
        M, lba, uba = qp.stacked()
        if self.plugin == "highs":  # free identity rows: see the module docstring
            M, lba, uba = _with_free_rows(M, lba, uba)
        solver = self._objects.get(M.shape)
        if solver is None:
            solver = self._keep(M.shape, self._create(*M.shape))
        start = time.perf_counter()
        try:
            out = solver(h=qp.P, g=qp.q, a=M, lba=lba, uba=uba)
        except Exception as err:  # some plugins (highs) read their options only here
            if self._used:
                self.raised(qp, err)
            raise self.settings_error(err) from err
        elapsed_us = (time.perf_counter() - start) * 1e6
        self._used = True
        stats = solver.stats()
        if not stats.get("success", False):
            self.fail(qp, stats.get("return_status", "failed"))
        lam = np.asarray(out["lam_a"]).ravel()[: qp.n_eq + qp.n_in]
        return Solution(np.asarray(out["x"]).ravel(), lam[: qp.n_eq], lam[qp.n_eq:], "solved",
                        max(int(stats.get("iter_count", 0)), 0), elapsed_us, self.name)

    def _create(self, m: int, n: int):
        sparsity = {"h": casadi.Sparsity.dense(n, n), "a": casadi.Sparsity.dense(m, n)}
        try:
            with captured_fd(1):  # qpOASES prints its licence banner, whatever its printLevel
                return casadi.conic("qp", self.plugin, sparsity, self._options)
        except RuntimeError as err:  # casadi reports unknown options this way
            error = BackendError(f"backend {self.name!r} rejected its settings "
                                 f"{self.settings}: {_reason(err)}")
            error.status = _reason(err)
            raise error from err


def _with_free_rows(M: np.ndarray, lba: np.ndarray, uba: np.ndarray):
    """``[M; I]`` with the bounds ``-inf <= x <= inf`` on the identity rows."""
    n = M.shape[1]
    free = np.full(n, np.inf)
    return np.vstack([M, np.eye(n)]), np.concatenate([lba, -free]), np.concatenate([uba, free])


def _options(plugin: str, quiet: dict, settings: dict) -> dict:
    """casadi options: quiet flags, ``error_on_fail`` off, settings in the plugin's dict."""
    opts = {key: dict(value) if isinstance(value, dict) else value for key, value in quiet.items()}
    opts.get(plugin, opts).update(settings)
    opts["error_on_fail"] = False
    return opts


def _reason(err: Exception) -> str:
    """casadi's message without source locations: its first line (``Unknown option:
    tolerance``), and its last when the first only announces it (``... init for 'qp':``)."""
    lines = [line.split(": ", 1)[-1] for line in str(err).strip().splitlines()] or [""]
    return f"{lines[0]} {lines[-1]}" if lines[0].endswith(":") else lines[0]
