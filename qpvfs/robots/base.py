"""The interface every robot carrying the camera gives the closed loop."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

__all__ = ["Robot"]


@runtime_checkable
class Robot(Protocol):
    """A robot carrying the camera, as :mod:`qpvfs.simulate` and :mod:`qpvfs.scenario` use it.

    The command qdot has ``dof`` components. A ``joint_space`` robot (an arm) takes joint
    velocities (rad/s), has joint positions ``q`` and a ``model`` (its ``pinocchio.Model``:
    the secondary motions ``joint`` and ``posture`` read its size and limits); the loop
    logs its ``q`` and its camera twist ``v``. Otherwise (the free camera) the command is
    the camera twist itself (``v`` = qdot) and ``q`` is None. Every robot's ``step``
    returns the command it applied (logged as ``qdot_applied``).
    """

    dof: int
    """Number of command components n."""
    joint_space: bool
    """True when the command is a joint velocity and ``q`` the joint positions."""

    @property
    def cMo(self) -> pin.SE3:
        """The object pose in the camera frame."""

    @property
    def q(self) -> np.ndarray | None:
        """Joint positions (nq,), rad; None for a robot without joints (the free camera)."""

    def reset(self) -> None:
        """Back to the initial state."""

    def task_jacobian(self, L: np.ndarray) -> np.ndarray:
        """J = L cVe eJe (k, n): the features' Jacobian w.r.t. the command (seed 000 eq. (47),
        seed 003 Sec. VI), from the interaction matrix L (k, 6)."""

    def camera_twist(self, qdot: np.ndarray) -> np.ndarray:
        """The camera twist (v m/s, omega rad/s) in the camera frame produced by ``qdot``."""

    def twist_to_command(self, twist: np.ndarray) -> np.ndarray:
        """A command realising the camera ``twist`` (at best): a twist-valued g."""

    def step(self, qdot: np.ndarray, dt: float) -> np.ndarray:
        """Apply ``qdot`` for ``dt`` s; returns the command actually applied (within limits)."""
