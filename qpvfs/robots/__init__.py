"""Robots that carry the camera: a free-flying camera and a Pinocchio arm (eye-in-hand).

Both satisfy :class:`Robot` (``base.py``), the interface of the closed loop: ``dof``,
``cMo``, ``q``, ``joint_space``, ``reset()``, ``task_jacobian(L)``, ``camera_twist(qdot)``,
``twist_to_command(twist)``, ``step(qdot, dt)``. ``free_camera.py`` and ``arm.py`` hold the
two kinds, ``builtin.py`` the bundled arms (:data:`ARMS`), ``model.py`` the real arms of
example-robot-data (:data:`MODELS`), ``poses.py`` the pose conversions and their accepted ranges.
"""

from qpvfs.robots.arm import TWIST_DAMPING, Arm
from qpvfs.robots.base import Robot
from qpvfs.robots.builtin import ARMS, seven_dof_arm, six_dof_arm
from qpvfs.robots.free_camera import FreeCamera
from qpvfs.robots.model import MODELS, model_arm, robot_model
from qpvfs.robots.poses import POSE_MAX_ANGLE, POSE_MAX_TRANSLATION, check_se3, pose_to_se3, se3_to_pose

__all__ = [
    "ARMS",
    "MODELS",
    "POSE_MAX_ANGLE",
    "POSE_MAX_TRANSLATION",
    "TWIST_DAMPING",
    "Arm",
    "FreeCamera",
    "Robot",
    "check_se3",
    "model_arm",
    "pose_to_se3",
    "robot_model",
    "se3_to_pose",
    "seven_dof_arm",
    "six_dof_arm",
]
