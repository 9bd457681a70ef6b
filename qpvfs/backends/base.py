"""The backend protocol: a dense QP, its solution, and the base class of every solver.

A backend solves::

    min_x  1/2 x^T P x + q^T x   s.t.   A x = b,   l <= C x <= u

with n about 6 to 20. ``l`` and ``u`` may hold infinities; the rest must be finite. P must
be symmetric (to :data:`SYMMETRY_RTOL`) and positive semidefinite; only symmetry is
checked (on a non-convex P the ``numpy`` backend returns a stationary point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from numbers import Integral, Real
from typing import ClassVar, NamedTuple, NoReturn

import numpy as np

from qpvfs.errors import BackendError, DomainError, ShapeError, SolverError

__all__ = ["QP", "Backend", "Solution"]

_EMPTY = np.zeros(0)
#: largest ||P - P^T||_F / ||P||_F accepted: far above the rounding of a product M^T W M
SYMMETRY_RTOL = 1e-10


@dataclass(frozen=True)
class QP:
    """Dense QP data; ``A``/``b`` and ``C``/``l``/``u`` are optional (no rows)."""

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    C: np.ndarray | None = None
    l: np.ndarray | None = None
    u: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.q.shape[0]

    @property
    def n_eq(self) -> int:
        """Number of equality rows."""
        return 0 if self.A is None else self.A.shape[0]

    @property
    def n_in(self) -> int:
        """Number of two-sided inequality rows."""
        return 0 if self.C is None else self.C.shape[0]

    @property
    def shape(self) -> tuple[int, int, int]:
        """(n, n_eq, n_in)."""
        A, C = self.A, self.C
        return self.q.shape[0], 0 if A is None else A.shape[0], 0 if C is None else C.shape[0]

    def stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One two-sided block ``[A; C] x`` in ``[[b; l], [b; u]]`` (equalities first)."""
        blocks = [(self.A, self.b, self.b)] if self.n_eq else []
        if self.n_in:
            blocks.append((self.C, self.l, self.u))
        if len(blocks) == 2:
            (A, b, _), (C, l, u) = blocks
            return np.vstack([A, C]), np.concatenate([b, l]), np.concatenate([b, u])
        return blocks[0] if blocks else (np.zeros((0, self.n)), _EMPTY, _EMPTY)

    def check(self) -> QP:
        """Raise :class:`ShapeError`/:class:`DomainError` on bad shapes, NaN or inf data or
        a non-symmetric P.

        One pass when the data are good (a few µs, :meth:`_passes`); only a failure looks
        for the culprit (:meth:`_diagnose`).
        """
        if not self._passes():
            self._diagnose()
        return self

    def _passes(self) -> bool:
        """Whether every check passes, tested at once: shapes as tuples, the sum of P, q, A,
        b, C (a NaN or inf makes it non-finite), P's bytes against those of P^T (equal for
        a product M^T M; else :func:`_nearly_symmetric`) and the count of the rows with
        ``l <= u`` (false on a NaN bound). False may be a false alarm (an overflow)."""
        P, q, A, b, C, l, u = self.P, self.q, self.A, self.b, self.C, self.l, self.u
        try:
            n = q.shape[0]
            if P.shape != (n, n) or q.shape != (n,):
                return False
            if P.tobytes() != P.tobytes("F") and not _nearly_symmetric(P):  # < 1 µs if equal
                return False
            total = _sum(P) + _sum(q)
            if A is not None:
                m = A.shape[0]
                if A.shape != (m, n) or b.shape != (m,):
                    return False
                total += _sum(A) + _sum(b)
            if C is not None:
                m = C.shape[0]
                if C.shape != (m, n) or l.shape != (m,) or u.shape != (m,):
                    return False
                if np.count_nonzero(l <= u) != m:
                    return False
                total += _sum(C)
        except (AttributeError, IndexError):  # None or not an array: diagnosed below
            return False
        return math.isfinite(total)

    def _diagnose(self) -> None:
        """Raise the error of the first failed check; return if none fails."""
        n = self.n
        data = [("P", self.P, (n, n)), ("q", self.q, (n,))]
        if self.A is not None:
            data += [("A", self.A, (self.n_eq, n)), ("b", self.b, (self.n_eq,))]
        if self.C is not None:
            data.append(("C", self.C, (self.n_in, n)))
        for name, a, shape in data:
            _check_shape(name, a, shape)
        for name, a, _ in data:
            _check(name, a)
        _check_symmetric(self.P)
        if self.C is not None:
            for name, a in (("l", self.l), ("u", self.u)):
                _check_shape(name, a, (self.n_in,))
            _check("l", self.l, bound=True)
            _check("u", self.u, bound=True)
            if (self.l > self.u).any():
                i = int(np.argmax(self.l > self.u))
                raise DomainError(f"l must be <= u; row {i} has l={self.l[i]} > u={self.u[i]}")


