"""Seed 003 laws (Marey & Chaumette 2010): eqs. (2), (8), (27), (29), (31).

They use the activation as in seed 000 (18): the task is (HJ, He), which is the paper's
task when h is all ones. The switched laws blend, with the weight lambda-bar of eqs.
(24)-(25) (0 below ||e|| = e0, 1 above e1), the classical task (2) and the 1-row norm task
(8): the projector of g is P_lambda = (1 - lambda-bar) P_e + lambda-bar P_||e||.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpvfs.activation import _adaptive_gain, _switching_weight
from qpvfs.errors import DomainError
from qpvfs.kernels import laws as kernels
from qpvfs.laws.base import Law, active_task
from qpvfs.laws.registry import register_law
from qpvfs.operators import _blend_projectors, _identity, _norm, _norm_direction, _norm_projector, _rank_factors
from qpvfs.task import Task, Term, norm_task, row_task
from qpvfs.validation import check_thresholds

__all__ = ["Classical", "LargeProjection", "LargeProjectionAdaptive", "Norm", "NormSwitched"]


def _classical(J: np.ndarray, e: np.ndarray, gain: float):
    """qdot_e = -gain J^+ e (seed 003 eq. (2)) and P_e = I - J^+ J = I - V_r V_r^T, from
    one SVD J = U_r S_r V_r^T cut to the rank r."""
    u, s, vt = _rank_factors(J, None)
    main = ((e @ u) / s) @ vt
    main *= -gain
    return main, _identity(J.shape[1]) - vt.T @ vt


def _norm_velocity(J: np.ndarray, e: np.ndarray, gain: float) -> np.ndarray:
    """qdot_||e|| = -gain ||e||^2 J^T e / (e^T J J^T e), seed 003 eq. (10); 0 where J^T e = 0."""
    direction = _norm_direction(J, e)
    if direction is None:
        return np.zeros(J.shape[1])
    w, w2, e2, b = direction  # J^T e = 2^b w, ||e||^2 = 2^(2 b) e2
    return np.ldexp((-gain * e2 / w2) * w, b)


@register_law
class Classical(Law):
    """Classical law, seed 003 eqs. (1)-(2): qdot = -gain J^+ e + (I - J^+ J) g.

    ``gain_schedule`` = "constant" uses gain (lambda); "norm" uses gain * ||e||
    (lambda_0 ||e||, the slow law of seed 003 Fig. 2(d)).
    """

    name, equation = "classical", "003 (2)"
    defaults = {"gain": 0.5, "gain_schedule": "constant"}
    kernel = staticmethod(kernels.classical)

    def _check_params(self):
        super()._check_params()
        if not (isinstance(self.params["gain_schedule"], str)
                and self.params["gain_schedule"] in ("constant", "norm")):
            raise DomainError(
                f"gain_schedule must be 'constant' or 'norm'; got {self.params['gain_schedule']!r}"
            )

    def _kernel_params(self):
        return self.gain, self.params["gain_schedule"] == "norm"

    def _gain(self, e: np.ndarray) -> float:
        """The gain on the active error He."""
        if self.params["gain_schedule"] == "norm":
            return self.gain * float(np.linalg.norm(e))
        return self.gain

    def task(self, J, e, h):  # (HJ, -gain He) of eq. (9): row_task's arrays are active_task's
        norm = self.params["gain_schedule"] == "norm"
        return row_task(J, e, h, h, self._gain(h * e) if norm else self.gain)

    def closed_form(self, J, e, h):
        J, e = active_task(J, e, h)
        return _classical(J, e, self._gain(e))


@register_law
class Norm(Law):
    """Norm task, seed 003 eq. (8) with (10): qdot = qdot_||e|| + P_||e|| g (unstable at e = 0)."""

    name, equation = "norm", "003 (8), (10)"
    kernel = staticmethod(kernels.norm)

    def task(self, J, e, h):
        return norm_task(*active_task(J, e, h), self.gain)

    def closed_form(self, J, e, h):
        J, e = active_task(J, e, h)
        return _norm_velocity(J, e, self.gain), _norm_projector(J, e)


class _SwitchedLaw(Law):
    """Seed 003 laws that switch on ||e|| between thresholds e0 < e1, eqs. (24)-(25).

    The terms are the classical task (weights: ``beta`` in main, 1 - lambda-bar in g) and,
    where lambda-bar > 0, the norm task (lambda-bar in main if ``blend_main``, else 0;
    lambda-bar in g). :meth:`_beta` is the classical task's gain factor.
    """

    defaults = {"gain": 0.5, "e0": 0.1, "e1": 0.3}
    #: whether the main part blends the two tasks (27) or is the classical one alone (29), (31)
    blend_main: ClassVar[bool] = False
    kernel = staticmethod(kernels.switched)
    #: the main part for the kernel: kernels.NORM_SWITCHED, LARGE_PROJECTION or ADAPTIVE
    kind: ClassVar[int]

    def _check_params(self):
        super()._check_params()
        self.e0, self.e1 = check_thresholds(self.params["e0"], self.params["e1"])

    def _kernel_params(self):
        return self.gain, self.e0, self.e1, self.kind

    def _beta(self, norm_e: float, lam: float) -> float:
        """The factor of the classical task's gain (1; beta of (30) for (31))."""
        return 1.0

    def terms(self, J, e, h):
        J, e = active_task(J, e, h)
        norm_e = _norm(e)
        lam = _switching_weight(norm_e, self.e0, self.e1)
        classical = Task(J, -(self.gain * self._beta(norm_e, lam)) * e)
        terms = [Term(classical, 1.0 - lam if self.blend_main else 1.0, 1.0 - lam)]
        if lam > 0.0:
            terms.append(Term(norm_task(J, e, self.gain), lam if self.blend_main else 0.0, lam))
        return terms

    def closed_form(self, J, e, h):
        J, e = active_task(J, e, h)
        norm_e = _norm(e)
        lam = _switching_weight(norm_e, self.e0, self.e1)
        qdot_e, P_e = _classical(J, e, self.gain)
        return self._main(J, e, norm_e, lam, qdot_e), _blend_projectors(J, e, P_e, lam)

    def _main(self, J, e, norm_e: float, lam: float, qdot_e: np.ndarray) -> np.ndarray:
        return self._beta(norm_e, lam) * qdot_e


