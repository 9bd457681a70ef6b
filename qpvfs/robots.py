"""Robots that carry the camera: a free-flying camera and a Pinocchio arm (eye-in-hand).

Both expose the same small interface to the closed loop of :mod:`qpvfs.simulate`:

- ``dof``: number of command components n;
- ``cMo``: the object pose in the camera frame (``pinocchio.SE3``);
- ``task_jacobian(L)``: J = L cVe eJe, the Jacobian of the image features w.r.t. the
  command (seed 000 eq. (47), seed 003 Sec. VI);
- ``camera_twist(qdot)``: the camera twist (v m/s, omega rad/s) in the camera frame;
- ``twist_to_command(twist)``: a command realising a camera twist (for a twist-valued g);
- ``step(qdot, dt)``: integrate the command over dt seconds.
"""

from __future__ import annotations

from os import PathLike

import numpy as np
import pinocchio as pin

from qpvfs.c_output import captured_fd
from qpvfs.errors import DomainError, UnknownNameError
from qpvfs.operators import damped_pinv
from qpvfs.validation import as_vector, check_positive

__all__ = [
    "ARMS",
    "POSE_MAX_ANGLE",
    "POSE_MAX_TRANSLATION",
    "TWIST_DAMPING",
    "Arm",
    "check_se3",
    "FreeCamera",
    "pose_to_se3",
    "se3_to_pose",
    "seven_dof_arm",
    "six_dof_arm",
]


TWIST_DAMPING = 0.05
"""Damping eta (unit of the singular values of cJc) of :meth:`Arm.twist_to_command`."""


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


def se3_to_pose(M: pin.SE3) -> np.ndarray:
    """``pinocchio.SE3`` -> (tx, ty, tz, theta-u x, y, z) in metres and radians."""
    return np.concatenate([M.translation, pin.log3(M.rotation)])


class FreeCamera:
    """A free-flying camera: six DOF, the command is the camera twist in the camera frame.

    The camera pose in the object frame oMc is integrated exactly over dt with the SE(3)
    exponential, oMc <- oMc exp(v dt); equivalently cMo <- exp(-v dt) cMo.

    Parameters
    ----------
    cMo : pinocchio.SE3
        Initial object pose in the camera frame.
    """

    dof = 6

    def __init__(self, cMo: pin.SE3):
        self._initial = check_se3("cMo", cMo)
        self.reset()

    def reset(self) -> None:
        """Back to the initial pose."""
        self.cMo = pin.SE3(self._initial)

    def task_jacobian(self, L: np.ndarray) -> np.ndarray:
        """J = L: the command is the camera twist."""
        return L

    def camera_twist(self, qdot: np.ndarray) -> np.ndarray:
        """The command itself."""
        return qdot

    def twist_to_command(self, twist: np.ndarray) -> np.ndarray:
        """The twist itself."""
        return twist

    def step(self, qdot: np.ndarray, dt: float) -> np.ndarray:
        """Apply the twist ``qdot`` (m/s, rad/s) for ``dt`` seconds; returns it (no limits)."""
        self.cMo = pin.exp6(-dt * qdot) * self.cMo
        return qdot


