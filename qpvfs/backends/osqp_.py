"""The ``osqp`` backend: persistent OSQP solvers updated in place.

The matrices are given to OSQP with a full dense sparsity pattern (the upper triangle of
P, every entry of the stacked constraint matrix [A; C]), so that any new data is a value
update (``Px``, ``Ax``) of the same solver; one solver per shape (n, n_eq + n_in),
warm-started from its previous solution. Equalities are rows with ``l = u``.
"""

from __future__ import annotations

import time

import numpy as np

from qpvfs.backends.base import QP, Backend, Solution
from qpvfs.errors import BackendError

__all__ = ["OsqpBackend"]

try:
    import osqp
    from scipy import sparse
except ImportError:  # pragma: no cover - the registry reports it
    osqp = None


class OsqpBackend(Backend):
    """OSQP (ADMM); settings in ``defaults`` (see ``docs/backends.md``)."""

    name = "osqp"
    defaults = {"eps_abs": 1e-9, "eps_rel": 0.0, "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12,
                "max_iter": 20_000, "sigma": 1e-12, "rho": 0.1, "adaptive_rho": True,
                "scaling": 0, "warm_starting": True, "polishing": False}
    positive = frozenset({"max_iter", "rho", "sigma", "eps_prim_inf", "eps_dual_inf"})

    def __init__(self, **settings):
        super().__init__(**settings)
        eps_abs, eps_rel = self.settings["eps_abs"], self.settings["eps_rel"]
        if not eps_abs + eps_rel > 0:  # OSQP's own check would print and raise OSQPException
            raise BackendError(f"backend 'osqp': eps_abs or eps_rel must be > 0; got "
                               f"eps_abs={eps_abs}, eps_rel={eps_rel}")

    @property
    def regularization(self) -> float:
        """OSQP's primal proximal parameter sigma."""
        return self.settings["sigma"]

    def _solve(self, qp: QP) -> Solution:
        M, l, u = qp.stacked()
        slot = self._objects.get(M.shape)
        start = time.perf_counter()
        try:  # OSQP raises (OSQPException, ValueError) when it cannot factor the KKT matrix
            if slot is None:
                slot = self._keep(M.shape, self._create(qp, M, l, u))
            else:
                slot.solver.update(q=qp.q, l=l, u=u, Px=qp.P[slot.triu], Ax=M.ravel(order="F"))
            res = slot.solver.solve(raise_error=False)
        except Exception as err:
            self._objects.pop(M.shape, None)
            self.raised(qp, err)
        elapsed_us = (time.perf_counter() - start) * 1e6
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            self.fail(qp, res.info.status, detail=f"{res.info.iter} iterations, primal residual "
                      f"{res.info.prim_res:.3g}, dual residual {res.info.dual_res:.3g}")
        m = qp.n_eq
        return Solution(res.x, res.y[:m], res.y[m:], "solved", int(res.info.iter), elapsed_us,
                        self.name)

    def _create(self, qp: QP, M, l, u):
        n, m = qp.n, M.shape[0]
        slot = _Slot(osqp.OSQP(), np.tril_indices(n)[::-1])  # upper triangle, column-major
        P = sparse.csc_matrix((qp.P[slot.triu], *_triu_pattern(n)), shape=(n, n))
        A = sparse.csc_matrix((M.ravel(order="F"), *_dense_pattern(m, n)), shape=(m, n))
        slot.solver.setup(P, qp.q, A, l, u, verbose=False, **self.settings)
        return slot


class _Slot:
    __slots__ = ("solver", "triu")

    def __init__(self, solver, triu):
        self.solver, self.triu = solver, triu


def _triu_pattern(n: int):
    """CSC (indices, indptr) of a full upper triangle of size n."""
    indices = np.concatenate([np.arange(j + 1) for j in range(n)])
    return indices, np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])


def _dense_pattern(m: int, n: int):
    """CSC (indices, indptr) of a full m x n matrix."""
    return np.tile(np.arange(m), n), m * np.arange(n + 1)
