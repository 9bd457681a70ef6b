"""What a scenario file describes, once parsed: the robot, the secondary motion, the runs
and the scenario itself, with the factories of the objects a closed loop uses."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pinocchio as pin

from qpvfs.camera import Camera, PointFeatures
from qpvfs.errors import DomainError, ScenarioError, UnknownNameError
from qpvfs.laws import get_law
from qpvfs.output import LABEL_RULE, is_label
from qpvfs.robots import ARMS, Arm, FreeCamera, Robot, model_arm
from qpvfs.scenario.levels import LevelSpec

__all__ = ["RobotSpec", "RunSpec", "Scenario", "SecondarySpec", "StackRunSpec"]


@dataclass(frozen=True)
class RobotSpec:
    """``[robot]``: kind, arm initial configuration (rad), URDF path or model name, camera
    frame (None: the model's default, ``kind = "model"``) and placement."""

    kind: str = "free_camera"
    q0: tuple[float, ...] | None = None
    urdf: Path | None = None
    camera_frame: str | None = "camera"
    camera_placement: tuple[float, ...] | None = None
    name: str | None = None


@dataclass(frozen=True)
class SecondarySpec:
    """``[secondary]``: the motion g given to the laws.

    ``twist``: a constant camera twist ``g`` (m/s, rad/s after unit conversion), mapped to
    joints by cJc^+ on an arm; ``joint``: a constant joint velocity ``g`` (rad/s, arms);
    ``posture``: g = -gain (q - q_ref) (rad/s, arms; ``pinocchio.difference`` for q - q_ref).
    """

    kind: str
    g: tuple[float, ...] | None = None
    gain: float = 1.0
    q_ref: tuple[float, ...] | None = None


@dataclass(frozen=True)
class RunSpec:
    """One ``[[runs]]`` entry: output ``label`` (a file name, see
    :data:`qpvfs.output.LABEL_PATTERN`), registry ``law`` name and its ``params``, solved
    by ``formulation`` ("closed_form", "wls", "hqp") on ``backend`` under ``constraints``
    (dicts ``{"kind": ..., **parameters}``, see :mod:`qpvfs.constraints`; QP formulations)."""

    label: str
    law: str
    params: dict
    formulation: str = "closed_form"
    backend: str | None = None
    constraints: tuple[dict, ...] = ()

    def __post_init__(self):
        if not is_label(self.label):
            raise DomainError(f"label must be {LABEL_RULE}; got {self.label!r}")

    def build_law(self):
        """A fresh law object (with its own solver objects for a QP formulation)."""
        extra = {"constraints": self.constraints} if self.constraints else {}
        return get_law(self.law, formulation=self.formulation, backend=self.backend, **extra, **self.params)


@dataclass(frozen=True)
class StackRunSpec(RunSpec):
    """One ``[[runs]]`` entry of a scenario with ``[[levels]]``: ``law`` holds the stack
    ``method`` (:func:`qpvfs.hierarchy.get_stack`: "classical", "continuous",
    "intermediate", "weighted"), ``params`` the method's and formulation's (gain, eta,
    ...), ``levels`` the names of the levels it stacks, in the scenario's order (None:
    all), ``constraints`` hard rows on its top level, so on every level (QP formulations)."""

    levels: tuple[str, ...] | None = None

    def build_law(self):
        """A fresh :class:`~qpvfs.hierarchy.Stack` (with its own solver objects)."""
        from qpvfs.hierarchy import get_stack

        return get_stack(self.law, self.formulation, self.backend, **self.params)


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario; poses are object poses in the camera frame (cMo). With ``levels``
    (a stack of tasks, ``[[levels]]``) its runs are :class:`StackRunSpec`."""

    name: str
    description: str
    path: Path | None
    robot: RobotSpec
    camera: Camera
    points: np.ndarray
    initial: pin.SE3
    desired: pin.SE3
    interaction: str
    dt: float
    iterations: int
    tolerance: float
    stop_at_tolerance: bool
    secondary: SecondarySpec | None
    runs: tuple[RunSpec, ...]
    levels: tuple[LevelSpec, ...] = ()

    def stack_levels(self, run: RunSpec) -> tuple[LevelSpec, ...]:
        """The levels ``run`` stacks, in priority order (every level for None); a level whose
        ``rule`` schedule reads a level the run does not stack is a :class:`ScenarioError`."""
        chosen = getattr(run, "levels", None)
        specs = self.levels if chosen is None else tuple(spec for spec in self.levels if spec.name in chosen)
        names = [spec.name for spec in specs]
        for spec in specs:
            if spec.schedule.kind == "rule" and spec.schedule.level not in names:
                raise ScenarioError(f"run {run.label!r} stacks level {spec.name!r}, whose rule reads level "
                                    f"{spec.schedule.level!r}, which the run does not stack (its levels: {names})")
        return specs

    def build_robot(self) -> Robot:
        """A fresh robot at the initial pose (the target placed for an arm)."""
        spec = self.robot
        if spec.kind == "free_camera":
            return FreeCamera(self.initial)
        if spec.kind == "urdf":
            return Arm.from_urdf(spec.urdf, spec.camera_frame, spec.q0, self.initial, spec.camera_placement)
        if spec.kind == "model":
            return model_arm(spec.name, spec.q0, self.initial, spec.camera_frame, spec.camera_placement)
        model, home = ARMS[spec.kind]()
        return Arm(model, "camera", home if spec.q0 is None else spec.q0, self.initial)

    def features(self) -> PointFeatures:
        """The target's image features, with s* and L* at the desired pose."""
        return PointFeatures(self.camera, self.points, self.desired, self.interaction)

    def secondary_motion(self, robot: Robot) -> Callable[[], np.ndarray] | None:
        """g as a function of ``robot``'s state, or None without a secondary task."""
        spec = self.secondary
        if spec is None:
            return None
        if spec.kind == "twist":
            twist = np.array(spec.g)
            return lambda: robot.twist_to_command(twist)
        if not robot.joint_space:
            raise ScenarioError(f"secondary.kind {spec.kind!r} needs a joint-space robot (an arm); "
                                f"the robot is a {type(robot).__name__}")
        if spec.kind == "joint":
            g = np.array(spec.g)
            if g.size != robot.dof:
                raise ScenarioError(f"key 'secondary.g': expected {robot.dof} joint velocities; found {spec.g!r}")
            return lambda: g
        model = robot.model
        if spec.q_ref is None and model.nq != model.nv:
            raise ScenarioError(f"key 'secondary.q_ref': expected {model.nq} joint positions (the arm has joints "
                                f"without a middle, nq = {model.nq} > nv = {model.nv}); found None")
        q_ref = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit) if spec.q_ref is None else np.array(spec.q_ref)
        if q_ref.size != model.nq:
            raise ScenarioError(f"key 'secondary.q_ref': expected {model.nq} joint positions; found {spec.q_ref!r}")
        return lambda: -spec.gain * pin.difference(model, q_ref, robot.q)

    def select(self, names=None) -> tuple[RunSpec, ...]:
        """The runs whose label or law is in ``names`` (every run for None); a name that
        matches no run is a :class:`ScenarioError`, even if others match."""
        if names is None:
            return self.runs
        names = (names,) if isinstance(names, str) else tuple(names)
        unknown = [n for n in names if not any(n in (r.label, r.law) for r in self.runs)]
        if unknown:
            raise ScenarioError(f"scenario {self.name!r} has no run named {unknown} (by label or law); "
                                f"runs: {[r.label for r in self.runs]}")
        return tuple(r for r in self.runs if r.label in names or r.law in names)

    def run(self, label: str) -> RunSpec:
        """The run entry labelled ``label``."""
        for run in self.runs:
            if run.label == label:
                return run
        raise UnknownNameError(f"scenario {self.name!r} has no run {label!r}; runs: {[r.label for r in self.runs]}")