class Arm:
    """A Pinocchio arm with a camera frame fixed on its end effector (eye-in-hand).

    The command is the joint velocity (rad/s). The target is placed in the world so that
    at ``q0`` the object pose in the camera frame equals ``cMo``. Joint velocities are
    scaled down uniformly to respect the velocity limits (the direction is kept), joint
    positions are clamped to their limits after ``pinocchio.integrate``.

    Parameters
    ----------
    model : pinocchio.Model
        Kinematic model; its velocity and position limits are used.
    camera_frame : str
        Name of the camera frame (z = optical axis, x to the right, y down).
    q0 : array (nq,), optional
        Initial configuration (rad), within the position limits; default the model's
        neutral configuration.
    cMo : pinocchio.SE3
        Object pose in the camera frame at ``q0``.
    """

    def __init__(self, model: pin.Model, camera_frame: str, q0, cMo: pin.SE3):
        if not isinstance(model, pin.Model):
            raise DomainError(f"model must be a pinocchio.Model; got {model!r}")
        cMo = check_se3("cMo", cMo)
        q0 = pin.neutral(model) if q0 is None else q0
        _check_frame_name(camera_frame)
        if not model.existFrame(camera_frame):
            raise UnknownNameError(f"camera_frame {camera_frame!r} is not a frame of model {model.name!r}")
        self.model, self.data = model, model.createData()
        self.frame = model.getFrameId(camera_frame)
        self._q0 = as_vector("q0", q0, model.nq)
        lo, hi = model.lowerPositionLimit, model.upperPositionLimit
        if np.any((self._q0 < lo) | (self._q0 > hi)):
            i = int(np.argmax((self._q0 < lo) | (self._q0 > hi)))
            raise DomainError(f"q0[{i}] must lie in [{lo[i]}, {hi[i]}]; got {self._q0[i]}")
        # 1/vmax per joint (0: no limit) and the position limits, read once
        self._inv_vmax = np.divide(1.0, model.velocityLimit, out=np.zeros(model.nv), where=model.velocityLimit > 0)
        self._lower, self._upper = model.lowerPositionLimit, model.upperPositionLimit
        self.reset()
        self.wMo = self.data.oMf[self.frame] * cMo

    @property
    def dof(self) -> int:
        """Number of joint velocities nv."""
        return self.model.nv

    def reset(self) -> None:
        """Back to ``q0``."""
        self.set_configuration(self._q0)

    def set_configuration(self, q) -> None:
        """Move to joint positions ``q`` (rad) and update the camera pose and Jacobian."""
        self.q = np.array(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, self.q)
        pin.updateFramePlacement(self.model, self.data, self.frame)
        self.cJc = pin.getFrameJacobian(self.model, self.data, self.frame, pin.LOCAL)

    @property
    def cMo(self) -> pin.SE3:
        """Object pose in the camera frame at the current configuration."""
        return self.data.oMf[self.frame].actInv(self.wMo)

    def task_jacobian(self, L: np.ndarray) -> np.ndarray:
        """J = L cVe eJe = L cJc, with cJc the camera frame Jacobian in the LOCAL frame."""
        return L @ self.cJc

    def camera_twist(self, qdot: np.ndarray) -> np.ndarray:
        """Camera twist cJc qdot in the camera frame."""
        return self.cJc @ qdot

    def twist_to_command(self, twist: np.ndarray) -> np.ndarray:
        """Joint velocity realising a camera twist at best: damped least squares
        cJc^T (cJc cJc^T + eta^2 I)^-1 twist, eta = :data:`TWIST_DAMPING`, bounded near
        singular configurations."""
        return damped_pinv(self.cJc, TWIST_DAMPING) @ twist

    def step(self, qdot: np.ndarray, dt: float) -> np.ndarray:
        """Integrate the joint velocity over ``dt`` s, within velocity and position limits;
        returns the joint velocity actually applied (rad/s): qdot scaled and clamped."""
        ratio = float(np.max(np.abs(qdot) * self._inv_vmax))  # largest |qdot_i| / vmax_i
        q_before = self.q
        q = pin.integrate(self.model, q_before, (dt / max(1.0, ratio)) * qdot)
        self.set_configuration(np.minimum(np.maximum(q, self._lower, out=q), self._upper, out=q))
        return pin.difference(self.model, q_before, self.q) / dt

    @classmethod
    def from_urdf(cls, path, camera_frame: str, q0, cMo: pin.SE3, camera_placement=None) -> Arm:
        """An arm from a URDF file; ``camera_placement`` (t m, theta-u rad), if given, adds a
        frame named ``"camera"`` at that pose relative to the frame ``camera_frame``."""
        model = _urdf_model(path)
        if camera_placement is not None:
            if not model.existFrame(_check_frame_name(camera_frame)):
                raise UnknownNameError(f"camera_frame {camera_frame!r} is not a frame of {path}")
            parent = model.frames[model.getFrameId(camera_frame)]
            placement = parent.placement * pose_to_se3(camera_placement, "camera_placement")
            model.addFrame(pin.Frame("camera", parent.parentJoint, placement, pin.FrameType.OP_FRAME))
            camera_frame = "camera"
        return cls(model, camera_frame, q0, cMo)


