"""The control-law registry: ``LAWS`` (name -> law class) and :func:`get_law`.

Every law is called as ``law(J, e, h=None, g=None) -> qdot``:

- ``J`` (k, n) task Jacobian, ``e`` (k,) task error;
- ``h`` (k,) activation of each row of J in [0, 1], default all ones;
- ``g`` (n,) secondary-task motion, default none.

``law.command(...)`` returns a :class:`Command` that also holds the part of qdot due to g
and the projector applied to it. Inputs are checked by :func:`qpvfs.validation.check_task`
(real, finite, in the accepted range, n >= 1); k = 0 rows (no feature) is a task with
nothing to do: every law commands qdot = g (main part 0, projector I), as with every h = 0.
The command is always finite: a non-finite one raises :class:`~qpvfs.errors.QpvfsError`.

Seed 000 laws (Mansard et al. 2009) with a secondary task add ``(I - A^inv A) g``, the
null-space projector of the matrix A the law inverts (H^ J for (17) and (20), HJ for (18),
(19) and (21)), and ``(I - J^(+)H J) g`` for (43): at binary H each is the classical
projector of the active task, and for (43) it is continuous in h.
Seed 003 laws (Marey & Chaumette 2010) use the activation as in (18): the task is
(HJ, He), which is the paper's task when h is all ones.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import numpy as np

from qpvfs.activation import _adaptive_gain, _switching_weight
from qpvfs.errors import DomainError, QpvfsError, UnknownNameError
from qpvfs.operators import (
    DEFAULT_MAX_BUFFER,
    _blend_projectors,
    _continuous_inverse,
    _damped_pinv,
    _identity,
    _norm,
    _norm_direction,
    _norm_projector,
    _pinv,
    _rank_factors,
)
from qpvfs.validation import check_count, check_damping, check_positive, check_task, check_thresholds

__all__ = [
    "LAWS",
    "ApproxError",
    "ApproxJacobian",
    "Classical",
    "Command",
    "Continuous",
    "DampedLeastSquares",
    "FullApprox",
    "LargeProjection",
    "LargeProjectionAdaptive",
    "Law",
    "NoApprox",
    "Norm",
    "NormSwitched",
    "get_law",
    "guarded_command",
]


class Command:
    """One control output, read-only: ``qdot = main + secondary``.

    Attributes
    ----------
    qdot : (n,) command (joint or camera velocity).
    secondary : (n,) part of qdot due to g: ``projector @ g`` (zeros when g is None).
    projector : (n, n) matrix applied to g. A law may give it as a function of no
        argument, called on first access (the QP formulations: commanding the robot does
        not need it).
    """

    __slots__ = ("_projector", "_qdot", "_secondary")

    def __init__(self, qdot: np.ndarray, secondary: np.ndarray,
                 projector: np.ndarray | Callable[[], np.ndarray]):
        self._qdot, self._secondary, self._projector = qdot, secondary, projector

    def __repr__(self) -> str:
        return f"Command(qdot={self._qdot!r}, secondary={self._secondary!r})"

    @property
    def qdot(self) -> np.ndarray:
        """(n,) command."""
        return self._qdot

    @property
    def secondary(self) -> np.ndarray:
        """(n,) part of qdot due to g."""
        return self._secondary

    @property
    def projector(self) -> np.ndarray:
        """(n, n) matrix applied to g."""
        if callable(self._projector):
            self._projector = self._projector()
        return self._projector

    @property
    def main(self) -> np.ndarray:
        """(n,) part of qdot due to the main task."""
        return self.qdot - self.secondary


def guarded_command(law: str, main: np.ndarray, secondary: np.ndarray | None, projector) -> Command:
    """``Command(main + secondary, secondary, projector)``; ``secondary`` None means no g
    (zeros). A non-finite qdot raises :class:`QpvfsError` naming ``law``: never a NaN or
    inf velocity."""
    if secondary is None:
        qdot, secondary = main, np.zeros(main.shape[0])
    else:
        qdot = main + secondary
    if not np.isfinite(qdot).all():
        raise QpvfsError(f"law {law!r} produced a non-finite command {qdot}")
    return Command(qdot, secondary, projector)


class Law:
    """Base class: validates the call, adds the secondary task, guards the output.

    Subclasses set ``name``, ``equation``, ``defaults`` (parameter -> default value) and
    implement :meth:`_solve`, which returns the main-task velocity and the projector of g.
    """

    name: ClassVar[str]
    equation: ClassVar[str]
    defaults: ClassVar[dict[str, object]] = {"gain": 0.5}

    def __init__(self, **params):
        unknown = sorted(set(params) - set(self.defaults))
        if unknown:
            raise DomainError(
                f"law {self.name!r} has no parameter {unknown[0]!r}; "
                f"its parameters are {sorted(self.defaults)}"
            )
        self.params = {**self.defaults, **params}
        self._check_params()

    def _check_params(self) -> None:
        self.gain = check_positive("gain", self.params["gain"])

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"

    def command(self, J, e, h=None, g=None, *, context=None) -> Command:
        """The command for task Jacobian J (k, n), error e (k,), activation h, motion g (n,).

        ``context`` (a :class:`qpvfs.formulations.Context`: image points, joint positions)
        is read by the inequality laws only; closed-form laws ignore it.
        """
        return self.command_unchecked(*check_task(J, e, h, g))

    def command_unchecked(self, J: np.ndarray, e: np.ndarray, h: np.ndarray, g) -> Command:
        """:meth:`command` on inputs already known valid (the closed loop's hot path).

        J (k, n), e (k,), h (k,) in [0, 1] and g (n,) or None must be finite float arrays;
        the output is still guarded: a non-finite command raises :class:`QpvfsError`.
        """
        main, P = self._solve(J, e, h)
        return guarded_command(self.name, main, None if g is None else P @ g, P)

    def __call__(self, J, e, h=None, g=None, *, context=None) -> np.ndarray:
        return self.command(J, e, h, g).qdot

    def _solve(self, J: np.ndarray, e: np.ndarray, h: np.ndarray):
        raise NotImplementedError


class _InverseLaw(Law):
    """Seed 000 laws qdot = -gain M e + (I - N) g.

    :meth:`_operators` returns the law's inverse M (n, k) and the row-space operator
    N = A^inv A (n, n) of the matrix A it inverts (H^ J or HJ; J^(+)H J for (43)).
    """

    def _solve(self, J, e, h):
        M, N = self._operators(J, h)
        return -self.gain * (M @ e), _identity(J.shape[1]) - N

    def _operators(self, J: np.ndarray, h: np.ndarray):
        raise NotImplementedError


def _binary(h: np.ndarray) -> np.ndarray:
    """H^ of seed 000 Sec. IV-A: 1 where h != 0, 0 elsewhere."""
    return (h != 0.0).astype(float)


def _pinv_operators(A: np.ndarray, outside: np.ndarray):
    """M = A^+ diag(outside) and N = A^+ A."""
    A_inv = _pinv(A, None)
    return A_inv * outside, A_inv @ A


class FullApprox(_InverseLaw):
    """Full approximation, seed 000 eq. (17): qdot = -gain (H^ J)^+ H^ e."""

    name, equation = "full_approx", "000 (17)"

    def _operators(self, J, h):
        hb = _binary(h)
        return _pinv_operators(hb[:, None] * J, hb)


class NoApprox(_InverseLaw):
    """No approximation, seed 000 eq. (18): qdot = -gain (HJ)^+ H e."""

    name, equation = "no_approx", "000 (18)"

    def _operators(self, J, h):
        return _pinv_operators(h[:, None] * J, h)


class DampedLeastSquares(_InverseLaw):
    """Damped least squares, seed 000 eq. (19): qdot = -gain (HJ)^dagger H e, eqs. (31)-(32).

    ``eta`` (in [MIN_SCALE, MAX_MAGNITUDE] of qpvfs.validation, unit of the singular values
    of HJ) is the damping; the paper's Table I uses eta = 1e-6.
    """

    name, equation = "dls", "000 (19)"
    defaults = {"gain": 0.5, "eta": 1e-6}

    def _check_params(self):
        super()._check_params()
        self.eta = check_damping("eta", self.params["eta"])

    def _operators(self, J, h):
        A = h[:, None] * J
        A_inv = _damped_pinv(A, self.eta)
        return A_inv * h, A_inv @ A


class ApproxJacobian(_InverseLaw):
    """Approximated Jacobian, seed 000 eq. (20): qdot = -gain (H^ J)^+ H e."""

    name, equation = "approx_jacobian", "000 (20)"

    def _operators(self, J, h):
        return _pinv_operators(_binary(h)[:, None] * J, h)


class ApproxError(_InverseLaw):
    """Approximated error, seed 000 eq. (21): qdot = -gain (HJ)^+ H^ e (ill conditioned)."""

    name, equation = "approx_error", "000 (21)"

    def _operators(self, J, h):
        return _pinv_operators(h[:, None] * J, _binary(h))


class Continuous(_InverseLaw):
    """Continuous law, seed 000 eq. (43): qdot = -gain J^(+)H e, J^(+)H of eq. (40).

    g is projected by I - J^(+)H J, a convex blend of the active tasks' null-space
    projectors. ``max_buffer`` caps the rows with 0 < h < 1 (cost 2^b pseudo-inverses).
    """

    name, equation = "continuous", "000 (43)"
    defaults = {"gain": 0.5, "max_buffer": DEFAULT_MAX_BUFFER}

    def _check_params(self):
        super()._check_params()
        self.max_buffer = check_count("max_buffer", self.params["max_buffer"])

    def _operators(self, J, h):
        M = _continuous_inverse(J, h, self.max_buffer, None)
        return M, M @ J


def _active_task(J: np.ndarray, e: np.ndarray, h: np.ndarray):
    """(HJ, He): the varying-feature-set task of seed 000 eq. (9)."""
    return h[:, None] * J, h * e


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


class Classical(Law):
    """Classical law, seed 003 eqs. (1)-(2): qdot = -gain J^+ e + (I - J^+ J) g.

    ``gain_schedule`` = "constant" uses gain (lambda); "norm" uses gain * ||e||
    (lambda_0 ||e||, the slow law of seed 003 Fig. 2(d)).
    """

    name, equation = "classical", "003 (2)"
    defaults = {"gain": 0.5, "gain_schedule": "constant"}

    def _check_params(self):
        super()._check_params()
        if not (isinstance(self.params["gain_schedule"], str)
                and self.params["gain_schedule"] in ("constant", "norm")):
            raise DomainError(
                f"gain_schedule must be 'constant' or 'norm'; got {self.params['gain_schedule']!r}"
            )

    def _solve(self, J, e, h):
        J, e = _active_task(J, e, h)
        gain = self.gain * (np.linalg.norm(e) if self.params["gain_schedule"] == "norm" else 1.0)
        return _classical(J, e, gain)


class Norm(Law):
    """Norm task, seed 003 eq. (8) with (10): qdot = qdot_||e|| + P_||e|| g (unstable at e = 0)."""

    name, equation = "norm", "003 (8), (10)"

    def _solve(self, J, e, h):
        J, e = _active_task(J, e, h)
        return _norm_velocity(J, e, self.gain), _norm_projector(J, e)


class _SwitchedLaw(Law):
    """Seed 003 laws that switch on ||e|| between thresholds e0 < e1, eqs. (24)-(25).

    :meth:`_solve` gives the switching weight lambda-bar, the classical velocity and
    P_lambda to :meth:`_main`, which returns the main-task velocity.
    """

    defaults = {"gain": 0.5, "e0": 0.1, "e1": 0.3}

    def _check_params(self):
        super()._check_params()
        self.e0, self.e1 = check_thresholds(self.params["e0"], self.params["e1"])

    def _solve(self, J, e, h):
        J, e = _active_task(J, e, h)
        norm_e = _norm(e)
        lam = _switching_weight(norm_e, self.e0, self.e1)
        qdot_e, P_e = _classical(J, e, self.gain)
        return self._main(J, e, norm_e, lam, qdot_e), _blend_projectors(J, e, P_e, lam)

    def _main(self, J, e, norm_e: float, lam: float, qdot_e: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class NormSwitched(_SwitchedLaw):
    """Switched norm task, seed 003 eq. (27) with (24).

    qdot = lambda-bar qdot_||e|| + (1 - lambda-bar) qdot_e + P_lambda g.
    """

    name, equation = "norm_switched", "003 (27), (24)"

    def _main(self, J, e, norm_e, lam, qdot_e):
        if lam == 0.0:
            return qdot_e
        return lam * _norm_velocity(J, e, self.gain) + (1.0 - lam) * qdot_e


class LargeProjection(_SwitchedLaw):
    """Large projection, seed 003 eq. (29): qdot = -gain J^+ e + P_lambda g."""

    name, equation = "large_projection", "003 (29)"

    def _main(self, J, e, norm_e, lam, qdot_e):
        return qdot_e


class LargeProjectionAdaptive(_SwitchedLaw):
    """Large projection with adaptive gain, seed 003 eq. (31).

    qdot = -gain beta(||e||) J^+ e + P_lambda g, beta = 1 - lambda-bar + ||e|| lambda-bar
    (eq. (30)); ``gain`` is lambda_0.
    """

    name, equation = "large_projection_adaptive", "003 (31)"

    def _main(self, J, e, norm_e, lam, qdot_e):
        return _adaptive_gain(norm_e, lam) * qdot_e


LAWS: dict[str, type[Law]] = {
    cls.name: cls
    for cls in (
        FullApprox,
        NoApprox,
        DampedLeastSquares,
        ApproxJacobian,
        ApproxError,
        Continuous,
        Classical,
        Norm,
        NormSwitched,
        LargeProjection,
        LargeProjectionAdaptive,
    )
}


def get_law(name: str, formulation: str = "closed_form", backend=None, **params):
    """The law registered as ``name``, built with ``params`` (gain, eta, e0, e1, ...).

    ``formulation`` = "closed_form" (default) gives the papers' operators; any other
    formulation ("wls", "hqp", ...) and its ``backend`` are resolved by
    :mod:`qpvfs.formulations`.
    """
    if not (isinstance(formulation, str) and formulation == "closed_form"):
        from qpvfs.formulations import make_law

        return make_law(name, formulation, backend, **params)
    if not (isinstance(name, str) and name in LAWS):
        raise UnknownNameError(f"unknown law {name!r}; available laws: {', '.join(LAWS)}")
    if backend is not None:
        raise DomainError(f"the closed_form formulation takes no backend; got backend={backend!r}")
    return LAWS[name](**params)