def _sum(a: np.ndarray):
    """Sum of the entries of ``a``, as one dot product (faster than ``a.sum()``)."""
    return a.ravel().dot(_ones(a.size))


@lru_cache(maxsize=256)
def _ones(size: int) -> np.ndarray:
    ones = np.ones(size)
    ones.flags.writeable = False
    return ones


def _check_shape(name: str, a, shape: tuple[int, ...]) -> None:
    if a is None or np.shape(a) != shape:
        raise ShapeError(f"QP.{name} must have shape {shape}; got {np.shape(a)}")


def _check(name: str, a, bound: bool = False) -> None:
    """Name the first NaN (or, unless ``bound``, inf) entry of ``a``; shapes already checked."""
    bad = np.isnan(a) if bound else ~np.isfinite(a)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        want = "not NaN" if bound else "finite"
        raise DomainError(f"QP.{name} must be {want}; found {a[where]} at index {where}")


def _nearly_symmetric(P: np.ndarray) -> bool:
    """||P - P^T||_F <= SYMMETRY_RTOL ||P||_F, unscaled: false on an overflow or a NaN."""
    p, d = P.ravel(), (P - P.T).ravel()
    return bool(d.dot(d) <= SYMMETRY_RTOL**2 * p.dot(p) < math.inf)


def _check_symmetric(P: np.ndarray) -> None:
    """Refuse ||P - P^T||_F > SYMMETRY_RTOL ||P||_F (scaled: no false alarm on overflow)."""
    scale = np.abs(P).max(initial=0.0)
    if scale > 0.0 and np.linalg.norm((P - P.T) / scale) > SYMMETRY_RTOL * np.linalg.norm(P / scale):
        i, j = np.unravel_index(np.argmax(np.abs(P - P.T)), P.shape)
        raise DomainError(f"QP.P must be symmetric (||P - P^T|| <= {SYMMETRY_RTOL:g} ||P||); "
                          f"found P[{i}, {j}]={P[i, j]} and P[{j}, {i}]={P[j, i]}")


def _finite(a: np.ndarray) -> bool:
    """Whether every entry is finite; fast path: a NaN or an inf makes the sum non-finite."""
    return math.isfinite(_sum(a)) or bool(np.isfinite(a).all())


class Solution(NamedTuple):
    """What a backend returns: a found solution, never ``None``; immutable.

    ``y`` holds the equality duals, ``z`` the inequality duals (positive on an active
    upper bound, negative on an active lower bound), ``solve_time_us`` the wall time of
    the raw solver call (update + solve, without qpvfs's checks) in microseconds. A named
    tuple rather than a frozen dataclass: built at every solve, in a third of the time.
    """

    x: np.ndarray
    y: np.ndarray = _EMPTY
    z: np.ndarray = _EMPTY
    status: str = "solved"
    iterations: int = 0
    solve_time_us: float = 0.0
    backend: str = ""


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

    def __init__(self, **settings):
        if not self.passthrough:
            unknown = set(settings) - set(self.defaults)
            if unknown:
                raise BackendError(
                    f"unknown setting(s) {sorted(unknown)} for backend {self.name!r}; "
                    f"known: {sorted(self.defaults)}"
                )
            for key, value in settings.items():
                self._check_setting(key, value)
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
        first use: the settings are the likely culprit (raise it ``from err``)."""
        lines = str(err).strip().splitlines() or [""]
        text = lines[0] if len(lines) == 1 else f"{lines[0]} ... {lines[-1]}"
        return BackendError(f"backend {self.name!r} raised {type(err).__name__} on its first "
                            f"use with the settings {self.settings}: {text}")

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

    def solve(self, qp: QP) -> Solution:
        """Solve ``qp``; raise :class:`SolverError` (with problem and status) on failure."""
        sol = self._solve(qp.check())
        if not _finite(sol.x):
            self.fail(qp, f"{sol.status} with a non-finite x")
        return sol

    def _solve(self, qp: QP) -> Solution:
        raise NotImplementedError

    def fail(self, qp: QP, status: object) -> NoReturn:
        """Raise the :class:`SolverError` of a failed solve of ``qp``."""
        raise SolverError(
            f"backend {self.name!r} failed on a QP with n={qp.n}, {qp.n_eq} equalities, "
            f"{qp.n_in} inequalities: status {status}",
            status=status,
            problem=qp,
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.settings})"

