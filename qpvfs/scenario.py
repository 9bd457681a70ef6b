"""Declarative TOML scenarios -> camera, target, robot, secondary task and runs.

The file format is documented in ``docs/scenarios.md``. Every invalid value raises a
:class:`~qpvfs.errors.ScenarioError` naming the file, the key (``control.dt``), the
expected type and the value found. Bundled scenarios live in ``comparisons/scenarios/``
at the top of the repository and are found by name (``seed000_exp1``) or by path.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Callable

import numpy as np
import pinocchio as pin

from qpvfs.camera import INTERACTION_MODES, Camera, PointFeatures
from qpvfs.errors import DomainError, QpvfsError, ScenarioError, UnknownNameError
from qpvfs.laws import LAWS, get_law
from qpvfs.output import LABEL_RULE, is_label
from qpvfs.robots import ARMS, POSE_MAX_TRANSLATION, Arm, FreeCamera, Robot, pose_to_se3
from qpvfs.toml_table import TomlTable, find_toml, is_file, is_number, read_toml

__all__ = [
    "COMPARISONS_DIR",
    "MAX_DT",
    "SCENARIOS_DIR",
    "RobotSpec",
    "RunSpec",
    "Scenario",
    "SecondarySpec",
    "bundled_scenarios",
    "find_scenario",
    "load_scenario",
    "parse_runs",
]

def _comparisons_dir() -> Path:
    package = Path(__file__).resolve().parent
    installed = package / "comparisons"  # a wheel installs comparisons/ there
    return installed if installed.is_dir() else package.parent / "comparisons"


COMPARISONS_DIR = _comparisons_dir()
"""The bundled comparison files: ``comparisons/`` at the top of the repository (a
checkout) or ``qpvfs/comparisons`` (an installed wheel)."""
SCENARIOS_DIR = COMPARISONS_DIR / "scenarios"
"""The bundled scenario files: ``comparisons/scenarios/``."""

MAX_DT = 10.0
"""Longest accepted control period ``control.dt``, s."""

_ROBOT_KINDS = ("free_camera", *ARMS, "urdf")
_SECONDARY_KINDS = ("twist", "joint", "posture")
_ANGULAR_UNITS = ("deg", "rad")
_ROBOT_KEYS = {
    "free_camera": (),
    **{arm: ("q0",) for arm in ARMS},
    "urdf": ("q0", "urdf", "camera_frame", "camera_placement"),
}
_SECONDARY_KEYS = {"twist": ("g", "angular_unit"), "joint": ("g",), "posture": ("gain", "q_ref")}


@dataclass(frozen=True)
class RobotSpec:
    """``[robot]``: kind, arm initial configuration (rad), URDF path and camera frame."""

    kind: str = "free_camera"
    q0: tuple[float, ...] | None = None
    urdf: Path | None = None
    camera_frame: str = "camera"
    camera_placement: tuple[float, ...] | None = None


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
    by ``formulation`` ("closed_form", "wls", "hqp") on ``backend``."""

    label: str
    law: str
    params: dict
    formulation: str = "closed_form"
    backend: str | None = None

    def __post_init__(self):
        if not is_label(self.label):
            raise DomainError(f"label must be {LABEL_RULE}; got {self.label!r}")

    def build_law(self):
        """A fresh law object (with its own solver objects for a QP formulation)."""
        return get_law(self.law, formulation=self.formulation, backend=self.backend, **self.params)


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario; poses are object poses in the camera frame (cMo)."""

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

    def build_robot(self) -> Robot:
        """A fresh robot at the initial pose (the target placed for an arm)."""
        spec = self.robot
        if spec.kind == "free_camera":
            return FreeCamera(self.initial)
        if spec.kind == "urdf":
            return Arm.from_urdf(spec.urdf, spec.camera_frame, spec.q0, self.initial, spec.camera_placement)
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


_REPLACED_WHOLE = ("secondary", "runs")


def _merge(base: dict, override: dict) -> dict:
    """``override`` on top of ``base``, key by key in tables; ``[secondary]``, the
    ``[[runs]]`` list and a ``[robot]`` that changes the robot kind are replaced whole
    (the base's keys of another kind, q0 of an arm, say, do not apply)."""
    out = dict(base)
    for key, value in override.items():
        nested = isinstance(value, dict) and isinstance(out.get(key), dict) and key not in _REPLACED_WHOLE
        if nested and key == "robot" and value.get("kind", out[key].get("kind")) != out[key].get("kind"):
            nested = False
        out[key] = _merge(out[key], value) if nested else value
    return out


def _read(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """The TOML data of ``path``, with its ``extends`` chain merged in."""
    if path in seen:
        raise ScenarioError(f"{path.name}: key 'extends': expected no cycle; found {[p.name for p in seen]}")
    data = read_toml(path)
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or not is_file(path.parent / base):
        raise ScenarioError(f"{path.name}: key 'extends': expected the path of a scenario file "
                            f"(relative to {path.parent}); found {base!r}")
    return _merge(_read((path.parent / base).resolve(), (*seen, path)), data)


def _pose(table: TomlTable, key: str, unit: str = "rad", required: bool = True) -> pin.SE3 | None:
    """The pose ``key`` (t m, theta-u in ``unit``) within the range of :func:`pose_to_se3`."""
    value = table.vector(key, 6) if required else table.vector(key, 6, None)
    if value is None:
        return None
    pose = np.array(value)
    if unit == "deg":
        pose[3:] = np.deg2rad(pose[3:])
    try:
        return pose_to_se3(pose)
    except DomainError as err:
        raise table.fail(key, f"a pose in range ({err})", list(value)) from None


def _robot(table: TomlTable, base: Path | None) -> RobotSpec:
    table.check_keys({"kind", *_ROBOT_KEYS["urdf"]})
    kind = table.string("kind", _ROBOT_KINDS)
    allowed = ["kind", *_ROBOT_KEYS[kind]]
    extra = sorted(table.data.keys() - set(allowed))
    if extra:
        raise table.fail(extra[0], f"only keys that apply to robot.kind = {kind!r}, {allowed}", extra)
    _pose(table, "camera_placement", required=False)  # checks its range
    urdf = table.string("urdf", default=None)
    if kind == "urdf" and urdf is None:
        raise table.fail("urdf", "a URDF path (robot.kind = 'urdf')", None)
    urdf = None if urdf is None else (base / urdf if base else Path(urdf))
    if urdf is not None and not is_file(urdf):
        raise table.fail("urdf", "an existing URDF file", str(urdf))
    return RobotSpec(
        kind=kind,
        q0=table.vector("q0", default=None),
        urdf=urdf,
        camera_frame=table.string("camera_frame", default="camera"),
        camera_placement=table.vector("camera_placement", 6, default=None),
    )


def _camera(table: TomlTable) -> Camera:
    fields = ("px", "py", "u0", "v0", "width", "height", "buffer_px")
    table.check_keys(set(fields))
    defaults = Camera()
    values = {name: table.number(name, getattr(defaults, name)) for name in fields}
    try:
        return Camera(**values)
    except QpvfsError as err:
        raise ScenarioError(f"{table.source}: table 'camera': {err}") from None


def _points(table: TomlTable) -> np.ndarray:
    table.check_keys({"points"})
    points = table.get(
        "points", f"a list of [X, Y, Z] points (m), each within {POSE_MAX_TRANSLATION:g} m of the origin",
        lambda v: isinstance(v, list) and len(v) > 0
        and all(isinstance(p, list) and len(p) == 3 and all(map(is_number, p))
                and np.hypot.reduce(np.asarray(p, dtype=float)) <= POSE_MAX_TRANSLATION for p in v),
    )
    return np.array(points, dtype=float)


def _secondary(table: TomlTable | None, robot: RobotSpec) -> SecondarySpec | None:
    if table is None:
        return None
    kind = table.string("kind", _SECONDARY_KINDS)
    table.check_keys({"kind", *_SECONDARY_KEYS[kind]})
    if kind != "twist" and robot.kind == "free_camera":
        raise table.fail("kind", "'twist' on a free camera", kind)
    if kind == "posture":
        return SecondarySpec(kind, gain=table.number("gain", 1.0, 0.0), q_ref=table.vector("q_ref", default=None))
    g = np.array(table.vector("g", 6 if kind == "twist" else None))
    if kind == "twist" and table.string("angular_unit", _ANGULAR_UNITS) == "deg":
        g[3:] = np.deg2rad(g[3:])
    return SecondarySpec(kind, g=tuple(g.tolist()))


def parse_runs(data: dict, source: str) -> tuple[RunSpec, ...]:
    """The ``[[runs]]`` array of ``data`` as run specs, each law built once to check it."""
    from qpvfs.backends import available_backends
    from qpvfs.formulations import FORMULATIONS, law_names

    runs = data.get("runs")
    if not isinstance(runs, list) or not runs or not all(isinstance(r, dict) for r in runs):
        raise ScenarioError(f"{source}: key 'runs': expected a non-empty array of [[runs]] tables; found {runs!r}")
    specs = []
    for i, entry in enumerate(runs):
        table = TomlTable(entry, f"runs[{i}].", source)
        table.check_keys({"label", "law", "params", "formulation", "backend"})
        formulation = table.string("formulation", ("closed_form", *FORMULATIONS), default="closed_form")
        closed = formulation == "closed_form"
        law = table.string("law", tuple(LAWS) if closed else tuple(law_names()))
        if closed and "backend" in table.data:
            raise table.fail("backend", "no backend with formulation 'closed_form' (it solves no QP)", table.data["backend"])
        backend = None if closed else table.string("backend", tuple(available_backends()), default="proxsuite")
        params = dict(table.table("params", {}).data)
        label = table.get("label", LABEL_RULE, is_label, law)
        spec = RunSpec(label, law, params, formulation, backend)
        try:
            spec.build_law()
        except QpvfsError as err:
            raise table.fail("params", f"parameters of law {law!r} ({err})", params) from None
        if any(other.label == spec.label for other in specs):
            raise table.fail("label", "a label unique in the scenario", spec.label)
        specs.append(spec)
    return tuple(specs)


def _scenario(data: dict, source: str, path: Path | None) -> Scenario:
    top = TomlTable(data, "", source)
    top.check_keys({"description", "robot", "camera", "target", "poses", "control", "secondary", "runs"})
    poses = top.table("poses")
    poses.check_keys({"rotation_unit", "initial", "desired"})
    unit = poses.string("rotation_unit", _ANGULAR_UNITS)
    control = top.table("control")
    control.check_keys({"interaction", "dt", "iterations", "tolerance", "stop_at_tolerance"})
    robot = _robot(top.table("robot", {}), None if path is None else path.parent)
    iterations = control.get(
        "iterations", "an integer >= 1", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1
    )
    scenario = Scenario(
        name=path.stem if path else "scenario",
        description=top.string("description", default=""),
        path=path,
        robot=robot,
        camera=_camera(top.table("camera", {})),
        points=_points(top.table("target")),
        initial=_pose(poses, "initial", unit),
        desired=_pose(poses, "desired", unit),
        interaction=control.string("interaction", INTERACTION_MODES, "current"),
        dt=control.number("dt", minimum=0.0, strict=True, maximum=MAX_DT),
        iterations=iterations,
        tolerance=control.number("tolerance", 1e-4, 0.0),
        stop_at_tolerance=control.get("stop_at_tolerance", "a boolean", lambda v: isinstance(v, bool), True),
        secondary=_secondary(top.table("secondary", None) if "secondary" in data else None, robot),
        runs=parse_runs(data, source),
    )
    _check_build(scenario, source)
    return scenario


def _check_build(scenario: Scenario, source: str) -> None:
    """Build the robot, the features and the secondary motion once (they are cheap), so
    that values valid alone but not together (q0 and the arm, a URDF file and its frames,
    a desired pose with a point behind the camera) fail at load time, naming the key."""
    try:
        robot = scenario.build_robot()
    except (QpvfsError, ValueError) as err:  # pinocchio raises ValueError on a bad URDF
        key = next((k for k in ("q0", "camera_frame") if str(err).startswith(k)), "urdf")
        raise ScenarioError(f"{source}: key 'robot.{key}': {err}") from None
    try:
        scenario.features()
    except (QpvfsError, ValueError) as err:
        raise ScenarioError(f"{source}: key 'poses.desired': {err}") from None
    try:
        scenario.secondary_motion(robot)
    except ScenarioError as err:
        raise ScenarioError(f"{source}: {err}") from None


def load_scenario(source) -> Scenario:
    """A scenario from a bundled name, a ``.toml`` path, or an already parsed dict."""
    if isinstance(source, dict):
        return _scenario(source, "<dict>", None)
    if not isinstance(source, (str, PathLike)):
        raise ScenarioError(f"scenario must be a bundled name, a .toml path or a dict; got {source!r}")
    path = find_scenario(source)
    return _scenario(_read(path), path.name, path)


def find_scenario(name) -> Path:
    """The path of a scenario file: ``name`` itself if it exists, else a bundled one."""
    return find_toml(name, SCENARIOS_DIR, "scenario")


def bundled_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every bundled scenario, sorted by name."""
    return [
        (path.stem, str(_read(path).get("description", "")).strip().split("\n", 1)[0])
        for path in sorted(SCENARIOS_DIR.glob("*.toml"))
    ]
