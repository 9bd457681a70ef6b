"""The four ways of resolving a stack of tasks, level by level (seed 000 (17)-(21), (40), (43)).

Levels i = 1..L in decreasing priority, with J~_i = J_i P_{i-1}, P_0 = I, qdot_0 = 0 and
r_i = -gain_i e_i - J_i qdot_{i-1} (what level i asks beyond what the levels above give):

    qdot_i = qdot_{i-1} + X_i r_i,    P_i = P_{i-1} - N_i,    qdot = qdot_L + P_L g.

- :class:`Classical`: X_i = (H_i J~_i)^+ H_i, N_i = X_i J~_i, H_i = activation_i diag(h_i):
  law (18) at depth 1; the activation cancels inside the pseudo-inverse.
- :class:`Continuous`: X_i = activation_i J~_i^(+)H_i, N_i = X_i J~_i, the continuous inverse
  (40) over the b buffer rows of the level (2^b subsets): law (43) at depth 1.
- :class:`Intermediate`: X_i = (J~_i)^+ diag(activation_i h_i) (intermediate desired values:
  the level's desired task velocity blended row by row between -gain_i e_i and
  J_i qdot_{i-1}), N_i = (J~_i)^+ J~_i: the level keeps its degrees of freedom whatever a.

``eta`` > 0 replaces every pseudo-inverse by the damped inverse (31)-(32) (the damped
variant: bounded where J~_i loses rank because of the levels above). :meth:`step` is the
closed form of one level; :meth:`pieces` the least-squares problems the ``hqp`` cascade
solves for it, min ||M z - t||^2 with weight w: X_i r_i = sum w M^+ t and N_i = sum w M^+ M
(one per subset of the buffer rows for :class:`Continuous`, as (43) is solved today).

:class:`Weighted` is the soft-priority alternative: one weighted least-squares problem.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpvfs.errors import BufferTooLargeError, DomainError
from qpvfs.operators import (
    DEFAULT_MAX_BUFFER,
    _continuous_operators,
    _damped_pinv,
    _default_rtol,
    _identity,
    _rank_factors,
    _subset_rows,
)
from qpvfs.task import Task
from qpvfs.validation import check_count, check_damping, check_positive

__all__ = ["METHODS", "Classical", "Continuous", "Intermediate", "Method", "Weighted"]


def projected_rtol(J: np.ndarray, Jt: np.ndarray) -> float:
    """The relative singular-value threshold of a projected Jacobian J~ = J P: numpy's
    max(k, n) eps, scaled by ||J||_F / ||J~||_F so that the cut is relative to the level's
    own J. The projectors of the levels above leave J~ components of rounding size
    (~eps ||J||) in the directions they took; relative to ||J~|| alone these pass for
    rank, and their pseudo-inverse reaches 1e13 (a posture below a camera task that
    leaves one direction)."""
    size, full = np.linalg.norm(Jt), np.linalg.norm(J)
    rtol = _default_rtol(J.shape)
    return rtol if size >= full else (np.inf if size == 0.0 else rtol * full / size)


def inverse_and_projector(M: np.ndarray, eta: float, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """(M^+, M^+ M) with singular values at most rtol sigma_max cut, M^+ M = V V^T over the
    kept ones (a projector to eps, where the product rounds to kappa eps); with eta > 0 the
    damped M^dagger of (31)-(32) and M^dagger M."""
    if eta:
        X = _damped_pinv(M, eta)
        return X, X @ M
    if not np.isfinite(rtol):  # J~ = 0: the levels above took every direction
        return np.zeros(M.shape[::-1]), np.zeros((M.shape[1],) * 2)
    u, s, vt = _rank_factors(M, rtol)
    if s.size and s[-1] <= rtol * s[0]:  # M = 0 within rtol: nothing kept
        return np.zeros(M.shape[::-1]), np.zeros((M.shape[1],) * 2)
    return (vt.T / s) @ u.T, vt.T @ vt


def _buffer(name: str, h: np.ndarray, max_buffer: int) -> np.ndarray:
    """The indices of the rows with 0 < h < 1, at most ``max_buffer`` of them."""
    buffer = np.flatnonzero((h > 0.0) & (h < 1.0))
    if buffer.size > max_buffer:
        raise BufferTooLargeError(f"{name}: a level has {buffer.size} rows with 0 < h < 1, more than "
                                  f"max_buffer={max_buffer}; the cost grows as 2^b pseudo-inverses "
                                  f"(raise max_buffer to allow it)")
    return buffer


def damped_continuous_inverse(J: np.ndarray, h: np.ndarray, eta: float, buffer: np.ndarray) -> np.ndarray:
    """(40) with every (H_S J)^+ replaced by the damped (H_S J)^dagger (one batched SVD)."""
    rows, weights = _subset_rows(h, buffer)
    u, s, vt = np.linalg.svd(rows[:, :, None] * J, full_matrices=False)
    return np.einsum("s,sji,sj,skj->ik", weights, vt, s / (s * s + eta * eta), u)


def _params(method, params: dict) -> dict:
    """The method's parameters over its defaults; an unknown one is a DomainError."""
    unknown = sorted(set(params) - set(method.defaults))
    if unknown:
        raise DomainError(f"method {method.name!r} has no parameter {unknown[0]!r}; its parameters are "
                          f"{sorted(method.defaults)}")
    return {**method.defaults, **params}


