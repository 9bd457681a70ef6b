"""Scenario files -> :class:`~qpvfs.scenario.specs.Scenario`: parsing and validation.

The file format is documented in ``docs/scenarios.md``. Every invalid value raises a
:class:`~qpvfs.errors.ScenarioError` naming the file, the key (``control.dt``), the
expected type and the value found.
"""

from __future__ import annotations

from dataclasses import replace
from os import PathLike
from pathlib import Path

import numpy as np
import pinocchio as pin

from qpvfs.camera import INTERACTION_MODES, Camera
from qpvfs.command import Context
from qpvfs.errors import DomainError, QpvfsError, ScenarioError
from qpvfs.constraints import CONSTRAINTS, make_constraint
from qpvfs.laws import LAWS, law_names
from qpvfs.output import LABEL_RULE, is_label
from qpvfs.robots import ARMS, MODELS, POSE_MAX_TRANSLATION, pose_to_se3
from qpvfs.scenario.files import find_scenario
from qpvfs.scenario.levels import hard_rows, make_task, parse_levels
from qpvfs.scenario.specs import RobotSpec, RunSpec, Scenario, SecondarySpec, StackRunSpec
from qpvfs.scenario.toml import TomlTable, is_file, is_number, read_extended

__all__ = ["MAX_DT", "load_scenario", "parse_runs"]

MAX_DT = 10.0
"""Longest accepted control period ``control.dt``, s."""
"""The ``kind`` of a run's ``constraints`` entry (:mod:`qpvfs.constraints`)."""

