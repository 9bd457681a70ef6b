"""Each law of :mod:`qpvfs.laws` as least-squares tasks: the data every formulation solves.

A law's command is a weighted sum of task solutions::

    qdot = sum_t main_t * solve(task_t, g=None) + sum_t secondary_t * solve(task_t with r = 0, g)

where ``solve(task, g)`` is the formulation's solution of min ||M qdot - r||^2 with the
secondary task g (a WLS regulariser or a lower HQP level). For the closed-form laws::

    (17) M = H^ J, r = -gain H^ e      (18) M = HJ, r = -gain H e     (19) (18), damping eta^2
    (20) M = H^ J, r = -gain H e       (21) M = HJ, r = -gain H^ e    (2)  (18) on (HJ, He)
    (8)  M = (He)^T HJ, r = -gain ||He||^2       (the 1-row norm task of seed 003)
    (27) (1 - lam) classical + lam norm           (29) classical main, P_lambda blend of both
    (43) sum over buffer subsets S of w_S (M = H_S J, r = -gain H_S e), w_S multilinear in h

H^ is the binary activation (1 where h != 0), H_S the binary activation of the active rows
plus S. With g, each solution adds the projection of g on the null space of its M: the
closed-form projector (I - A^+ A) of each law.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from qpvfs.activation import _adaptive_gain, _switching_weight
from qpvfs.backends import QP
from qpvfs.errors import BufferTooLargeError, UnknownNameError
from qpvfs.operators import _norm, _norm_direction

__all__ = ["Hard", "Task", "Term", "law_terms"]

#: hard constraints l <= C qdot <= u, as (C, l, u); None for none
Hard = tuple[np.ndarray, np.ndarray, np.ndarray] | None


@dataclass(frozen=True)
class Task:
    """Least-squares task min ||M qdot - r||^2; ``damping`` > 0 makes it the single damped
    problem min ||M qdot - r||^2 + damping ||qdot - g||^2 in every formulation (law (19))."""

    M: np.ndarray
    r: np.ndarray
    damping: float = 0.0

    def without_error(self) -> Task:
        """The same task with r = 0: its solution with g is the projected g."""
        return Task(self.M, np.zeros_like(self.r), self.damping)

    def qp(self, weight: float, target: np.ndarray | None, hard: Hard = None,
           A: np.ndarray | None = None, b: np.ndarray | None = None) -> QP:
        """min ||M qdot - r||^2 + weight ||qdot - target||^2 s.t. A qdot = b and ``hard``."""
        P = self.M.T @ self.M
        P += weight * _identity(P.shape[0])
        q = -(self.M.T @ self.r)
        if target is not None:
            q -= weight * target
        C, l, u = hard or (None, None, None)
        return QP(P, q, A, b, C, l, u)


@dataclass(frozen=True)
class Term:
    """A task and its weights in the main and the secondary parts of the command."""

    task: Task
    main: float = 1.0
    secondary: float = 1.0


@lru_cache(maxsize=None)
def _identity(n: int) -> np.ndarray:
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def _binary(h: np.ndarray) -> np.ndarray:
    return (h != 0.0).astype(float)


def _task(J, e, jac_rows, err_rows, gain, damping=0.0) -> Task:
    """min ||diag(jac_rows) J qdot + gain diag(err_rows) e||^2."""
    return Task(jac_rows[:, None] * J, -gain * (err_rows * e), damping)


def _norm_task(J, e, h, gain) -> Task:
    """e^T J qdot = -gain ||e||^2 on (HJ, He); no row where J^T e vanishes (P_||e|| = I)."""
    J, e = h[:, None] * J, h * e
    if _norm_direction(J, e) is None:
        return Task(np.zeros((0, J.shape[1])), np.zeros(0))
    return Task((J.T @ e)[None, :], np.array([-gain * float(e @ e)]))


def _switched(law, J, e, h, main_blend: bool) -> list[Term]:
    norm_e = _norm(h * e)
    lam = _switching_weight(norm_e, law.e0, law.e1)
    gain = law.gain
    if law.name == "large_projection_adaptive":
        gain *= _adaptive_gain(norm_e, lam)
    terms = [Term(_task(J, e, h, h, gain), 1.0 - lam if main_blend else 1.0, 1.0 - lam)]
    if lam > 0.0:
        terms.append(Term(_norm_task(J, e, h, law.gain), lam if main_blend else 0.0, lam))
    return terms


def _continuous(law, J, e, h) -> list[Term]:
    """The 2^b binary subset tasks of the buffer rows, with their multilinear weights."""
    buffer = np.flatnonzero((h > 0.0) & (h < 1.0))
    if buffer.size > law.max_buffer:
        raise BufferTooLargeError(
            f"continuous: {buffer.size} rows have 0 < h < 1, more than "
            f"max_buffer={law.max_buffer}; the cost grows as 2^b QPs"
        )
    terms = []
    for mask in range(2**buffer.size):
        inside = (mask >> np.arange(buffer.size)) & 1
        weight = float(np.prod(np.where(inside, h[buffer], 1.0 - h[buffer])))
        rows = (h >= 1.0).astype(float)
        rows[buffer] = inside
        terms.append(Term(_task(J, e, rows, rows, law.gain), weight, weight))
    return terms


#: the laws whose task takes the binary activation H^ (on J, on e or both)
_BINARY = frozenset({"full_approx", "approx_jacobian", "approx_error"})


def law_terms(law, J: np.ndarray, e: np.ndarray, h: np.ndarray) -> list[Term]:
    """The terms of the closed-form ``law`` (a :mod:`qpvfs.laws` instance) at (J, e, h)."""
    name, gain = law.name, law.gain
    hb = _binary(h) if name in _BINARY else h
    if name == "continuous":
        return _continuous(law, J, e, h)
    if name in ("norm_switched", "large_projection", "large_projection_adaptive"):
        return _switched(law, J, e, h, main_blend=(name == "norm_switched"))
    if name == "norm":
        return [Term(_norm_task(J, e, h, gain))]
    if name == "classical" and law.params["gain_schedule"] == "norm":
        gain *= float(np.linalg.norm(h * e))
    rows = {"full_approx": (hb, hb), "no_approx": (h, h), "dls": (h, h),
            "approx_jacobian": (hb, h), "approx_error": (h, hb), "classical": (h, h)}
    if name not in rows:
        raise UnknownNameError(f"law {name!r} has no least-squares form in qpvfs.formulations")
    jac_rows, err_rows = rows[name]
    return [Term(_task(J, e, jac_rows, err_rows, gain, law.eta**2 if name == "dls" else 0.0))]
