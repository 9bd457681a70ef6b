"""Poses: (t m, theta-u rad) vectors <-> ``pinocchio.SE3``, within checked ranges."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpvfs.errors import DomainError
from qpvfs.validation import as_vector

__all__ = ["POSE_MAX_ANGLE", "POSE_MAX_TRANSLATION", "check_se3", "pose_to_se3", "se3_to_pose"]


POSE_MAX_TRANSLATION = 1e3
"""Largest accepted norm of a pose's translation, m (a camera 1 km from its target)."""
POSE_MAX_ANGLE = 2 * np.pi
"""Largest accepted rotation angle ||theta-u|| of a pose, rad (one full turn; more is most
likely degrees given as radians)."""
_ROTATION_ATOL = 1e-9  # |R^T R - I| and |det R - 1| of an SE3's rotation


def pose_to_se3(pose, name: str = "pose") -> pin.SE3:
    """(tx, ty, tz, theta-u x, y, z) in metres and radians -> ``pinocchio.SE3``; the
    translation norm is at most :data:`POSE_MAX_TRANSLATION`, the angle ||theta-u|| at most
    :data:`POSE_MAX_ANGLE` (:class:`DomainError` naming ``name`` otherwise)."""
    p = as_vector(name, pose, 6)
    t, angle = np.hypot.reduce(p[:3]), np.hypot.reduce(p[3:])  # no overflow
    if not t <= POSE_MAX_TRANSLATION:
        raise DomainError(f"{name} translation must have norm <= {POSE_MAX_TRANSLATION:g} m; got {t:g}")
    if not angle <= POSE_MAX_ANGLE:
        raise DomainError(f"{name} rotation theta-u must have norm <= 2 pi rad (one turn); got {angle:g}")
    return pin.SE3(pin.exp3(p[3:]), p[:3])


def check_se3(name: str, value) -> pin.SE3:
    """A copy of ``value``, a ``pinocchio.SE3`` with a finite translation of norm at most
    :data:`POSE_MAX_TRANSLATION` and a rotation matrix (orthonormal, det 1)."""
    if not isinstance(value, pin.SE3):
        raise DomainError(f"{name} must be a pinocchio.SE3; got {value!r}")
    R, t = value.rotation, value.translation
    if not np.hypot.reduce(t) <= POSE_MAX_TRANSLATION:  # also false for NaN
        raise DomainError(f"{name} translation must be finite with norm <= {POSE_MAX_TRANSLATION:g} m; got {t}")
    if not (np.abs(R.T @ R - np.eye(3)).max() <= _ROTATION_ATOL and abs(np.linalg.det(R) - 1) <= _ROTATION_ATOL):
        raise DomainError(f"{name} rotation must be a rotation matrix (R^T R = I, det R = 1); got {R.tolist()}")
    return pin.SE3(value)


def se3_to_pose(M: pin.SE3, name: str = "M") -> np.ndarray:
    """``pinocchio.SE3`` -> (tx, ty, tz, theta-u x, y, z) in metres and radians; anything
    else is a :class:`DomainError` naming ``name``."""
    if not isinstance(M, pin.SE3):
        raise DomainError(f"{name} must be a pinocchio.SE3; got {M!r}")
    return np.concatenate([M.translation, pin.log3(M.rotation)])
