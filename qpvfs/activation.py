"""Scalar weights that switch features and projectors on and off smoothly.

- :func:`transient` and :func:`border_activation`: the image-border activation buffer,
  seed 000 eq. (48).
- :func:`switching_weight`: the normalised sigmoid lambda-bar, seed 003 eqs. (25)-(26).
- :func:`adaptive_gain`: beta, seed 003 eq. (30).
"""

from __future__ import annotations

import numpy as np

from qpvfs.errors import DomainError, ShapeError
from qpvfs.validation import (
    as_float_array,
    as_vector,
    check_nonnegative,
    check_positive,
    check_thresholds,
)

__all__ = ["adaptive_gain", "border_activation", "switching_weight", "transient"]


def _transient(x: np.ndarray, eps) -> np.ndarray:
    """f_eps of eq. (48) on an array, no input checks (see :func:`transient`).

    Evaluated as the logistic 1 / (1 + exp(-2a)), a = eps/x - 1/(1 - x/eps), which equals
    1/2 (1 + tanh a) and keeps full relative precision where f is tiny: 1/2 (1 + tanh a)
    rounds to multiples of 2^-54 (5.5e-17) there, so h flickered between 0 and 5.5e-17
    near the outer edge of the buffer. Depths below 1e-100 eps are given f = 1, the
    formula's exact float64 value there, which keeps eps / x finite. scipy.special is
    imported here, on first use (0.1-0.3 s off ``import qpvfs``).
    """
    from scipy.special import expit

    inside = (x > 1e-100 * eps) & (x < eps)
    xi = np.where(inside, x, 0.5 * eps)  # a safe value where the formula is not used
    f = expit(2.0 * (eps / xi - 1.0 / (1.0 - xi / eps)))
    return np.where(inside, f, x < eps)


def transient(x, eps: float):
    """Transient function f_eps of seed 000, eq. (48).

    f_eps(x) = 1/2 (1 + tanh(eps/x - 1/(1 - x/eps))) on (0, eps): it falls from 1 at
    x = 0 to 0 at x = eps, with every derivative vanishing at both ends (C-infinity).
    Outside the interval it is extended by its limits: 1 for x <= 0, 0 for x >= eps.

    Parameters
    ----------
    x : float or array
        Depth into the buffer (same unit as ``eps``); not NaN (+-inf follow the extension).
    eps : float
        Buffer width, > 0.
    """
    eps = check_positive("eps", eps)
    x = as_float_array("x", x)
    if np.isnan(x).any():
        where = "" if x.ndim == 0 else f" at index {tuple(int(i) for i in np.argwhere(np.isnan(x))[0])}"
        raise DomainError(f"x must not be NaN; found nan{where}")
    out = _transient(x, eps)
    return float(out) if out.ndim == 0 else out


def _border_activation(s: np.ndarray, bounds: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """h of eq. (48), no input checks (see :func:`border_activation`); eps = (eps_x, eps_y)."""
    points = s.reshape(-1, 2)
    depth = np.maximum(points - (bounds[1::2] - eps), (bounds[0::2] + eps) - points)
    return np.repeat(_transient(depth, eps).min(axis=1), 2)


def border_activation(s, bounds, eps) -> np.ndarray:
    """Activation h of every feature row from the image bounds, seed 000 eq. (48).

    Parameters
    ----------
    s : array (2p,)
        Interleaved normalised image coordinates (x_1, y_1, ..., x_p, y_p).
    bounds : (x_min, x_max, y_min, y_max)
        Image range in normalised coordinates.
    eps : float or (eps_x, eps_y)
        Buffer widths in normalised coordinates, > 0 and at most half the image size.

    Returns
    -------
    h : array (2p,)
        h_2i = h_2i+1 = min(h_x(x_i), h_y(y_i)), in [0, 1]: 1 inside, f_eps of the depth
        into the buffer, 0 on or beyond the border.
    """
    s = as_vector("s", s)
    if s.size % 2:
        raise ShapeError(f"s must interleave (x, y) pairs, so have even length; got {s.size}")
    bounds = as_vector("bounds", bounds, 4)
    if not (bounds[0] < bounds[1] and bounds[2] < bounds[3]):
        raise DomainError(f"bounds must satisfy x_min < x_max and y_min < y_max; got {tuple(bounds.tolist())}")
    eps = as_float_array("eps", eps)
    eps = as_vector("eps", np.full(2, eps.item()) if eps.size == 1 else eps, 2)
    for name, width, half in zip(("eps_x", "eps_y"), eps, (bounds[1::2] - bounds[0::2]) / 2):
        check_positive(name, width)
        if width > half:
            raise DomainError(f"{name} must be at most half the image size ({half}); got {width}")
    return _border_activation(s, bounds, eps)


def _sigmoid(norm_e: float, e0: float, e1: float) -> float:
    """lambda(||e||) of eq. (26)."""
    return 1.0 / (1.0 + np.exp(-12.0 * (norm_e - e0) / (e1 - e0) + 6.0))


def switching_weight(norm_e: float, e0: float, e1: float) -> float:
    """Switching weight lambda-bar(||e||) of seed 003, eqs. (25)-(26).

    0 below e0, 1 above e1, and in between the sigmoid (26) rescaled by
    (lambda - lambda_0) / (lambda_1 - lambda_0) so that it is exactly 0 at e0 and exactly
    1 at e1: continuous everywhere, unlike the unnormalised sigmoid (which jumps by
    1/(1 + e^6), about 0.25 %, at each threshold).
    """
    return _switching_weight(check_nonnegative("norm_e", norm_e), *check_thresholds(e0, e1))


def _switching_weight(norm_e: float, e0: float, e1: float) -> float:
    """lambda-bar of eq. (25), no input checks (see :func:`switching_weight`)."""
    if norm_e <= e0:
        return 0.0
    if norm_e >= e1:
        return 1.0
    lam0, lam1 = _sigmoid(e0, e0, e1), _sigmoid(e1, e0, e1)
    return float((_sigmoid(norm_e, e0, e1) - lam0) / (lam1 - lam0))


def adaptive_gain(norm_e: float, e0: float, e1: float) -> float:
    """Adaptive gain beta(||e||) = 1 - lambda-bar + ||e|| lambda-bar, seed 003 eq. (30).

    beta = ||e|| while the large projector is in use (||e|| >= e1) and 1 once the
    classical one has taken over (||e|| <= e0).
    """
    norm_e = check_nonnegative("norm_e", norm_e)
    return _adaptive_gain(norm_e, switching_weight(norm_e, e0, e1))


def _adaptive_gain(norm_e: float, lam: float) -> float:
    """beta of eq. (30) from ||e|| and a computed switching weight lambda-bar."""
    return 1.0 - lam + norm_e * lam
