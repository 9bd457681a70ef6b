"""One level of a stack of tasks: its Jacobian, error, per-row and whole-task activations.

A :class:`Level` is checked and copied when it is built, like every other input
(:mod:`qpvfs.validation`); a stack checks that its levels agree (same n, the context its
constraints read) at each call.
"""

from __future__ import annotations

import numpy as np

from qpvfs.constraints import make_constraint
from qpvfs.errors import DomainError
from qpvfs.validation import check_positive, check_real, check_task, frozen_copy

__all__ = ["Level", "check_unit"]


def check_unit(name: str, value) -> float:
    """A real scalar in [0, 1]."""
    if type(value) is float and 0.0 <= value <= 1.0:  # the common case, as is (not NaN)
        return value
    x = check_real(name, value)
    if not 0.0 <= x <= 1.0:
        raise DomainError(f"{name} must lie in [0, 1]; got {x}")
    return x


class Level:
    """One prioritised task: min ||J qdot + gain e||^2 over the rows with h > 0.

    Parameters
    ----------
    J : (k, n) task Jacobian (k = 0: a level of constraints only).
    e : (k,) task error (unit of the task); the level asks for J qdot = -gain e.
    h : (k,) per-row activations in [0, 1] (features entering and leaving); default ones.
    activation : the whole task's activation in [0, 1] (task insertion and removal).
    gain : 1/s, > 0; None uses the stack's gain.
    constraints : hard rows (:mod:`qpvfs.constraints` objects or ``{"kind": ...}`` dicts),
        read with this level's (J, e, h) and the call's context; they hold on this level and
        every level below, whatever the activation (QP formulations only).

    Attributes are read-only; the arrays are read-only float64 copies of the checked ones,
    made when the level is built (changing the caller's arrays afterwards changes nothing).
    """

    __slots__ = ("J", "_norm", "_relative", "activation", "constraints", "e", "gain", "h")

    def __init__(self, J, e, h=None, activation=1.0, gain=None, constraints=()):
        J, e, h, _ = check_task(J, e, h, None)  # one kernel pass on float64 arrays
        if not isinstance(constraints, (list, tuple)):
            raise DomainError(f"constraints must be a list or tuple of constraints; got {constraints!r}")
        init = object.__setattr__
        init(self, "J", frozen_copy(J))  # its own data: the caller's arrays may change after
        init(self, "e", frozen_copy(e))
        init(self, "h", frozen_copy(h))
        init(self, "activation", check_unit("activation", activation))
        init(self, "gain", None if gain is None else check_positive("gain", gain))
        init(self, "constraints", tuple(map(make_constraint, constraints)) if constraints else ())
        init(self, "_relative", None)
        init(self, "_norm", None)

    def _at(self, h: np.ndarray, activation: float) -> Level:
        """This level at the per-row activations ``h`` and whole-task ``activation``, both
        given by a stack method (a fresh (k,) array in [0, 1], which the level takes and
        freezes, and a float in [0, 1]; not checked again), J, e, gain and constraints shared."""
        level = object.__new__(Level)
        h.setflags(write=False)
        for key, value in (("J", self.J), ("e", self.e), ("h", h), ("activation", activation), ("gain", self.gain),
                           ("constraints", self.constraints), ("_relative", None), ("_norm", self._norm)):
            object.__setattr__(level, key, value)
        return level

    def __setattr__(self, key, value):
        raise AttributeError(f"Level is read-only; build a new Level (got {key} = ...)")

    def __reduce__(self):
        return (Level, (self.J, self.e, self.h, self.activation, self.gain, self.constraints))

    def __repr__(self) -> str:
        k, n = self.J.shape
        return (f"Level(k={k}, n={n}, activation={self.activation}, gain={self.gain}, "
                f"constraints={[c.kind for c in self.constraints]})")

    @property
    def weights(self):
        """(k,) activation * h: each row's weight."""
        return self.activation * self.h

    @property
    def norm(self) -> float:
        """||J||_F (unit of J), computed once (a level at other activations shares it)."""
        if self._norm is None:
            object.__setattr__(self, "_norm", float(np.linalg.norm(self.J)))
        return self._norm

    @property
    def relative_weights(self):
        """(k,) h / max(h), zeros at activation 0: the rows' weights up to the positive
        factor activation max(h), which cancels in a pseudo-inverse (Theorem 4.1 of seed
        000), without the underflow of activation * h (1e-200 * 1e-200 = 0). Computed once."""
        if self._relative is None:
            top = self.h.max(initial=0.0)
            relative = np.zeros_like(self.h) if self.activation == 0.0 or top == 0.0 else (
                self.h if top == 1.0 else self.h / top)
            relative.setflags(write=False)
            object.__setattr__(self, "_relative", relative)
        return self._relative