@register_law
class NormSwitched(_SwitchedLaw):
    """Switched norm task, seed 003 eq. (27) with (24).

    qdot = lambda-bar qdot_||e|| + (1 - lambda-bar) qdot_e + P_lambda g.
    """

    name, equation = "norm_switched", "003 (27), (24)"
    blend_main = True
    kind = kernels.NORM_SWITCHED

    def _main(self, J, e, norm_e, lam, qdot_e):
        if lam == 0.0:
            return qdot_e
        return lam * _norm_velocity(J, e, self.gain) + (1.0 - lam) * qdot_e


@register_law
class LargeProjection(_SwitchedLaw):
    """Large projection, seed 003 eq. (29): qdot = -gain J^+ e + P_lambda g."""

    name, equation = "large_projection", "003 (29)"
    kind = kernels.LARGE_PROJECTION

    def _main(self, J, e, norm_e, lam, qdot_e):
        return qdot_e


@register_law
class LargeProjectionAdaptive(_SwitchedLaw):
    """Large projection with adaptive gain, seed 003 eq. (31).

    qdot = -gain beta(||e||) J^+ e + P_lambda g, beta = 1 - lambda-bar + ||e|| lambda-bar
    (eq. (30)); ``gain`` is lambda_0.
    """

    name, equation = "large_projection_adaptive", "003 (31)"
    kind = kernels.ADAPTIVE

    def _beta(self, norm_e, lam):
        return _adaptive_gain(norm_e, lam)
