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

casadi's proxqp plugin builds a new ProxQP solver at every call and offers no duality-gap
setting: ProxQP then stops on its primal and dual residuals alone, at points up to 1e-5
off the optimum with multipliers on inactive rows (52 of 1000 of the fuzz suite's
well-posed QPs on the plugin's default sparse backend, 4 of 500 on the dense one, used
here: n is small and the data dense). Its duality gap is verified as ProxQP's is on the
other backends, and its retry (a fresh call would repeat the failed one) runs at
eps_abs / 100: no failure is left in 5000 such QPs, the worst x 3e-6 off.

HiGHS (``casadi:highs``) is not offered (:data:`WITHDRAWN`): its QP solver fails on
well-posed strictly convex QPs in ways no setting or retry removes.
"""

from __future__ import annotations

import time

import numpy as np

from qpvfs.backends.base import QP, Backend, Solution
from qpvfs.backends.proxsuite_ import MAX_ITER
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
#: the plugins whose duals are tested for complementarity (Backend.complementary): the
#: active-set ones, and ProxQP (it stops on its residuals alone: module docstring)
_COMPLEMENTARY = {"daqp", "qpoases", "qrqp", "proxqp"}
#: the plugins whose retry resumes from the failed call's point and active set
_RESUMES = {"qrqp"}
#: the plugins whose retry runs at eps_abs divided by this (module docstring)
_TIGHTENS = {"proxqp": 100.0}

# plugin -> (its fixed options: quiet flags, proxqp's dense backend; its default
# tolerances); licensed plugins are left out
_PLUGINS = {
    "daqp": ({}, {}),
    "osqp": ({"osqp": {"verbose": False}},
             {"eps_abs": 1e-9, "eps_rel": 0.0, "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12,
              "max_iter": 20_000, "sigma": 1e-12, "polishing": False}),
    "proxqp": ({"proxqp": {"backend": "dense"}}, {"eps_abs": 1e-9, "eps_rel": 0.0, "max_iter": MAX_ITER}),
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
        fixed, self.defaults = _PLUGINS.get(plugin, ({}, {}))
        self.solver_atol = _ATOL.get(plugin, 0.0)
        self.complementary = plugin in _COMPLEMENTARY
        super().__init__(**settings)
        self._options = _options(plugin, fixed, self.settings)
        self._used = False  # until a first call returns, an exception blames the settings
        self._last: dict = {}  # qrqp: the start at the last call's result (for a retry)
        self._resume: dict = {}  # the start of the next call
        self._tight = False  # proxqp: the next call is the retry at a tighter eps_abs

    def _solve(self, qp: QP) -> Solution:
        M, lba, uba = qp.stacked()
        solver = self._objects.get(M.shape)
        if self._tight:  # the retry of a failed call (:meth:`_forget`): a function not kept
            solver, self._tight = self._create(*M.shape, tight=True), False
        elif solver is None:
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
        the failed call's x and multipliers, proxqp's runs once at a tighter eps_abs
        (module docstring)."""
        self._resume = self._last
        if self.plugin in _TIGHTENS:
            self._objects.clear()
            self._tight = attempt == 1
            return self._tight
        return super()._forget(attempt)

    def _create(self, m: int, n: int, tight: bool = False):
        """A conic function for m rows and n variables (``tight``: eps_abs / _TIGHTENS)."""
        sparsity = {"h": casadi.Sparsity.dense(n, n), "a": casadi.Sparsity.dense(m, n)}
        options = self._options
        if tight:
            eps_abs = self.settings["eps_abs"] / _TIGHTENS[self.plugin]
            options = _options(self.plugin, _PLUGINS[self.plugin][0], {**self.settings, "eps_abs": eps_abs})
        try:
            with captured_fd(1):  # qpOASES prints its licence banner, whatever its printLevel
                return casadi.conic("qp", self.plugin, sparsity, options)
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


def _options(plugin: str, fixed: dict, settings: dict) -> dict:
    """casadi options: the fixed ones, ``error_on_fail`` off, settings in the plugin's dict."""
    opts = {key: dict(value) if isinstance(value, dict) else value for key, value in fixed.items()}
    opts.get(plugin, opts).update(settings)
    opts["error_on_fail"] = False
    return opts


def _reason(err: Exception) -> str:
    """casadi's message without source locations: its first line (``Unknown option:
    tolerance``), and its last when the first only announces it (``... init for 'qp':``)."""
    lines = [line.split(": ", 1)[-1] for line in str(err).strip().splitlines()] or [""]
    return f"{lines[0]} {lines[-1]}" if lines[0].endswith(":") else lines[0]
