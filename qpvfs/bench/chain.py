"""A serial chain of any number of revolute joints, for the bench's cost against n.

:mod:`qpvfs.robots` builds the bundled 6- and 7-DOF arms only; the chain is a Pinocchio
model built here and carried by the public :class:`qpvfs.robots.Arm`, in a scenario whose
robot factory returns it (everything else, the camera, target, poses and posture task,
comes from a bundled arm scenario).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin

from qpvfs.robots import Arm
from qpvfs.scenario import Scenario
from qpvfs.validation import check_count

__all__ = ["ChainScenario", "chain_scenario", "serial_chain"]

_AXES = (pin.JointModelRZ, pin.JointModelRY, pin.JointModelRX)
#: Total length of the chain's links, m (each link 1/n of it), and the camera's offset.
LENGTH, CAMERA_OFFSET = 1.2, 0.05


def serial_chain(n: int) -> tuple[pin.Model, np.ndarray]:
    """A chain of ``n`` revolute joints about z, y, x, z, y, ... (links LENGTH / n m along
    the parent z, ranges +-3 rad, velocity limits 2 rad/s) with a ``"camera"`` frame at its
    end; returns the model and a generic configuration q0 (seeded, uniform in +-1.2 rad:
    a straight or regularly bent chain has singular directions)."""
    n = check_count("n", n, 1)
    model = pin.Model()
    model.name = f"chain{n}"
    parent = 0
    for i in range(n):
        placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, LENGTH / n if i else 0.0]))
        parent = model.addJoint(parent, _AXES[i % 3](), placement, f"joint{i + 1}", np.array([100.0]),
                                np.array([2.0]), np.array([-3.0]), np.array([3.0]))
    model.addFrame(pin.Frame("camera", parent, pin.SE3(np.eye(3), np.array([0.0, 0.0, CAMERA_OFFSET])),
                             pin.FrameType.OP_FRAME))
    return model, np.random.default_rng(0).uniform(-1.2, 1.2, n)


@dataclass(frozen=True)
class ChainScenario(Scenario):
    """``base`` with its robot replaced by :func:`serial_chain` (``dof`` joints) at q0."""

    dof: int = 30

    def build_robot(self) -> Arm:
        model, q0 = serial_chain(self.dof)
        return Arm(model, "camera", q0, self.initial)


def chain_scenario(base: Scenario, n: int) -> ChainScenario:
    """The scenario ``base`` (an arm's: its secondary task may read joints) on an
    ``n``-joint chain."""
    return ChainScenario(**{f.name: getattr(base, f.name) for f in fields(Scenario)}, dof=check_count("n", n, 1))
