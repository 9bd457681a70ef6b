"""Real arms from ``example-robot-data``, the Pinocchio ecosystem's robot models, by name.

:data:`MODELS` holds what each bundled name loads: the URDF and SRDF files of the
``example-robot-data`` package, the joints locked in a reduced model
(``pinocchio.buildReducedModel``), where the home configuration comes from, and the default
eye-in-hand camera: a frame ``"camera"`` at ``camera_placement`` relative to the flange
frame ``camera_frame`` (z = optical axis). :func:`model_arm` builds the
:class:`~qpvfs.robots.arm.Arm`; joint position and velocity limits are the URDF's.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np
import pinocchio as pin

from qpvfs.c_output import captured_fd
from qpvfs.errors import BackendError, UnknownNameError
from qpvfs.robots.arm import Arm, add_camera_frame

__all__ = ["MODELS", "RobotModel", "model_arm", "robot_model"]

_PACKAGE = "example-robot-data"
_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"  # where its wheel installs the models


@dataclass(frozen=True)
class RobotModel:
    """A bundled model: files (relative to example-robot-data's ``robots/``), locked joints,
    home and default camera.

    The home is the SRDF's group state ``reference`` if set, else ``home`` (rad, one value
    per joint of the reduced model); locked joints are held at the SRDF's state (0 where it
    gives none). ``camera_placement`` is (t m, theta-u rad) relative to ``camera_frame``.
    """

    urdf: str
    srdf: str
    reference: str | None
    home: tuple[float, ...] | None
    locked: tuple[str, ...]
    camera_frame: str
    camera_placement: tuple[float, ...]


MODELS = {
    "panda": RobotModel(
        urdf="panda_description/urdf/panda.urdf", srdf="panda_description/srdf/panda.srdf",
        reference="default", home=None, locked=("panda_finger_joint1", "panda_finger_joint2"),
        camera_frame="panda_link8", camera_placement=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    # the SRDF has no group state: the usual UR start, tool pointing down, elbow bent
    "ur5": RobotModel(
        urdf="ur_description/urdf/ur5_robot.urdf", srdf="ur_description/srdf/ur5.srdf",
        reference=None, home=(0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0), locked=(),
        camera_frame="tool0", camera_placement=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
}
"""Bundled real arms by name: Franka Panda (7 joints, its two finger joints locked) and
UR5 (6 joints); the camera defaults to their flange frame (``panda_link8``, ``tool0``)."""


def _robots_dir() -> Path:
    """example-robot-data's ``robots/`` folder; a clear error if the package is missing."""
    try:
        folder = Path(metadata.distribution(_PACKAGE).locate_file(_ROBOTS))
    except metadata.PackageNotFoundError:
        raise BackendError(f"robot kind 'model' needs the {_PACKAGE!r} package (pip install {_PACKAGE}); "
                           f"it is not installed") from None
    if not folder.is_dir():
        raise BackendError(f"{_PACKAGE} is installed but has no models folder {str(folder)!r}")
    return folder


@lru_cache(maxsize=None)
def _loaded(name: str) -> tuple[pin.Model, np.ndarray]:
    """The reduced model and home of ``name``, parsed once (callers copy the model)."""
    spec = MODELS[name]
    folder = _robots_dir()
    with captured_fd(2):  # urdfdom's notes on the file
        full = pin.buildModelFromUrdf(str(folder / spec.urdf))
    full.name = name
    pin.loadReferenceConfigurations(full, str(folder / spec.srdf), False)
    reference = full.referenceConfigurations[spec.reference] if spec.reference else pin.neutral(full)
    locked = [full.getJointId(joint) for joint in spec.locked]
    model = pin.buildReducedModel(full, locked, reference) if locked else full
    model.name = name
    home = np.array(spec.home) if spec.home is not None else np.delete(
        reference, [full.idx_qs[j] for j in locked])
    return model, home


def robot_model(name) -> tuple[pin.Model, np.ndarray]:
    """A copy of the model ``name`` of :data:`MODELS` (locked joints removed) and its home
    configuration (rad)."""
    if not (isinstance(name, str) and name in MODELS):
        raise UnknownNameError(f"unknown robot model {name!r}; available: {', '.join(MODELS)}")
    model, home = _loaded(name)
    return pin.Model(model), home.copy()


def model_arm(name, q0, cMo: pin.SE3, camera_frame: str | None = None, camera_placement=None) -> Arm:
    """The arm ``name`` with a frame ``"camera"`` at ``camera_placement`` (t m, theta-u rad)
    relative to ``camera_frame`` (defaults: the model's, :data:`MODELS`), at ``q0`` (default
    the home), the target placed so that cMo(q0) = ``cMo``."""
    model, home = robot_model(name)
    spec = MODELS[name]
    add_camera_frame(model, spec.camera_frame if camera_frame is None else camera_frame,
                     spec.camera_placement if camera_placement is None else camera_placement, f"model {name!r}")
    return Arm(model, "camera", home if q0 is None else q0, cMo)
