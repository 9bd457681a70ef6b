"""Built-in arms: serial chains of revolute joints with a ``"camera"`` frame."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpvfs.validation import check_positive

__all__ = ["ARMS", "seven_dof_arm", "six_dof_arm"]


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
