"""A Pinocchio arm carrying the camera on its end effector (eye-in-hand)."""

from __future__ import annotations

from os import PathLike

import numpy as np
import pinocchio as pin

from qpvfs.c_output import captured_fd
from qpvfs.errors import DomainError, UnknownNameError
from qpvfs.operators import _damped_pinv
from qpvfs.robots.poses import check_se3, pose_to_se3
from qpvfs.validation import as_vector

__all__ = ["TWIST_DAMPING", "Arm"]


TWIST_DAMPING = 0.05
"""Damping eta (unit of the singular values of cJc) of :meth:`Arm.twist_to_command`."""


_EUCLIDEAN_JOINTS = frozenset(
    f"JointModel{kind}" for kind in ("RX", "RY", "RZ", "RevoluteUnaligned", "PX", "PY", "PZ", "PrismaticUnaligned"))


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

    joint_space = True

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
        self.update_kinematics()

    def update_kinematics(self) -> None:
        """The camera pose ``data.oMf[frame]`` and Jacobian ``cJc`` at ``q`` (changed in place
        by the compiled loop): Pinocchio's kinematics and joint Jacobians, then the frame's
        (getFrameJacobian also places the frame)."""
        pin.computeJointJacobians(self.model, self.data, self.q)
        self.cJc = pin.getFrameJacobian(self.model, self.data, self.frame, pin.LOCAL)

    @property
    def limits(self) -> np.ndarray:
        """(3, nv) as :meth:`step` applies them: 1/vmax per joint (0: no velocity limit), the
        lower and the upper position limits (rad)."""
        return np.array([self._inv_vmax, self._lower, self._upper])

    @property
    def euclidean_joints(self) -> bool:
        """True when every joint integrates as q + dq, qdot = (q1 - q0) / dt (revolute and
        prismatic joints of one axis, nq = nv): the compiled loop integrates q itself."""
        return all(joint.shortname() in _EUCLIDEAN_JOINTS for joint in self.model.joints[1:])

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
        singular configurations. By the numpy reference's damped inverse (gesdd) whichever
        kernels run: this g is the law's input, and the norm law (8) amplifies any
        difference of rounding in it."""
        return _damped_pinv(self.cJc, TWIST_DAMPING) @ twist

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
            add_camera_frame(model, camera_frame, camera_placement, str(path))
            camera_frame = "camera"
        return cls(model, camera_frame, q0, cMo)


def add_camera_frame(model: pin.Model, camera_frame, camera_placement, owner: str) -> None:
    """Add to ``model`` a frame ``"camera"`` at ``camera_placement`` (t m, theta-u rad)
    relative to its frame ``camera_frame``; ``owner`` names the model in the errors."""
    if not model.existFrame(_check_frame_name(camera_frame)):
        raise UnknownNameError(f"camera_frame {camera_frame!r} is not a frame of {owner}")
    parent = model.frames[model.getFrameId(camera_frame)]
    placement = parent.placement * pose_to_se3(camera_placement, "camera_placement")
    model.addFrame(pin.Frame("camera", parent.parentJoint, placement, pin.FrameType.OP_FRAME))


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
