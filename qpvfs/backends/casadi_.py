"""The ``casadi:<plugin>`` backends: casadi's ``conic`` interface, built once per shape.

A ``casadi.conic`` function is created per (n, n_eq + n_in) dense sparsity pattern on
first use and called with new values afterwards: the conic function and its plugin
instance are reused instead of being rebuilt at every control iteration. Equalities are
rows with ``lba = uba``. Settings are passed to the plugin's own options (those in the
defaults table are checked by kind when the backend is made); casadi's error on an
unknown or ill-typed one (at creation, or at the first call) becomes a
:class:`BackendError` naming the settings, a later one a :class:`SolverError`.

qpOASES hot-starts every call after the first from the previous working set and can
return a non-optimal point as solved (a ``decrease`` law called with e, then e = 0, then a
g that already decreases ||e|| returned 8/7 g with a stale multiplier); the verification
of :meth:`Backend.solve` detects it (the duality gap) and solves again on a fresh
function.

qrqp stops as converged after a blocked step (step length < 1) when its most violated row
is already in its active set ("no improvement possible", ``casadi_qp_pr_index``), and
returns a point 0.3 to 1.1 outside that row as a success (5 of 2000 random well-posed QPs
with active rows; found by the long fuzz profile), or fails on a singular active set
("Failed to calculate search direction"). Its retry (:meth:`CasadiBackend._forget`) resumes
from the returned x and multipliers (``x0``, ``lam_a0``: its active set, without the rows
it enforces with a zero multiplier), from which it completes the iterations: the optimum
on all 28 such QPs of 20,000 (the full multipliers: 5 failures; x alone: 17).

HiGHS (``casadi:highs``) is not offered (:data:`WITHDRAWN`): its QP solver fails on
well-posed strictly convex QPs in ways no setting or retry removes.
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
#: (5e6 eps), qrqp's constr_viol_tol
_ATOL = {"daqp": 1e-6, "qpoases": 1e-9, "qrqp": 1e-8}
#: the active-set plugins: complementary duals (Backend.complementary)
_ACTIVE_SET = {"daqp", "qpoases", "qrqp"}
#: the plugins whose retry resumes from the failed call's point and active set
_RESUMES = {"qrqp"}

# plugin -> (its quiet options, its default tolerances); licensed plugins are left out
_PLUGINS = {
    "daqp": ({}, {}),
    "osqp": ({"osqp": {"verbose": False}},
             {"eps_abs": 1e-9, "eps_rel": 0.0, "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12,
              "max_iter": 20_000, "sigma": 1e-12, "polishing": False}),
    "proxqp": ({"proxqp": {}}, {"eps_abs": 1e-9, "eps_rel": 0.0}),
    "qpoases": ({"printLevel": "none"}, {}),
    "qrqp": ({"print_iter": False, "print_header": False, "print_info": False}, {}),
}

#: plugins casadi loads that qpvfs does not offer, and why (get_backend's error says it)
WITHDRAWN = {
    "highs": "HiGHS 1.13's QP solver fails on about 7 in 10,000 well-posed strictly convex "
             "QPs with inequality rows (status 'Not Set' or 'Unbounded', or a NaN x), whatever "
             "its settings, and returns row duals of an earlier iterate (a stationarity "
             "residual of 1e-4 at the optimal x); use casadi:daqp, casadi:qpoases or casadi:qrqp",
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
        self._last: dict = {}  # qrqp: the start at the last call's result (for a retry)
        self._resume: dict = {}  # the start of the next call

    def _solve(self, qp: QP) -> Solution:
        M, lba, uba = qp.stacked()
        solver = self._objects.get(M.shape)
        if solver is None:
            solver = self._keep(M.shape, self._create(*M.shape))
        start = time.perf_counter()
        start_at, self._resume = self._resume, {}
        try:
            out = solver(h=qp.P, g=qp.q, a=M, lba=lba, uba=uba, **start_at)
        except Exception as err:  # a plugin may read some options only here
            if self._used:
                self.raised(qp, err)
            raise self.settings_error(err) from err
        elapsed_us = (time.perf_counter() - start) * 1e6
        self._used = True
        if self.plugin in _RESUMES:
            self._last = {"x0": np.asarray(out["x"]), **{f"{key}0": _active_set(out[key])
                                                        for key in ("lam_a", "lam_x")}}
        stats = solver.stats()
        if not stats.get("success", False):
            self.fail(qp, stats.get("return_status", "failed"))
        lam = np.asarray(out["lam_a"]).ravel()[: qp.n_eq + qp.n_in]
        return Solution(np.asarray(out["x"]).ravel(), lam[: qp.n_eq], lam[qp.n_eq:], "solved",
                        max(int(stats.get("iter_count", 0)), 0), elapsed_us, self.name)

    def _forget(self, attempt: int = 1) -> bool:
        """Drop the functions before the retry of a failed call; qrqp's retry resumes from
        the failed call's x and multipliers (module docstring)."""
        self._resume = self._last
        return super()._forget(attempt)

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


def _active_set(lam) -> np.ndarray:
    """qrqp's multipliers without the rows it enforces with a zero multiplier (marked
    +-DBL_MIN): resuming with them, qrqp can fail again ("Failed to calculate search
    direction" on a singular active set)."""
    lam = np.asarray(lam)
    return np.where(np.abs(lam) <= _DBL_MIN, 0.0, lam)


_DBL_MIN = float(np.finfo(float).tiny)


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
