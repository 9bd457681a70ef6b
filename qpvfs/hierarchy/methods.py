"""The four ways of resolving a stack of tasks, level by level (seed 000 (17)-(21), (40), (43)).

Levels i = 1..L in decreasing priority, with J~_i = J_i P_{i-1}, P_0 = I, qdot_0 = 0 and
r_i = -gain_i e_i - J_i qdot_{i-1} (what level i asks beyond what the levels above give):

    qdot_i = qdot_{i-1} + X_i r_i,    P_i = P_{i-1} - N_i,    qdot = qdot_L + P_L g.

- :class:`Classical`: X_i = (H_i J~_i)^+ H_i, N_i = X_i J~_i, H_i = activation_i diag(h_i):
  law (18) at depth 1; the activation cancels inside the pseudo-inverse.
- :class:`Continuous`: the continuous inverse (40) over the whole stack: the multilinear
  blend, over every fractional row and level activation, of the classical recursion at the
  binary activations (2^b of them): law (43) at depth 1.
- :class:`Intermediate`: X_i = (J~_i)^+ diag(activation_i h_i) (intermediate desired values:
  the level's desired task velocity blended row by row between -gain_i e_i and
  J_i qdot_{i-1}), N_i = (J~_i)^+ J~_i: the level keeps its degrees of freedom whatever a.

``eta`` > 0 replaces every pseudo-inverse by the damped inverse (31)-(32) (the damped
variant: bounded where J~_i loses rank because of the levels above). :meth:`step` is the
closed form of one level; :meth:`pieces` the least-squares problems the ``hqp`` cascade
solves for it, min ||M z - t||^2 with weight w: X_i r_i = sum w M^+ t and N_i = sum w M^+ M.
:class:`Continuous` has neither: every formulation blends its classical solutions
(:meth:`Continuous.patterns`).

:class:`Weighted` is the soft-priority alternative: one weighted least-squares problem.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpvfs.errors import BufferTooLargeError, DomainError
from qpvfs.compiled import compiled
from qpvfs.kernels import linalg as kernels
from qpvfs.operators import DEFAULT_MAX_BUFFER, _compiled_pinv, _damped_pinv, _default_rtol, _pinv, _subset_table
from qpvfs.task import Task
from qpvfs.validation import check_count, check_damping, check_positive

__all__ = ["METHODS", "Classical", "Continuous", "Intermediate", "Method", "Weighted"]


def projected_rtol(level, Jt: np.ndarray) -> float:
    """The relative singular-value threshold of a projected Jacobian J~ = J P of ``level``:
    numpy's max(k, n) eps, scaled by ||J||_F / ||J~||_F so that the cut is relative to the
    level's own J. The projectors of the levels above leave J~ components of rounding size
    (~eps ||J||) in the directions they took; relative to ||J~|| alone these pass for
    rank, and their pseudo-inverse reaches 1e13 (a posture below a camera task that
    leaves one direction)."""
    size, full = np.linalg.norm(Jt), level.norm
    rtol = _default_rtol(Jt.shape)
    return rtol if size >= full else (np.inf if size == 0.0 else rtol * full / size)


def null_projector(A: np.ndarray) -> np.ndarray:
    """W W^T, W the right singular vectors of ``A`` at or below numpy's cut (max(k, n) eps
    sigma_max): the projector onto null(A) from one SVD of the rows the levels above hold.
    The recursion P_{i-1} - N_i carries the errors of every level's V, eps kappa (3e-15 to
    4e-14 on an arm's camera task), which the next level's pseudo-inverse amplifies; this
    one is within eps (the kernels' QR where certified, else the SVD: exactly of rank
    dim null(A))."""
    P = np.empty((A.shape[1],) * 2)
    if compiled() and kernels.null_projector_into(A, _default_rtol(A.shape), P):
        return P
    _, s, vt = np.linalg.svd(A, full_matrices=True)
    rank = int(np.count_nonzero(s > _default_rtol(A.shape) * s[0])) if s.size and s[0] > 0.0 else 0
    W = vt[rank:]
    return W.T @ W


def inverse(M: np.ndarray, eta: float, rtol: float) -> np.ndarray:
    """M^+ with singular values at most rtol sigma_max cut (the kernels' pseudo-inverse), or
    with eta > 0 the damped M^dagger of (31)-(32) (the same cut)."""
    if not np.isfinite(rtol):  # J~ = 0: the levels above took every direction
        return np.zeros(M.shape[::-1])
    if eta:
        return _damped_pinv(M, eta, rtol)
    return _compiled_pinv(M, rtol) if compiled() else _pinv(M, rtol)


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

    def step(self, Jt: np.ndarray, r: np.ndarray, level, rtol: float) -> tuple[np.ndarray, np.ndarray | None]:
        """(X_i r_i, N_i) for the projected Jacobian ``Jt`` = J~_i and ``r`` = r_i, singular
        values at most ``rtol`` sigma_max cut (:func:`projected_rtol`); N_i is None where
        P_i comes from the rows :meth:`held` (:func:`null_projector`)."""
        raise NotImplementedError

    def held(self, level) -> np.ndarray | None:
        """The rows of ``level`` whose directions it holds from the levels below (for
        :func:`null_projector` of all the rows held so far), or None where P_i = P_{i-1} - N_i
        is not a projector (the damped variant)."""
        return None

    def pieces(self, Jt: np.ndarray, r: np.ndarray, level) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """[(w, M, t)]: X_i r_i = sum w M^+ t and N_i = sum w M^+ M."""
        raise NotImplementedError


class Classical(Method):
    """X_i = (H_i J~_i)^+ H_i, H_i = activation_i diag(h_i): law (18) at depth 1."""

    name, equation = "classical", "000 (18), recursive"

    def step(self, Jt, r, level, rtol):
        w = self._weights(level)
        M = w[:, None] * Jt
        X = inverse(M, self.eta, rtol)
        return X @ (w * r), X @ M if self.eta else None

    def held(self, level):
        """The rows with a h above max(k, n) eps of the level's largest (below, the row is
        zero to the pseudo-inverse's cut, and no QP resolves it)."""
        w = level.relative_weights
        return None if self.eta else level.J[w > _default_rtol(level.J.shape)]

    def pieces(self, Jt, r, level):
        w = self._weights(level)
        M = w[:, None] * Jt
        return [(1.0, M, w * r)]

    def _weights(self, level) -> np.ndarray:
        """H_i's diagonal: activation h damped (its scale matters there), else h / max(h)
        (:attr:`~qpvfs.hierarchy.Level.relative_weights`: the factor cancels, Theorem 4.1;
        rows at h ~ 1e-97 made a QP of 1e-194, a and h at 1e-200 a level of zeros)."""
        return level.weights if self.eta else level.relative_weights


class Continuous(Method):
    """The continuous inverse (40) of the whole stack: q̇ = sum_S w_S q̇_S, the multilinear
    interpolation over the stack's fractional coordinates (each row with 0 < h < 1 and
    each level with 0 < activation < 1) of the classical (lexicographic) solutions q̇_S at
    their binary values S, w_S = prod_{c in S} c prod_{c not in S} (1 - c) (as (40) weighs
    the subsets of a task's rows); the part due to g and the projector blend the same way.
    Law (43) at depth 1. ``max_buffer`` caps the fractional coordinates of the stack (2^b
    classical solutions). :meth:`patterns` gives the binary stacks and their weights."""

    name, equation = "continuous", "000 (40), (43), over the stack"
    defaults = {"eta": 0.0, "max_buffer": DEFAULT_MAX_BUFFER}

    def __init__(self, **params):
        super().__init__(**params)
        self.max_buffer = check_count("max_buffer", self.params["max_buffer"])
        self.classical = Classical(eta=self.eta)

    def patterns(self, levels) -> list[tuple[float, list]]:
        """[(w_S, the levels at S)] with w_S > 0: each fractional row or level at 0 and at 1
        (a level at activation 0 is kept, its rows at weight 0: its hard rows still hold)."""
        coords = []  # (level, row or None for the whole level, value)
        for i, level in enumerate(levels):
            if 0.0 < level.activation < 1.0:
                coords.append((i, None, level.activation))
            coords += [(i, int(r), level.h[r]) for r in np.flatnonzero((level.h > 0.0) & (level.h < 1.0))]
        if len(coords) > self.max_buffer:
            raise BufferTooLargeError(f"{self.name}: the stack has {len(coords)} fractional activations (rows "
                                      f"with 0 < h < 1, levels with 0 < activation < 1), more than max_buffer="
                                      f"{self.max_buffer}; the cost grows as 2^b classical solutions (raise "
                                      f"max_buffer to allow it)")
        values = np.array([c[2] for c in coords])
        out = []
        for subset in _subset_table(len(coords)):
            weight = float(np.where(subset, values, 1.0 - values).prod())
            if weight > 0.0:
                out.append((weight, [self._binary(i, level, coords, subset) for i, level in enumerate(levels)]))
        return out

    @staticmethod
    def _binary(i: int, level, coords, subset):
        """``level`` (index i) at the binary values ``subset`` of the stack's ``coords``."""
        h, a = (level.h >= 1.0).astype(float), float(level.activation >= 1.0)
        for (j, row, _), on in zip(coords, subset):
            if j == i and row is None:
                a = float(on)
            elif j == i:
                h[row] = float(on)
        if a == level.activation and np.array_equal(h, level.h):
            return level
        return level._at(h, a)


class Intermediate(Method):
    """X_i = (J~_i)^+ diag(a), a = activation_i h_i; N_i = (J~_i)^+ J~_i whatever a (the
    level, and each of its rows, keeps its place: at a = 0 it adds nothing to qdot but still
    holds its degrees of freedom)."""

    name, equation = "intermediate", "intermediate desired values, recursive"

    def step(self, Jt, r, level, rtol):
        X = inverse(Jt, self.eta, rtol)
        return X @ (level.weights * r), X @ Jt if self.eta else None

    def held(self, level):
        return None if self.eta else level.J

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
