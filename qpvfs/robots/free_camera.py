"""A free-flying camera: the command is the camera twist."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpvfs.robots.poses import check_se3

__all__ = ["FreeCamera"]


class FreeCamera:
    """A free-flying camera: six DOF, the command is the camera twist in the camera frame.

    The camera pose in the object frame oMc is integrated exactly over dt with the SE(3)
    exponential, oMc <- oMc exp(v dt); equivalently cMo <- exp(-v dt) cMo. The state is
    ``pose``, cMo as a (4, 4) homogeneous matrix updated in place (the compiled loop moves
    it); ``cMo`` reads and sets it as a ``pinocchio.SE3``.

    Parameters
    ----------
    cMo : pinocchio.SE3
        Initial object pose in the camera frame.
    """

    dof = 6
    joint_space = False
    q = None  # no joints

    def __init__(self, cMo: pin.SE3):
        self._initial = check_se3("cMo", cMo)
        self.pose = np.empty((4, 4))
        self.reset()

    def reset(self) -> None:
        """Back to the initial pose."""
        self.cMo = self._initial

    @property
    def cMo(self) -> pin.SE3:
        """The object pose in the camera frame (a copy of ``pose``)."""
        return pin.SE3(self.pose)

    @cMo.setter
    def cMo(self, value: pin.SE3) -> None:
        self.pose[:] = value.homogeneous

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