class Method:
    """Base class: the parameters, checked once; one level's closed form and QP pieces.

    ``defaults`` maps each parameter to its default; ``formulations`` are the formulations
    the method has (the first is its closed form).
    """

    name: ClassVar[str]
    equation: ClassVar[str]
    formulations: ClassVar[tuple[str, ...]] = ("closed_form", "hqp")
    defaults: ClassVar[dict] = {"eta": 0.0}

    def __init__(self, **params):
        self.params = _params(self, params)
        self.eta = check_damping("eta", self.params["eta"], zero=True)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params})"

    def step(self, Jt: np.ndarray, r: np.ndarray, level, rtol: float) -> tuple[np.ndarray, np.ndarray]:
        """(X_i r_i, N_i) for the projected Jacobian ``Jt`` = J~_i and ``r`` = r_i, singular
        values at most ``rtol`` sigma_max cut (:func:`projected_rtol`)."""
        raise NotImplementedError

    def pieces(self, Jt: np.ndarray, r: np.ndarray, level) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """[(w, M, t)]: X_i r_i = sum w M^+ t and N_i = sum w M^+ M."""
        raise NotImplementedError


class Classical(Method):
    """X_i = (H_i J~_i)^+ H_i, H_i = activation_i diag(h_i): law (18) at depth 1."""

    name, equation = "classical", "000 (18), recursive"

    def step(self, Jt, r, level, rtol):
        w = level.weights
        X, N = inverse_and_projector(w[:, None] * Jt, self.eta, rtol)
        return X @ (w * r), N

    def pieces(self, Jt, r, level):
        w = level.weights
        M = w[:, None] * Jt
        return [(1.0, M, w * r)]


class Continuous(Method):
    """X_i = activation_i J~_i^(+)H_i, the continuous inverse (40): law (43) at depth 1.

    ``max_buffer`` caps the buffer rows (0 < h < 1) of one level (2^b pseudo-inverses)."""

    name, equation = "continuous", "000 (40), (43), recursive"
    defaults = {"eta": 0.0, "max_buffer": DEFAULT_MAX_BUFFER}

    def __init__(self, **params):
        super().__init__(**params)
        self.max_buffer = check_count("max_buffer", self.params["max_buffer"])

    def step(self, Jt, r, level, rtol):
        a = level.activation
        if a == 0.0:
            return np.zeros(Jt.shape[1]), 0.0
        buffer = _buffer(self.name, level.h, self.max_buffer)
        if self.eta:
            X = a * damped_continuous_inverse(Jt, level.h, self.eta, buffer)
            return X @ r, X @ Jt
        if not np.isfinite(rtol):  # J~ = 0: the levels above took every direction
            return np.zeros(Jt.shape[1]), 0.0
        X, P = _continuous_operators(Jt, level.h, self.max_buffer, rtol)  # P = I - sum w_S V_S V_S^T
        return a * (X @ r), a * (_identity(Jt.shape[1]) - P)

    def pieces(self, Jt, r, level):
        a = level.activation
        if a == 0.0:
            return []
        rows, weights = _subset_rows(level.h, _buffer(self.name, level.h, self.max_buffer))
        return [(a * w, s[:, None] * Jt, s * r) for w, s in zip(weights, rows) if w]


class Intermediate(Method):
    """X_i = (J~_i)^+ diag(a), a = activation_i h_i; N_i = (J~_i)^+ J~_i whatever a (the
    level, and each of its rows, keeps its place: at a = 0 it adds nothing to qdot but still
    holds its degrees of freedom)."""

    name, equation = "intermediate", "intermediate desired values, recursive"

    def step(self, Jt, r, level, rtol):
        X, N = inverse_and_projector(Jt, self.eta, rtol)
        return X @ (level.weights * r), N

    def pieces(self, Jt, r, level):
        return [(1.0, Jt, level.weights * r)]


class Weighted:
    """Soft priorities: min sum_i factor^(i-1) ||diag(a_i h_i)^(1/2) (J_i qdot + gain_i e_i)||^2
    + damping ||qdot - g||^2, one weighted least-squares problem (as pink and mink users
    write a stack); ``factor`` in (0, 1], ``damping`` (unit of J^T J) > 0."""

    name, equation = "weighted", "weighted least squares"
    formulations = ("closed_form", "wls")
    defaults = {"factor": 1e-3, "damping": 1e-6}

    def __init__(self, **params):
        self.params = _params(self, params)
        self.factor = check_positive("factor", self.params["factor"])
        if self.factor > 1.0:
            raise DomainError(f"factor must lie in (0, 1] (level i weighs factor^(i-1)); got {self.factor}")
        self.damping = check_damping("damping", self.params["damping"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params})"

    def task(self, levels, gains) -> Task:
        """The one task min ||M qdot - t||^2 + damping ||qdot - g||^2 of the stack."""
        scale = [np.sqrt(self.factor ** i * level.weights) for i, level in enumerate(levels)]
        M = np.vstack([s[:, None] * level.J for s, level in zip(scale, levels)])
        t = np.concatenate([-gain * s * level.e for s, level, gain in zip(scale, levels, gains)])
        return Task(M, t, self.damping)


#: name -> method class
METHODS = {cls.name: cls for cls in (Classical, Continuous, Intermediate, Weighted)}
