"""Seed 000 laws (Mansard et al. 2009): eqs. (17)-(21) and the continuous law (43).

Each is qdot = -gain A^inv V e + (I - A^inv A) g, one least-squares task
min ||A qdot + gain V e||^2 with A = H^ J or HJ and V = H^ or H (H^ the binary activation,
1 where h != 0); with g, the null-space projector of the matrix inverted (H^ J for (17) and
(20), HJ for (18), (19) and (21)), and ``(I - J^(+)H J) g`` for (43): at binary H each is
the classical projector of the active task, and for (43) it is continuous in h.
"""

from __future__ import annotations

import numpy as np

from qpvfs.errors import BufferTooLargeError
from qpvfs.kernels import laws as kernels
from qpvfs.laws.base import Law, binary
from qpvfs.laws.registry import register_law
from qpvfs.operators import DEFAULT_MAX_BUFFER, _continuous_operators, _damped_pinv, _identity, _pinv
from qpvfs.task import Term, row_task
from qpvfs.validation import check_count, check_damping

__all__ = ["ApproxError", "ApproxJacobian", "Continuous", "DampedLeastSquares", "FullApprox", "NoApprox"]


class _InverseLaw(Law):
    """qdot = -gain A^inv V e + (I - A^inv A) g, A = diag(jac) J and V = diag(err).

    :meth:`_rows` gives (jac, err), the row weights of J and of e; :meth:`_operators` the
    fast path's inverse M = A^inv V (n, k) and row-space operator N = A^inv A (n, n).
    ``binary_rows`` says which of (jac, err) are H^ rather than h, for the kernel.
    """

    kernel = staticmethod(kernels.inverse)
    binary_rows: tuple[bool, bool]

    def _kernel_params(self):
        return (self.gain, *self.binary_rows, 0.0)

    def _rows(self, h: np.ndarray):
        raise NotImplementedError

    def task(self, J, e, h):
        jac, err = self._rows(h)
        return row_task(J, e, jac, err, self.gain)

    def closed_form(self, J, e, h):
        M, N = self._operators(J, h)
        return -self.gain * (M @ e), _identity(J.shape[1]) - N

    def _operators(self, J, h):
        jac, err = self._rows(h)
        A = jac[:, None] * J
        A_inv = _pinv(A, None)
        return A_inv * err, A_inv @ A


@register_law
class FullApprox(_InverseLaw):
    """Full approximation, seed 000 eq. (17): qdot = -gain (H^ J)^+ H^ e."""

    name, equation = "full_approx", "000 (17)"
    binary_rows = (True, True)

    def _rows(self, h):
        hb = binary(h)
        return hb, hb


@register_law
class NoApprox(_InverseLaw):
    """No approximation, seed 000 eq. (18): qdot = -gain (HJ)^+ H e."""

    name, equation = "no_approx", "000 (18)"
    binary_rows = (False, False)

    def _rows(self, h):
        return h, h


@register_law
class DampedLeastSquares(_InverseLaw):
    """Damped least squares, seed 000 eq. (19): qdot = -gain (HJ)^dagger H e, eqs. (31)-(32).

    ``eta`` (in [MIN_SCALE, MAX_MAGNITUDE] of qpvfs.validation, unit of the singular values
    of HJ) is the damping; the paper's Table I uses eta = 1e-6.
    """

    name, equation = "dls", "000 (19)"
    binary_rows = (False, False)
    defaults = {"gain": 0.5, "eta": 1e-6}
    damping_param = "eta"

    def _check_params(self):
        super()._check_params()
        self.eta = check_damping("eta", self.params["eta"])

    def _rows(self, h):
        return h, h

    def _kernel_params(self):
        return (self.gain, False, False, self.eta)

    def task(self, J, e, h):
        return row_task(J, e, h, h, self.gain, self.eta**2)

    def _operators(self, J, h):
        A = h[:, None] * J
        A_inv = _damped_pinv(A, self.eta)
        return A_inv * h, A_inv @ A


@register_law
class ApproxJacobian(_InverseLaw):
    """Approximated Jacobian, seed 000 eq. (20): qdot = -gain (H^ J)^+ H e."""

    name, equation = "approx_jacobian", "000 (20)"
    binary_rows = (True, False)

    def _rows(self, h):
        return binary(h), h


@register_law
class ApproxError(_InverseLaw):
    """Approximated error, seed 000 eq. (21): qdot = -gain (HJ)^+ H^ e (ill conditioned)."""

    name, equation = "approx_error", "000 (21)"
    binary_rows = (False, True)

    def _rows(self, h):
        return h, binary(h)


@register_law
class Continuous(_InverseLaw):
    """Continuous law, seed 000 eq. (43): qdot = -gain J^(+)H e, J^(+)H of eq. (40).

    Its terms are the 2^b tasks (H_S J, H_S e) over the subsets S of the b buffer rows
    (0 < h < 1), H_S the binary activation of the rows with h = 1 plus S, weighted by
    prod_{i in S} h_i prod_{i not in S} (1 - h_i) (multilinear in h). g is projected by
    I - J^(+)H J, the convex blend of the active tasks' null-space projectors (evaluated as
    that blend). ``max_buffer`` caps b (cost 2^b pseudo-inverses).
    """

    name, equation = "continuous", "000 (43)"
    defaults = {"gain": 0.5, "max_buffer": DEFAULT_MAX_BUFFER}
    kernel = staticmethod(kernels.continuous)

    def _check_params(self):
        super()._check_params()
        self.max_buffer = check_count("max_buffer", self.params["max_buffer"])

    task = None  # 2^b terms

    def _kernel_params(self):
        return self.gain, self.max_buffer

    def terms(self, J, e, h):
        buffer = np.flatnonzero((h > 0.0) & (h < 1.0))
        if buffer.size > self.max_buffer:
            raise BufferTooLargeError(
                f"continuous: {buffer.size} rows have 0 < h < 1, more than "
                f"max_buffer={self.max_buffer}; the cost grows as 2^b QPs"
            )
        terms = []
        for mask in range(2**buffer.size):
            inside = (mask >> np.arange(buffer.size)) & 1
            weight = float(np.prod(np.where(inside, h[buffer], 1.0 - h[buffer])))
            rows = (h >= 1.0).astype(float)
            rows[buffer] = inside
            terms.append(Term(row_task(J, e, rows, rows, self.gain), weight, weight))
        return terms

    def closed_form(self, J, e, h):
        M, P = _continuous_operators(J, h, self.max_buffer, None)
        return -self.gain * (M @ e), P
