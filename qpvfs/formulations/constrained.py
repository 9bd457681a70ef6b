"""Inequality laws, beyond the papers: hard constraints instead of projections and buffers.

Each task is the varying-feature-set task (HJ, He) of seed 000 (9); the hard rows are not
weighted by h (a point in the activation buffer is bounded as firmly as any other).

- ``decrease``: the norm task as a decrease inequality (a control-Lyapunov-function QP)
  e^T J qdot <= -gain ||e||^2 on (HJ, He), then min ||qdot - g||^2: g is realised exactly
  whenever it already decreases ||e|| at least at the rate gain; otherwise qdot is its
  projection on the half-space, which is seed 003's (8)+(10) on the boundary.
- ``visibility``: the classical task (2) under hard bounds on the predicted image position
  of every point inside the image: x_min <= x + dt_s (J qdot)_x <= x_max (same for y), J
  being the Jacobian of the features s (e = s - s*). Needs ``context.s``.
- ``joint_limits``: the classical task (2) under the joint bounds
  max(-qdot_max, (q_min - q) / dt_s) <= qdot <= min(qdot_max, (q_max - q) / dt_s).
  Needs ``context.q``.

Constant data (bounds, dt_s, limits) are law parameters; the per-iteration state (s, q)
comes in the :class:`~qpvfs.formulations.law.Context` of each call. The part due to g is
qdot(g) - qdot(None): these laws are not linear in g.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpvfs.errors import DomainError, ShapeError
from qpvfs.formulations.law import Context, FormulatedLaw
from qpvfs.formulations.tasks import Hard, Task
from qpvfs.validation import as_vector, check_positive

__all__ = ["INEQUALITY_LAWS", "Decrease", "JointLimits", "Visibility"]


class _InequalityLaw(FormulatedLaw):
    """A task and hard constraints: main = solve(g=None), secondary = solve(g) - main."""

    name: ClassVar[str]
    defaults: ClassVar[dict] = {"gain": 0.5}

    def __init__(self, formulation, **params):
        vars(self).update(self.check_params(params))
        super().__init__(self.name, formulation, {**self.defaults, **params})

    @classmethod
    def check_params(cls, params: dict) -> dict:
        """The law's parameters checked (before any backend is built): name -> checked value."""
        unknown = sorted(set(params) - set(cls.defaults))
        if unknown:
            raise DomainError(f"law {cls.name!r} has no parameter {unknown[0]!r}; "
                              f"its parameters are {sorted(cls.defaults)}")
        params = {**cls.defaults, **params}
        return {"gain": check_positive("gain", params["gain"]), **cls._check_params(params)}

    @classmethod
    def _check_params(cls, params: dict) -> dict:
        """The parameters beyond gain, checked."""
        return {}

    def _parts(self, J, e, h, g, context):
        task, hard = self._problem(J, e, h, context)
        main = self.formulation.solve(task, None, hard)
        qdot = main if g is None else self.formulation.solve(task, g, hard)
        return main, None if g is None else qdot - main, lambda: _active_projector(task.M, hard, qdot)

    def _problem(self, J, e, h, context: Context | None) -> tuple[Task, Hard]:
        raise NotImplementedError

    def _classical(self, J, e, h) -> Task:
        """The classical task (2) on (HJ, He)."""
        return Task(h[:, None] * J, -self.gain * (h * e))

    def _state(self, context: Context | None, field: str, size: int) -> np.ndarray:
        value = None if context is None else getattr(context, field)
        if value is None:
            raise DomainError(f"law {self.name!r} needs context.{field} (see Context)")
        return as_vector(f"context.{field}", value, size)


class Decrease(_InequalityLaw):
    """e^T J qdot <= -gain ||e||^2 (CLF-QP), then min ||qdot - g||^2."""

    name = "decrease"

    def _problem(self, J, e, h, context):
        J, e = h[:, None] * J, h * e
        row = (J.T @ e)[None, :]
        bound = np.array([-self.gain * float(e @ e)])
        return Task(np.zeros((0, J.shape[1])), np.zeros(0)), (row, np.array([-np.inf]), bound)


class Visibility(_InequalityLaw):
    """Classical task; every visible point stays in ``bounds`` one step ``dt_s`` ahead."""

    name = "visibility"
    defaults = {"gain": 0.5, "bounds": (-0.5, 0.5, -0.5, 0.5), "dt_s": 0.04}

    @classmethod
    def _check_params(cls, params):
        bounds = as_vector("bounds", params["bounds"], 4)
        if bounds[0] >= bounds[1] or bounds[2] >= bounds[3]:
            raise DomainError(f"bounds must be (x_min, x_max, y_min, y_max) with min < max; "
                              f"got {tuple(bounds)}")
        return {"bounds": bounds, "dt_s": check_positive("dt_s", params["dt_s"])}

    def _problem(self, J, e, h, context):
        s = self._state(context, "s", J.shape[0])
        if s.size % 2:
            raise ShapeError(f"context.s must interleave (x, y) pairs; got length {s.size}")
        lo, hi = np.resize(self.bounds[[0, 2]], s.size), np.resize(self.bounds[[1, 3]], s.size)
        inside = np.repeat(((s > lo) & (s < hi)).reshape(-1, 2).all(axis=1), 2)
        hard = (self.dt_s * J[inside], lo[inside] - s[inside], hi[inside] - s[inside])  # J itself, not HJ
        return self._classical(J, e, h), hard


class JointLimits(_InequalityLaw):
    """Classical task within joint position and velocity limits over one step ``dt_s``."""

    name = "joint_limits"
    defaults = {"gain": 0.5, "q_min": None, "q_max": None, "qdot_max": None, "dt_s": 0.04}

    @classmethod
    def _check_params(cls, params):
        limits = {}
        for key in ("q_min", "q_max", "qdot_max"):
            if params[key] is None:
                raise DomainError(f"law {cls.name!r} needs the parameter {key!r} (n values)")
            limits[key] = as_vector(key, params[key])
        q_min, q_max, qdot_max = limits.values()
        if not q_min.shape == q_max.shape == qdot_max.shape:
            raise ShapeError("q_min, q_max and qdot_max must have the same length; got "
                             f"{q_min.size}, {q_max.size}, {qdot_max.size}")
        if np.any(q_min >= q_max) or np.any(qdot_max <= 0.0):
            raise DomainError("joint limits need q_min < q_max and qdot_max > 0")
        return {**limits, "dt_s": check_positive("dt_s", params["dt_s"])}

    def _problem(self, J, e, h, context):
        n = J.shape[1]
        if self.q_min.size != n:
            raise ShapeError(f"joint limits have {self.q_min.size} joints; J has n={n}")
        q = self._state(context, "q", n)
        lower = np.maximum(-self.qdot_max, (self.q_min - q) / self.dt_s)
        upper = np.minimum(self.qdot_max, (self.q_max - q) / self.dt_s)
        return self._classical(J, e, h), (np.eye(n), lower, upper)


def _active_projector(M: np.ndarray, hard: Hard, qdot: np.ndarray, tol: float = 1e-7):
    """I - R^+ R for R = [M; the hard rows active at qdot]: the directions left to g."""
    C, l, u = hard
    Cq = C @ qdot
    scale = tol * (1.0 + np.abs(Cq))
    active = (np.abs(Cq - l) <= scale) | (np.abs(Cq - u) <= scale)
    R = np.vstack([M, C[active]])
    return np.eye(M.shape[1]) - np.linalg.pinv(R) @ R


INEQUALITY_LAWS: dict[str, type[_InequalityLaw]] = {
    cls.name: cls for cls in (Decrease, Visibility, JointLimits)
}