_ROBOT_KINDS = ("free_camera", *ARMS, "urdf", "model")
_SECONDARY_KINDS = ("twist", "joint", "posture")
_ANGULAR_UNITS = ("deg", "rad")
_ROBOT_KEYS = {
    "free_camera": (),
    **{arm: ("q0",) for arm in ARMS},
    "urdf": ("q0", "urdf", "camera_frame", "camera_placement"),
    "model": ("name", "q0", "camera_frame", "camera_placement"),
}
_SECONDARY_KEYS = {"twist": ("g", "angular_unit"), "joint": ("g",), "posture": ("gain", "q_ref")}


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
    table.check_keys({"kind", *_ROBOT_KEYS["urdf"], *_ROBOT_KEYS["model"]})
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
    model = kind == "model"
    return RobotSpec(
        kind=kind,
        q0=table.vector("q0", default=None),
        urdf=urdf,
        camera_frame=table.string("camera_frame", default=None if model else "camera"),
        camera_placement=table.vector("camera_placement", 6, default=None),
        name=table.string("name", tuple(MODELS)) if model else None,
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


def parse_runs(data: dict, source: str, levels: tuple[str, ...] = ()) -> tuple[RunSpec, ...]:
    """The ``[[runs]]`` array of ``data`` as run specs, each law built once to check it; with
    the names of a stack's ``levels``, stack runs (:func:`parse_stack_runs`)."""
    from qpvfs.backends import available_backends
    from qpvfs.formulations import FORMULATIONS

    if levels:
        return parse_stack_runs(data, source, levels)
    specs = []
    for i, table in _run_tables(data, source):
        table.check_keys({"label", "law", "params", "formulation", "backend", "constraints"})
        formulation = table.string("formulation", ("closed_form", *FORMULATIONS), default="closed_form")
        closed = formulation == "closed_form"
        law = table.string("law", tuple(LAWS) if closed else tuple(law_names()))
        backend, constraints = _solver_keys(table, closed, tuple(available_backends()))
        params = dict(table.table("params", {}).data)
        label = table.get("label", LABEL_RULE, is_label, law)
        _append(specs, table, RunSpec(label, law, params, formulation, backend, constraints), _law_error)
    return tuple(specs)


def _solver_keys(table: TomlTable, closed: bool, backends: tuple[str, ...]) -> tuple[str | None, tuple[dict, ...]]:
    """(backend, constraints) of a run: neither with formulation 'closed_form', which solves no QP."""
    if closed and "backend" in table.data:
        raise table.fail("backend", "no backend with formulation 'closed_form' (it solves no QP)", table.data["backend"])
    backend = None if closed else table.string("backend", backends, default="proxsuite")
    constraints = _constraints(table)
    if closed and constraints:
        raise table.fail("constraints", "no constraints with formulation 'closed_form' (a QP formulation "
                                        "takes them)", list(constraints))
    return backend, constraints


def _append(specs: list, table: TomlTable, spec: RunSpec, blame) -> None:
    """``spec`` appended to ``specs`` once its law builds (else ``blame(table, spec, err)``,
    the key's error) and its label is unique."""
    try:
        spec.build_law()
    except QpvfsError as err:
        raise blame(table, spec, err) from None
    if any(other.label == spec.label for other in specs):
        raise table.fail("label", "a label unique in the scenario", spec.label)
    specs.append(spec)


def _run_tables(data: dict, source: str) -> list[tuple[int, TomlTable]]:
    runs = data.get("runs")
    if not isinstance(runs, list) or not runs or not all(isinstance(r, dict) for r in runs):
        raise ScenarioError(f"{source}: key 'runs': expected a non-empty array of [[runs]] tables; found {runs!r}")
    return [(i, TomlTable(entry, f"runs[{i}].", source)) for i, entry in enumerate(runs)]


def parse_stack_runs(data: dict, source: str, levels: tuple[str, ...]) -> tuple[StackRunSpec, ...]:
    """The ``[[runs]]`` of a stack scenario: ``method`` (:data:`qpvfs.hierarchy.METHODS`),
    ``formulation`` ("closed_form", "hqp", "wls"), ``backend`` (a QP backend, or "daqp" for
    daqp's native hierarchy), ``params``, ``levels`` (names of ``levels``), ``constraints``."""
    from qpvfs.backends import available_backends
    from qpvfs.hierarchy import METHODS, NATIVE_BACKEND

    specs = []
    for i, table in _run_tables(data, source):
        table.check_keys({"label", "method", "params", "formulation", "backend", "levels", "constraints"})
        method = table.string("method", tuple(METHODS))
        formulation = table.string("formulation", METHODS[method].formulations, default="closed_form")
        backend, constraints = _solver_keys(table, formulation == "closed_form",
                                            (*available_backends(), NATIVE_BACKEND))
        chosen = table.get("levels", f"a non-empty list of level names from {list(levels)}",
                           lambda v: isinstance(v, list) and v and all(x in levels for x in v)
                           and len(set(v)) == len(v), None)
        label = table.get("label", LABEL_RULE, is_label, method)
        spec = StackRunSpec(label, method, dict(table.table("params", {}).data), formulation, backend, constraints,
                            None if chosen is None else tuple(chosen))
        _append(specs, table, spec, _stack_error)
    return tuple(specs)


def _stack_error(table: TomlTable, spec: StackRunSpec, err: QpvfsError) -> ScenarioError:
    """The key to blame for a stack that does not build: its backend if it builds on no
    parameters either (daqp's native hierarchy is classical only), else its parameters."""
    try:
        replace(spec, params={}).build_law()
    except QpvfsError:
        return table.fail("backend", f"a backend of stack method {spec.law!r} ({spec.formulation}) ({err})",
                          spec.backend)
    return table.fail("params", f"parameters of stack method {spec.law!r} ({spec.formulation}) ({err})", spec.params)


def _constraints(table: TomlTable) -> tuple[dict, ...]:
    """``constraints = [{ kind = "visibility", <parameters> }, ...]`` of a run; the
    parameters are checked when the law is built."""
    entries = table.get("constraints", "an array of inline tables { kind = ..., <parameters> }",
                        lambda v: isinstance(v, list) and all(isinstance(c, dict) for c in v), [])
    for j, entry in enumerate(entries):
        TomlTable(entry, f"{table.where}constraints[{j}].", table.source).string("kind", tuple(CONSTRAINTS))
    return tuple(dict(entry) for entry in entries)


def _law_error(table: TomlTable, spec: RunSpec, err: QpvfsError) -> ScenarioError:
    """The key to blame for a law that does not build: its constraints if it builds without
    them, else its parameters (with the error of the law alone)."""
    if spec.constraints:
        try:
            replace(spec, constraints=()).build_law()
        except QpvfsError as alone:
            err = alone
        else:
            return table.fail("constraints", f"constraints valid for law {spec.law!r} ({err})", list(spec.constraints))
    return table.fail("params", f"parameters of law {spec.law!r} ({err})", spec.params)


def _scenario(data: dict, source: str, path: Path | None) -> Scenario:
    top = TomlTable(data, "", source)
    top.check_keys({"description", "robot", "camera", "target", "poses", "control", "secondary", "levels", "runs"})
    poses = top.table("poses")
    poses.check_keys({"rotation_unit", "initial", "desired"})
    unit = poses.string("rotation_unit", _ANGULAR_UNITS)
    control = top.table("control")
    control.check_keys({"interaction", "dt", "iterations", "tolerance", "stop_at_tolerance"})
    robot = _robot(top.table("robot", {}), None if path is None else path.parent)
    levels = parse_levels(data, source)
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
        runs=parse_runs(data, source, tuple(spec.name for spec in levels)),
        levels=levels,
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
        fallback = "name" if scenario.robot.kind == "model" else "urdf"
        key = next((k for k in ("q0", "camera_frame") if str(err).startswith(k)), fallback)
        raise ScenarioError(f"{source}: key 'robot.{key}': {err}") from None
    try:
        scenario.features()
    except (QpvfsError, ValueError) as err:
        raise ScenarioError(f"{source}: key 'poses.desired': {err}") from None
    try:
        scenario.secondary_motion(robot)
        features = scenario.features()
        for spec in scenario.levels:
            make_task(spec, robot, features)
    except ScenarioError as err:
        raise ScenarioError(f"{source}: {err}") from None
    for i, run in enumerate(scenario.runs if scenario.levels else ()):
        try:
            scenario.stack_levels(run)
        except ScenarioError as err:
            raise ScenarioError(f"{source}: key 'runs[{i}].levels': {err}") from None
    for i, run in enumerate(scenario.runs):
        entries = hard_rows(run.constraints, robot, scenario.dt) if scenario.levels else run.constraints
        try:
            _dry_rows(entries, robot, features)
        except QpvfsError as err:
            raise ScenarioError(f"{source}: key 'runs[{i}].constraints': expected constraints valid on this robot "
                                f"({err}); found {list(run.constraints)}") from None


def _dry_rows(entries, robot, features) -> None:
    """Build each constraint and read its rows once, on a zero J of the camera task's shape
    (k feature rows, the robot's dof) at the initial state: a size that does not fit the
    robot (joint limits of 6 joints on a 7-joint arm) fails here, not at iteration 0."""
    k, n = features.s.size, robot.dof
    context = Context(s=features.s, q=robot.q)
    for entry in entries:
        make_constraint(entry).rows(np.zeros((k, n)), np.zeros(k), np.ones(k), context)


def load_scenario(source) -> Scenario:
    """A scenario from a bundled name, a ``.toml`` path, or an already parsed dict."""
    if isinstance(source, dict):
        return _scenario(source, "<dict>", None)
    if not isinstance(source, (str, PathLike)):
        raise ScenarioError(f"scenario must be a bundled name, a .toml path or a dict; got {source!r}")
    path = find_scenario(source)
    return _scenario(read_extended(path), path.name, path)
