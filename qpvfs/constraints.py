"""Hard constraints that compose with any law on any QP formulation.

A constraint gives, at each call, rows l <= C qdot <= u (:meth:`Constraint.rows`) from the
task (J, e, h) and the per-iteration :class:`~qpvfs.command.Context`; ``needs`` names the
Context fields it reads. Constant data (bounds, dt_s, limits) are its parameters, checked
when it is built. A formulation stacks the rows of all the constraints of a law and solves
each of the law's tasks within them (:mod:`qpvfs.formulations`).

- :class:`ErrorDecrease` (``"error_decrease"``): e^T J qdot <= -gain ||e||^2 on (HJ, He), a
  control-Lyapunov-function decrease: ||e|| decreases at least at the rate gain.
- :class:`Visibility` (``"visibility"``): every point inside the image stays within
  ``bounds`` one step ``dt_s`` ahead, x_min <= x + dt_s (J qdot)_x <= x_max (same for y), J
  being the Jacobian of the features s (e = s - s*); the rows are not weighted by h (a point
  in the activation buffer is bounded as firmly as any other). Reads ``context.s``.
- :class:`JointLimits` (``"joint_limits"``): max(-qdot_max, (q_min - q) / dt_s) <= qdot <=
  min(qdot_max, (q_max - q) / dt_s). Reads ``context.q``.

:func:`register_constraint` adds a kind (also from outside the package); :func:`make_constraint`
builds one from a :class:`Constraint` or a dict ``{"kind": ..., **params}`` (scenario files).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import ClassVar

import numpy as np

from qpvfs.command import Context
from qpvfs.errors import DomainError, ShapeError, UnknownNameError
from qpvfs.task import Hard
from qpvfs.validation import as_vector, check_positive, frozen_copy

__all__ = [
    "CONSTRAINTS",
    "Constraint",
    "ErrorDecrease",
    "JointLimits",
    "Visibility",
    "make_constraint",
    "register_constraint",
    "stack",
]


class Constraint:
    """Base class: parameters copied and checked once, at construction (its arrays read-only
    copies); :meth:`rows` at each call.

    Subclasses set ``kind``, ``defaults`` (parameter -> default; None: required), ``needs``
    (the :class:`Context` fields read), and implement :meth:`_check_params` (the checked
    values, set as attributes) and :meth:`rows`.
    """

    kind: ClassVar[str]
    defaults: ClassVar[dict[str, object]] = {}
    needs: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **params):
        unknown = sorted(set(params) - set(self.defaults))
        if unknown:
            raise DomainError(f"constraint {self.kind!r} has no parameter {unknown[0]!r}; "
                              f"its parameters are {sorted(self.defaults)}")
        self.params = copy.deepcopy({**self.defaults, **params})  # its own: the caller's may change
        checked = self._check_params(self.params)
        vars(self).update({k: frozen_copy(v) if isinstance(v, np.ndarray) else v for k, v in checked.items()})

    def _check_params(self, params: dict) -> dict:
        """The parameters, checked: name -> value."""
        return {}

    def rows(self, J: np.ndarray, e: np.ndarray, h: np.ndarray, context: Context | None) -> Hard:
        """(C, l, u) with C (m, n): the rows l <= C qdot <= u at this call."""
        raise NotImplementedError

    def state(self, context: Context | None, field: str, size: int) -> np.ndarray:
        """``context.<field>`` checked to be a real (size,) vector."""
        value = None if context is None else getattr(context, field)
        if value is None:
            raise DomainError(f"constraint {self.kind!r} needs context.{field} (see qpvfs.command.Context)")
        return as_vector(f"context.{field}", value, size)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"


#: kind -> constraint class
CONSTRAINTS: dict[str, type[Constraint]] = {}


def register_constraint(cls: type[Constraint]) -> type[Constraint]:
    """Class decorator: make ``cls`` known by its ``kind`` (in scenario files and get_law)."""
    if not (isinstance(cls, type) and issubclass(cls, Constraint) and isinstance(getattr(cls, "kind", None), str)):
        raise DomainError(f"register_constraint takes a Constraint subclass with a str kind; got {cls!r}")
    CONSTRAINTS[cls.kind] = cls
    return cls


def make_constraint(spec) -> Constraint:
    """``spec`` itself if a :class:`Constraint`, else the constraint of the dict
    ``{"kind": ..., **params}``."""
    if isinstance(spec, Constraint):
        return spec
    if not (isinstance(spec, Mapping) and "kind" in spec):
        raise DomainError(f"a constraint is a qpvfs.constraints.Constraint or a dict with a 'kind'; got {spec!r}")
    kind = spec["kind"]
    if not (isinstance(kind, str) and kind in CONSTRAINTS):
        raise UnknownNameError(f"unknown constraint kind {kind!r}; available: {', '.join(CONSTRAINTS)}")
    return CONSTRAINTS[kind](**{k: v for k, v in spec.items() if k != "kind"})


def stack(constraints, J, e, h, context) -> Hard:
    """The rows of every constraint at this call, stacked; None without a constraint."""
    if not constraints:
        return None
    if len(constraints) == 1:
        return constraints[0].rows(J, e, h, context)
    parts = [c.rows(J, e, h, context) for c in constraints]
    return tuple(np.concatenate(side) for side in zip(*parts))


@register_constraint
class ErrorDecrease(Constraint):
    """e^T J qdot <= -gain ||e||^2 on (HJ, He): ||e|| decreases at least at the rate gain."""

    kind = "error_decrease"
    defaults = {"gain": 0.5}

    def _check_params(self, params):
        return {"gain": check_positive("gain", params["gain"])}

    def rows(self, J, e, h, context):
        J, e = h[:, None] * J, h * e
        return (J.T @ e)[None, :], np.array([-np.inf]), np.array([-self.gain * float(e @ e)])


@register_constraint
class Visibility(Constraint):
    """Every point inside ``bounds`` (x_min, x_max, y_min, y_max) stays there one step
    ``dt_s`` (s) ahead."""

    kind = "visibility"
    defaults = {"bounds": (-0.5, 0.5, -0.5, 0.5), "dt_s": 0.04}
    needs = ("s",)

    def _check_params(self, params):
        bounds = as_vector("bounds", params["bounds"], 4)
        if bounds[0] >= bounds[1] or bounds[2] >= bounds[3]:
            raise DomainError(f"bounds must be (x_min, x_max, y_min, y_max) with min < max; "
                              f"got {tuple(bounds)}")
        return {"bounds": bounds, "dt_s": check_positive("dt_s", params["dt_s"])}

    def rows(self, J, e, h, context):
        s = self.state(context, "s", J.shape[0])
        if s.size % 2:
            raise ShapeError(f"context.s must interleave (x, y) pairs; got length {s.size}")
        lo, hi = np.resize(self.bounds[[0, 2]], s.size), np.resize(self.bounds[[1, 3]], s.size)
        inside = np.repeat(((s > lo) & (s < hi)).reshape(-1, 2).all(axis=1), 2)
        return self.dt_s * J[inside], lo[inside] - s[inside], hi[inside] - s[inside]  # J itself, not HJ


@register_constraint
class JointLimits(Constraint):
    """Joint positions within [q_min, q_max] (rad) one step ``dt_s`` (s) ahead and speeds
    within qdot_max (rad/s)."""

    kind = "joint_limits"
    defaults = {"q_min": None, "q_max": None, "qdot_max": None, "dt_s": 0.04}
    needs = ("q",)

    def _check_params(self, params):
        limits = {}
        for key in ("q_min", "q_max", "qdot_max"):
            if params[key] is None:
                raise DomainError(f"constraint {self.kind!r} needs the parameter {key!r} (n values)")
            limits[key] = as_vector(key, params[key])
        q_min, q_max, qdot_max = limits.values()
        if not q_min.shape == q_max.shape == qdot_max.shape:
            raise ShapeError("q_min, q_max and qdot_max must have the same length; got "
                             f"{q_min.size}, {q_max.size}, {qdot_max.size}")
        if np.any(q_min >= q_max) or np.any(qdot_max <= 0.0):
            raise DomainError("joint limits need q_min < q_max and qdot_max > 0")
        return {**limits, "dt_s": check_positive("dt_s", params["dt_s"])}

    def rows(self, J, e, h, context):
        n = J.shape[1]
        if self.q_min.size != n:
            raise ShapeError(f"joint limits have {self.q_min.size} joints; J has n={n}")
        q = self.state(context, "q", n)
        lower = np.maximum(-self.qdot_max, (self.q_min - q) / self.dt_s)
        upper = np.minimum(self.qdot_max, (self.q_max - q) / self.dt_s)
        return np.eye(n), lower, upper
