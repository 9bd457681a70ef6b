"""A dense QP, its data checks and its solution: what every backend takes and returns.

A backend solves::

    min_x  1/2 x^T P x + q^T x   s.t.   A x = b,   l <= C x <= u

with n about 6 to 20 (n >= 1). Every field is a float64 numpy array. ``l`` and ``u`` may
hold infinities; every finite entry of the data has a magnitude at most
:data:`MAX_QP_MAGNITUDE` (1e150), so that a product of two entries (1e300), and a sum of n
such products, stays finite: no solver overflows on data qpvfs accepts. P must be
symmetric (to :data:`SYMMETRY_RTOL`) and positive semidefinite; only symmetry is checked
(on a non-convex P the ``numpy`` backend returns a stationary point).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from qpvfs.errors import DomainError, ShapeError

__all__ = ["MAX_QP_MAGNITUDE", "QP", "SYMMETRY_RTOL", "Solution", "UNIT_SCALE_LOG2", "finite", "safe_norm",
           "row_stats", "unit_scales"]

_EMPTY = np.zeros(0)
#: largest ||P - P^T||_F / ||P||_F accepted: far above the rounding of a product M^T W M
SYMMETRY_RTOL = 1e-10
#: largest magnitude of a finite data entry: squares stay below 1e300, sums of them finite
MAX_QP_MAGNITUDE = 1e150
#: a QP whose solution or Hessian is larger than 2^UNIT_SCALE_LOG2 is solved at unit
#: scale (:func:`unit_scales`)
UNIT_SCALE_LOG2 = 16
_FIELDS = ("P", "q", "A", "b", "C", "l", "u")
_F64 = np.dtype(np.float64)


class QP(NamedTuple):
    """Dense QP data; ``A``/``b`` and ``C``/``l``/``u`` are optional (no rows). Immutable; a
    named tuple rather than a frozen dataclass: built at every solve, in a fifth of the
    time (0.5 against 2.5 µs)."""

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
        """Raise :class:`ShapeError`/:class:`DomainError` on bad types or shapes, NaN, inf or
        out-of-range data (:data:`MAX_QP_MAGNITUDE`) or a non-symmetric P.

        One pass when the data are good (a few µs, :meth:`_passes`); only a failure looks
        for the culprit (:meth:`_diagnose`).
        """
        self.norms()
        return self

    def norms(self) -> tuple[float, float, float, float, float]:
        """Check the data (:meth:`check`) and return the Frobenius norms of P, q, A, b and C
        (0 for an absent block), the scales of the verification."""
        with np.errstate(over="ignore", invalid="ignore"):  # data near overflow: refused, silently
            return self.norms_quiet()

    def norms_quiet(self, built: bool = False) -> tuple[float, float, float, float, float]:
        """:meth:`norms` for a caller that silences numpy's floating-point warnings
        (:meth:`qpvfs.backends.Backend.solve`); ``built``: the QP comes from
        :func:`qpvfs.formulations.qp.task_qp`, whose types, shapes and exactly symmetric P
        hold by construction: only the magnitudes and the bounds are checked."""
        squares = self._built_squares() if built else self._passes()
        if squares is None:
            self._diagnose()  # raises, or returns on a false alarm: norms without overflow
            return tuple(0.0 if a is None else safe_norm(a) for a in (self.P, self.q, self.A, self.b, self.C))
        return tuple(math.sqrt(v) for v in squares)

    def _passes(self) -> tuple[float, ...] | None:
        """The squared norms of P, q, A, b, C if every check passes, tested at once: types
        and shapes as tuples, the sums of squares (a NaN, an inf or an entry beyond
        MAX_QP_MAGNITUDE makes their total exceed MAX_QP_MAGNITUDE^2 or NaN), P's bytes against those of P^T
        (equal for a product M^T M; else :func:`_nearly_symmetric`) and the count of the
        rows with ``l <= u`` (false on a NaN bound); else None, perhaps a false alarm (many
        entries near the limit)."""
        P, q, A, b, C, l, u = self.P, self.q, self.A, self.b, self.C, self.l, self.u
        try:
            n = q.shape[0]
            if P.shape != (n, n) or q.shape != (n,) or n == 0:
                return None
            if P.dtype != _F64 or q.dtype != _F64:
                return None
            if P.tobytes() != P.tobytes("F") and not _nearly_symmetric(P):  # < 1 µs if equal
                return None
            squares = [_sq(P), _sq(q), 0.0, 0.0, 0.0]
            if (A is None and b is not None) or (C is None and (l is not None or u is not None)):
                return None
            if A is not None:
                m = A.shape[0]
                if A.shape != (m, n) or b.shape != (m,) or A.dtype != _F64 or b.dtype != _F64:
                    return None
                squares[2:4] = _sq(A), _sq(b)
            if C is not None:
                m = C.shape[0]
                if C.shape != (m, n) or l.shape != (m,) or u.shape != (m,):
                    return None
                if C.dtype != _F64 or l.dtype != _F64 or u.dtype != _F64:
                    return None
                if np.count_nonzero(l <= u) != m or not _bounds_in_range(l, u):
                    return None
                squares[4] = _sq(C)
        except (AttributeError, IndexError, TypeError):  # None or not an array: diagnosed below
            return None
        return squares if sum(squares) <= MAX_QP_MAGNITUDE**2 else None  # false on NaN

    def _built_squares(self) -> list[float] | None:
        """:meth:`_passes` without the type, shape and symmetry checks."""
        squares = [_sq(self.P), _sq(self.q), 0.0, 0.0, 0.0]
        if self.A is not None:
            squares[2:4] = _sq(self.A), _sq(self.b)
        if self.C is not None:
            l, u = self.l, self.u
            if np.count_nonzero(l <= u) != l.shape[0] or not _bounds_in_range(l, u):
                return None
            squares[4] = _sq(self.C)
        return squares if sum(squares) <= MAX_QP_MAGNITUDE**2 else None  # false on NaN

    def _diagnose(self) -> None:
        """Raise the error of the first failed check; return if none fails."""
        for name in _FIELDS:
            _check_type(name, getattr(self, name))
        if self.q is None or self.q.ndim != 1 or self.q.size == 0:
            raise ShapeError(f"QP.q must have shape (n,) with n >= 1 variables; got "
                             f"{np.shape(self.q)}")
        n = self.n
        for name, rows, a in (("b", "A", self.b), ("l", "C", self.l), ("u", "C", self.u)):
            if a is not None and getattr(self, rows) is None:
                raise ShapeError(f"QP.{name} must be None without QP.{rows} (no rows); got "
                                 f"{type(a).__name__} of shape {np.shape(a)}")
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
            for name, a in (("l", self.l), ("u", self.u)):
                big = (np.abs(a) > MAX_QP_MAGNITUDE) & (a != (-np.inf if name == "l" else np.inf))
                if big.any():
                    i = int(np.argmax(big))
                    raise DomainError(f"QP.{name} must be within +-{MAX_QP_MAGNITUDE:g} or "
                                      f"{'-' if name == 'l' else '+'}inf; found {a[i]} at "
                                      f"index ({i},)")
            if (self.l > self.u).any():
                i = int(np.argmax(self.l > self.u))
                raise DomainError(f"l must be <= u; row {i} has l={self.l[i]} > u={self.u[i]}")


def _sum(a: np.ndarray):
    """Sum of the entries of ``a``, as one dot product (faster than ``a.sum()``)."""
    return a.ravel().dot(_ones(a.size))


def _sq(a: np.ndarray) -> float:
    """Sum of the squares of ``a``: at most MAX_QP_MAGNITUDE^2 if every entry is in range
    (NaN or inf makes it non-finite; a false alarm on many entries near the limit); NaN
    where it underflows (below TINY) on a non-zero ``a``, whose norm :func:`safe_norm` gives."""
    v = a.ravel()
    square = float(v.dot(v))
    return square if square > TINY or not (square or v.any()) else math.nan


#: sums of squares below it have lost precision to underflow (entries below ~1e-145)
TINY = 1e-290


def safe_norm(a: np.ndarray) -> float:
    """The Frobenius norm of ``a`` computed at unit scale: no underflow or overflow (a P of
    1e-200 had the norm 0, and its QP was solved as an LP: ProxQP ran 40 s on it)."""
    peak = float(np.abs(a).max(initial=0.0))
    return peak * float(np.linalg.norm(a / peak)) if peak > 0.0 else 0.0


def _bounds_in_range(l: np.ndarray, u: np.ndarray) -> bool:
    """Whether every bound is -inf (l), +inf (u) or of magnitude <= MAX_QP_MAGNITUDE."""
    return not (np.count_nonzero(l > MAX_QP_MAGNITUDE) or np.count_nonzero(u < -MAX_QP_MAGNITUDE)
                or np.count_nonzero((l < -MAX_QP_MAGNITUDE) & (l > -np.inf))
                or np.count_nonzero((u > MAX_QP_MAGNITUDE) & (u < np.inf)))


def _check_type(name: str, a) -> None:
    """Refuse a field that is not a float64 array (None is diagnosed by the shape check)."""
    if a is not None and not (isinstance(a, np.ndarray) and a.dtype == _F64):
        got = f"{a.dtype} array" if isinstance(a, np.ndarray) else type(a).__name__
        raise DomainError(f"QP.{name} must be a float64 numpy array; got {got}")


@lru_cache(maxsize=256)
def _ones(size: int) -> np.ndarray:
    ones = np.ones(size)
    ones.flags.writeable = False
    return ones


def _check_shape(name: str, a, shape: tuple[int, ...]) -> None:
    if a is None or np.shape(a) != shape:
        raise ShapeError(f"QP.{name} must have shape {shape}; got {np.shape(a)}")


def _check(name: str, a, bound: bool = False) -> None:
    """Name the first NaN (or, unless ``bound``, inf or out-of-range) entry of ``a``; shapes
    already checked."""
    bad = np.isnan(a) if bound else ~np.isfinite(a)
    want = "not NaN" if bound else "finite"
    if not bad.any() and not bound:
        bad, want = np.abs(a) > MAX_QP_MAGNITUDE, f"of magnitude <= {MAX_QP_MAGNITUDE:g} (MAX_QP_MAGNITUDE)"
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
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


def finite(a: np.ndarray) -> bool:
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


def unit_scales(qp: QP, norms: tuple, rows: tuple | None = None) -> tuple | None:
    """Powers of two (s, c, eq, rows) that bring a badly scaled QP to unit scale, or None
    when neither its solution nor its Hessian exceeds 2^:data:`UNIT_SCALE_LOG2` in size and
    every equality and inequality row's norm is within 2^+-UNIT_SCALE_LOG2 (the common
    case: solved as given, bit for bit).

    eq and rows are the equality and inequality rows' norms to a factor of 2 (None: a
    block left as it is); s estimates the size of x (||q|| / ||P||, ||b|| / ||A|| or the
    |b_i| / ||A_i|| of scaled rows, the finite |bound_i| / ||C_i||), c that of P (of q / s
    for a zero P). An absolute tolerance (``eps_abs`` = 1e-9) on a solution of size 1e8
    asks for a relative accuracy of 1e-17, below rounding, and on a row of norm 1e-7 for a
    relative accuracy of 1e-2: ProxQP stalls on the first (millions of inner iterations)
    and on a solution of 1e84 behind a tiny row; on equality rows of norm 1e140 its
    iterates overflow to NaN and it runs to its iteration limit. Solving for x' = x / s
    with the objective divided by c s^2 and each scaled row divided by its norm is exact in
    floating point; the result is verified on the original QP. Small QPs are not scaled
    up: an iterative solver meets its absolute tolerance on them, while the relative
    accuracy scaling would demand is out of reach of ADMM on the ill-conditioned wls
    problems (cond ~ ||M||^2 / eps). ``rows``: :func:`row_stats`, if already computed.
    """
    nP, nq, nA, nb, _ = norms
    sizes = [nq / nP if nP else 0.0, nb / nA if nA else 0.0]
    if nP and max(sizes) < _SMALL and nP < _SMALL:  # the common case: neither is large
        s = c = 1.0
        large = False
    else:
        s, c = _sizes([r for r in sizes if r > 0.0], nP, nq)
        large = max(math.frexp(s)[1], math.frexp(c)[1]) > UNIT_SCALE_LOG2
    eq_min, eq_max, lo, hi, top = row_stats(qp) if rows is None else rows
    eq_in_range = not qp.n_eq or (_LOW < eq_min and eq_max < _HIGH)
    if qp.n_in:
        if large or not (_LOW < lo and hi < _HIGH and top < _SIZE * math.sqrt(lo)) or not eq_in_range:
            return _row_scales(qp, sizes, nP, nq)
    elif not eq_in_range:
        return _row_scales(qp, sizes, nP, nq)
    return (s, c, None, None) if large else None


def row_stats(qp: QP) -> tuple[float, float, float, float, float]:
    """The min and max squared row norms of A and of C (0 for no row) and the largest
    finite |bound| (0 if none): what :func:`unit_scales` reads of the rows."""
    stats = []
    for M in (qp.A, qp.C):
        squares = _row_squares(M) if M is not None and M.shape[0] else np.zeros(1)
        stats += [float(squares.min()), float(squares.max())]
    top = 0.0
    if qp.n_in:
        bounds = np.abs(np.concatenate((qp.l, qp.u)))
        bounds[bounds == np.inf] = 0.0
        top = float(bounds.max())
    return (*stats, top)


_SIZE = 2.0**UNIT_SCALE_LOG2
_SMALL = _SIZE / 2  # below it a size's power of two is at most 2^(UNIT_SCALE_LOG2 - 1)
_LOW, _HIGH = _SIZE**-2, _SIZE**2  # squared row norms within 2^+-UNIT_SCALE_LOG2


def _row_squares(M: np.ndarray) -> np.ndarray:
    """The squared norms of the rows of ``M``."""
    return np.einsum("ij,ij->i", M, M)


def _row_scales(qp: QP, sizes: list, nP: float, nq: float):
    """(s, c, eq, rows) of :func:`unit_scales` for a QP with rows; ``sizes`` those of x
    from q and from the equalities (||q|| / ||P||, ||b|| / ||A||)."""
    eq = _row_squares(qp.A) if qp.n_eq else None
    squares = _row_squares(qp.C) if qp.n_in else None
    if eq is not None:
        eq, within = _pow2_norms(eq)
        if within:
            eq = None
        else:  # scaled equality rows: their own sizes instead of ||b|| / ||A||
            sizes = [sizes[0], float(np.max(np.abs(qp.b) / eq))]
    rows = None
    if squares is not None:
        rows, within = _pow2_norms(squares)
        for bound, infinite in ((qp.l, -np.inf), (qp.u, np.inf)):
            finite = bound != infinite
            if finite.any():
                sizes = [*sizes, float(np.max(np.abs(bound[finite]) / rows[finite]))]
        if within:
            rows = None  # the bounds' sizes counted, the rows left as they are
    s, c = _sizes([r for r in sizes if r > 0.0], nP, nq)
    return s, c, eq, rows


def _pow2_norms(squares: np.ndarray) -> tuple[np.ndarray, bool]:
    """The row norms (``squares``: their squares) to a factor of 2, as powers of two (a
    zero row: 1), and whether all are within 2^+-UNIT_SCALE_LOG2."""
    exponents = np.frexp(np.sqrt(squares))[1]
    exponents[squares == 0.0] = 1  # a zero row: left as it is
    return np.ldexp(1.0, exponents - 1), bool(np.abs(exponents - 1).max() <= UNIT_SCALE_LOG2)


def _sizes(sizes: list, nP: float, nq: float) -> tuple[float, float]:
    """(s, c): the powers of two of the size of x (the largest of ``sizes``, 1 if none)
    and of P (of q / s for a zero P)."""
    s = _pow2(max(sizes)) if sizes else 1.0
    c = _pow2(nP) if nP else (_pow2(nq / s) if nq else 1.0)
    return s, c


def _pow2(value: float) -> float:
    """The power of two nearest ``value`` (> 0) in log scale."""
    return math.ldexp(1.0, round(math.log2(value)))