def _check_frame_name(name) -> str:
    if not isinstance(name, str):
        raise DomainError(f"camera_frame must be a frame name (a string); got {name!r}")
    return name


def _urdf_model(path) -> pin.Model:
    """The model of the URDF file ``path``; urdfdom's diagnostics (it prints them on file
    descriptor 2) are kept off the terminal and their gist put in the error."""
    if not isinstance(path, (str, PathLike)):
        raise DomainError(f"urdf must be the path of a URDF file; got {path!r}")
    try:
        with captured_fd(2) as said:
            return pin.buildModelFromUrdf(str(path))
    except (ValueError, RuntimeError) as err:  # pinocchio: "does not contain a valid URDF model"
        lines = [line.strip().removeprefix("Error:").strip() for line in said.text.splitlines()]
        gist = "; ".join(line for line in lines if line and not line.startswith("at line"))
        raise DomainError(f"urdf {str(path)!r}: not a valid URDF file "
                          f"({f'urdfdom: {gist}' if gist else err})") from None


_AXES = {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}


def _serial_arm(name: str, joints, camera_offset: float, velocity: float) -> pin.Model:
    """A serial chain of revolute joints ``(axis, offset along the parent z in m, limit rad)``
    with a ``"camera"`` frame ``camera_offset`` m along the last joint's z axis."""
    model = pin.Model()
    model.name = name
    parent = 0
    for i, (axis, offset, limit) in enumerate(joints, start=1):
        placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, offset]))
        parent = model.addJoint(
            parent, _AXES[axis](), placement, f"joint{i}",
            np.array([100.0]), np.array([velocity]), np.array([-limit]), np.array([limit]),
        )
    camera = pin.SE3(np.eye(3), np.array([0.0, 0.0, check_positive("camera_offset", camera_offset)]))
    model.addFrame(pin.Frame("camera", parent, camera, pin.FrameType.OP_FRAME))
    return model


def six_dof_arm() -> tuple[pin.Model, np.ndarray]:
    """An anthropomorphic 6-DOF arm (upper arm 0.5 m, forearm 0.5 m, spherical wrist),
    joint ranges up to +-2.9 rad, velocity limits 2 rad/s.

    Returns the model, whose camera frame is ``"camera"``, and a home configuration with
    the camera 0.7 m high looking down at the table in front of the robot, away from the
    elbow and wrist singularities along the bundled experiments.
    """
    joints = [
        ("z", 0.3, 2.9), ("y", 0.0, 2.0), ("y", 0.5, 2.8),
        ("z", 0.25, 2.9), ("y", 0.25, 2.0), ("z", 0.1, 2.9),
    ]
    return _serial_arm("arm6", joints, 0.05, 2.0), np.array([0.0, -0.3, 1.8, 0.5, 1.8, 0.0])


def seven_dof_arm() -> tuple[pin.Model, np.ndarray]:
    """A redundant 7-DOF arm of the S-R-S kind (z y z y z y z, links 0.4 m), joint
    ranges up to +-3 rad, velocity limits 2 rad/s.

    Returns the model, whose camera frame is ``"camera"``, and a home configuration with
    the camera 0.7 m high looking down at the table, away from singularities (bent
    elbow, rolled upper arm and forearm).
    """
    joints = [
        ("z", 0.34, 2.9), ("y", 0.0, 2.0), ("z", 0.0, 2.9), ("y", 0.4, 2.6),
        ("z", 0.0, 2.9), ("y", 0.4, 2.0), ("z", 0.126, 3.0),
    ]
    return _serial_arm("arm7", joints, 0.05, 2.0), np.array([0.0, -0.3, 0.3, 1.6, 0.5, 1.3, 0.0])


ARMS = {"arm6": six_dof_arm, "arm7": seven_dof_arm}
"""Built-in arms by name: each builder returns (model, home configuration)."""
