"""A scenario's stack of tasks: the ``[[levels]]`` tables, their task kinds and schedules.

Each level is a task kind (:data:`TASK_KINDS`) giving, at the robot's current state, its
rows (J, e, h), with an activation schedule (:class:`Schedule`) giving its whole-task
activation at time t, and an optional gain. :class:`qpvfs.simulate.StackLoop` runs them
through a :mod:`qpvfs.hierarchy` stack. The file format is in ``docs/scenarios.md``.

Task kinds (n joint velocities; the camera task's J = L cJc, e = s - s*):

- ``image_points``: the camera task on the target's ``points`` (indices, default every
  point), h the image-border buffer of seed 000 eq. (48) (``camera.buffer_px``).
- ``point_centering``: image point ``point`` kept at ``centre`` (normalised coordinates,
  default the principal point): its two rows of the camera task, with that point's h.
- ``joint_limits``: one row per joint, J = I, e_j = q_j - clip(q_j, lo_j + b_j, hi_j - b_j)
  (how deep the joint is in its buffer, rad), h_j = f_b(b_j - depth_j) with f the
  transient of eq. (48) and b_j = ``buffer`` x the joint's range: 0 outside the buffer, 1
  at the limit, C-infinity in between, as (48) does at the image border (mirrored: a
  joint-limit row activates as the joint nears its limit, a feature deactivates).
- ``posture``: J = I, e = q - q_ref (``pinocchio.difference``), default q_ref the middle
  of the joint ranges.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import numpy as np
import pinocchio as pin

from qpvfs.activation import _transient
from qpvfs.errors import ScenarioError
from qpvfs.scenario.toml import TomlTable, is_number

__all__ = ["LevelSpec", "SCHEDULE_KINDS", "Schedule", "TASK_KINDS", "Task", "hard_rows", "make_task", "parse_levels"]

TASK_KINDS = ("image_points", "point_centering", "joint_limits", "posture")
SCHEDULE_KINDS = ("always", "step", "ramp", "rule")
_SHAPES = ("smooth", "linear")
_TASK_KEYS = {"image_points": ("points",), "point_centering": ("point", "centre"), "joint_limits": ("buffer",),
              "posture": ("q_ref",)}
_SCHEDULE_KEYS = {"always": (), "step": ("at", "initial"), "ramp": ("at", "duration", "initial", "shape"),
                  "rule": ("level", "below", "above", "duration", "initial")}


@dataclass(frozen=True)
class Schedule:
    """A level's whole-task activation a(t) in [0, 1].

    - ``always``: 1.
    - ``step``: ``initial`` (0 or 1), toggled at each time of ``at`` (s).
    - ``ramp``: the same toggles, each spread over ``duration`` s from its time of ``at``:
      ``shape`` "smooth" follows the transient of eq. (48) (every derivative 0 at both
      ends), "linear" a straight line.
    - ``rule``: from the state: a moves towards 1 while the error norm sqrt(sum h e^2) of
      level ``level`` is ``below`` (or ``above``) the threshold, towards 0 otherwise, at the
      rate 1 / ``duration`` (a per iteration rate-limited, linear), from ``initial``.
    """

    kind: str = "always"
    at: tuple[float, ...] = ()
    initial: float = 1.0
    duration: float = 0.0
    shape: str = "smooth"
    level: str | None = None
    threshold: float = 0.0
    below: bool = True

    def value(self, t: float) -> float:
        """a(t) of an ``always``, ``step`` or ``ramp`` schedule (t in s)."""
        a = self.initial
        for start in self.at:
            if t < start:
                break
            progress = 1.0 if t >= start + self.duration else self._progress((t - start) / self.duration)
            a = a + (1.0 - 2.0 * a) * progress  # towards 1 - a, the toggled value
        return a

    def _progress(self, x: float) -> float:
        """0 at x = 0, 1 at x = 1, the ramp's shape in between."""
        return x if self.shape == "linear" else 1.0 - float(_transient(np.array(x), 1.0))

    def follow(self, a: float, holds: bool, dt: float) -> float:
        """The next a of a ``rule`` schedule after a period dt (s), from a, when its condition
        ``holds``."""
        rate = np.inf if self.duration == 0.0 else dt / self.duration
        return min(1.0, a + rate) if holds else max(0.0, a - rate)


@dataclass(frozen=True)
class LevelSpec:
    """One ``[[levels]]`` table: ``name`` (unique in the stack), task ``kind``, its
    ``params`` (see the module), ``gain`` (1/s; None: the run's stack gain) and ``schedule``."""

    name: str
    kind: str
    params: dict = field(default_factory=dict)
    gain: float | None = None
    schedule: Schedule = Schedule()


def parse_levels(data: dict, source: str) -> tuple[LevelSpec, ...]:
    """The ``[[levels]]`` array of ``data`` (empty without one), in priority order."""
    if "levels" not in data:
        return ()
    entries = data["levels"]
    if not isinstance(entries, list) or not entries or not all(isinstance(x, dict) for x in entries):
        raise ScenarioError(f"{source}: key 'levels': expected a non-empty array of [[levels]] tables; "
                            f"found {entries!r}")
    levels = []
    for i, entry in enumerate(entries):
        table = TomlTable(entry, f"levels[{i}].", source)
        level = _level(table, [spec.name for spec in levels])
        levels.append(level)
    names = [spec.name for spec in levels]
    for i, spec in enumerate(levels):
        if spec.schedule.kind == "rule" and spec.schedule.level not in names:
            raise TomlTable(entries[i], f"levels[{i}].schedule.", source).fail(
                "level", f"the name of a level of the stack, one of {names}", spec.schedule.level)
    if sum(spec.kind == "image_points" for spec in levels) > 1:
        raise ScenarioError(f"{source}: key 'levels': expected at most one level of kind 'image_points' (the "
                            f"camera task); found {[s.name for s in levels if s.kind == 'image_points']}")
    return tuple(levels)


def _level(table: TomlTable, taken: list[str]) -> LevelSpec:
    kind = table.string("kind", TASK_KINDS)
    table.check_keys({"name", "kind", "gain", "schedule", *_TASK_KEYS[kind]})
    name = table.get("name", "a name of letters, digits and '_' starting with a letter, unique in the stack",
                     lambda v: isinstance(v, str) and v.isidentifier() and v.isascii() and v not in taken, kind)
    if name in taken:
        raise table.fail("name", f"a name unique in the stack (default: the kind); taken: {taken}", name)
    params = {}
    if kind == "image_points" and "points" in table.data:
        params["points"] = tuple(table.get("points", "a non-empty list of distinct point indices (integers >= 0)",
                                           lambda v: isinstance(v, list) and v and len(set(v)) == len(v) and all(
                                               isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v)))
    if kind == "point_centering":
        params["point"] = table.get("point", "a point index, an integer >= 0",
                                    lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0)
        params["centre"] = table.vector("centre", 2, (0.0, 0.0))
    elif kind == "joint_limits":
        params["buffer"] = table.number("buffer", 0.1, 0.0, strict=True, maximum=0.5)
    elif kind == "posture":
        params["q_ref"] = table.vector("q_ref", default=None)
    gain = table.number("gain", None, 0.0, strict=True) if "gain" in table.data else None
    schedule = _schedule(table.table("schedule", {}))
    return LevelSpec(name, kind, params, gain, schedule)


def _schedule(table: TomlTable) -> Schedule:
    kind = table.string("kind", SCHEDULE_KINDS, "always")
    table.check_keys({"kind", *_SCHEDULE_KEYS[kind]})
    if kind == "always":
        return Schedule()
    initial = table.get("initial", "0 or 1", lambda v: is_number(v) and v in (0, 1), 1)
    if kind == "rule":
        return _rule(table, float(initial))
    at = table.get("at", "a non-empty list of times (s), increasing, >= 0",
                   lambda v: isinstance(v, list) and v and all(is_number(x) and x >= 0 for x in v)
                   and all(a < b for a, b in zip(v, v[1:])))
    duration = table.number("duration", minimum=0.0, strict=True) if kind == "ramp" else 0.0
    overlapping = [b for a, b in zip(at, at[1:]) if b < a + duration]
    if overlapping:
        raise table.fail("at", f"toggle times at least duration = {duration:g} s apart (one ramp ends "
                               f"before the next starts)", at)
    shape = table.string("shape", _SHAPES, "smooth") if kind == "ramp" else "linear"
    return Schedule(kind, tuple(float(x) for x in at), float(initial), duration, shape)


def _rule(table: TomlTable, initial: float) -> Schedule:
    level = table.string("level")
    sides = [key for key in ("below", "above") if key in table.data]
    if len(sides) != 1:
        raise table.fail("below", "exactly one of the keys 'below' and 'above' (a threshold on the error norm "
                                  "of level 'level')", sides)
    threshold = table.number(sides[0], minimum=0.0)
    duration = table.number("duration", 0.0, 0.0)
    return Schedule("rule", (), initial, duration, "linear", level, threshold, sides[0] == "below")


class Task:
    """A level's rows at the current state: :meth:`rows` -> (J, e, h); built by :func:`make_task`."""

    def __init__(self, spec: LevelSpec, robot, features):
        self.spec, self.robot, self.features = spec, robot, features

    def rows(self, camera_J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError


def _point_rows(spec: LevelSpec, key: str, points, features) -> np.ndarray:
    """The feature rows (2j, 2j + 1) of the target's points ``points``, checked against it."""
    p = features.behind.size
    if max(points) >= p:
        raise ScenarioError(f"key 'levels.{spec.name}.{key}': expected point indices below {p} (the target's "
                            f"points); found {list(points) if key == 'points' else points[0]}")
    return np.ravel([(2 * j, 2 * j + 1) for j in points])


class ImagePoints(Task):
    """The camera task: J = L cJc, e = s - s*, h of eq. (48), on the level's points."""

    def __init__(self, spec, robot, features):
        super().__init__(spec, robot, features)
        points = spec.params.get("points")
        # an index array: the rows are copies (a Level holds them; features.h changes in place)
        self.feature_rows = np.arange(features.s.size) if points is None else _point_rows(spec, "points", points, features)

    def rows(self, camera_J):
        rows, features = self.feature_rows, self.features
        return camera_J[rows], (features.s - features.s_star)[rows], features.h[rows]


class PointCentering(Task):
    """Point ``point`` at ``centre``: rows 2 point, 2 point + 1 of the camera task."""

    def __init__(self, spec, robot, features):
        super().__init__(spec, robot, features)
        self._rows = _point_rows(spec, "point", (spec.params["point"],), features)
        self._centre = np.array(spec.params["centre"])

    def rows(self, camera_J):
        rows, features = self._rows, self.features
        return camera_J[rows], features.s[rows] - self._centre, features.h[rows]


class JointLimits(Task):
    """One row per joint, active in a buffer of ``buffer`` x range near each limit."""

    def __init__(self, spec, robot, features):
        super().__init__(spec, robot, features)
        lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
        self._width = spec.params["buffer"] * (hi - lo)
        self._inner = lo + self._width, hi - self._width
        self._eye = np.eye(robot.dof)

    def rows(self, camera_J):
        q = self.robot.q
        e = q - np.clip(q, *self._inner)
        return self._eye, e, _transient(self._width - np.abs(e), self._width)


class Posture(Task):
    """J = I, e = q - q_ref."""

    def __init__(self, spec, robot, features):
        super().__init__(spec, robot, features)
        model, q_ref = robot.model, spec.params["q_ref"]
        mid = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
        self._q_ref = mid if q_ref is None else np.array(q_ref)
        if self._q_ref.size != model.nq:
            raise ScenarioError(f"key 'levels.{spec.name}.q_ref': expected {model.nq} joint positions; found {q_ref!r}")
        self._eye, self._ones = np.eye(robot.dof), np.ones(robot.dof)

    def rows(self, camera_J):
        return self._eye, pin.difference(self.robot.model, self._q_ref, self.robot.q), self._ones


_TASKS = {"image_points": ImagePoints, "point_centering": PointCentering, "joint_limits": JointLimits,
          "posture": Posture}


def make_task(spec: LevelSpec, robot, features) -> Task:
    """The task of ``spec`` on ``robot`` (joint-space kinds need an arm with finite limits)."""
    if spec.kind in ("joint_limits", "posture"):
        if not robot.joint_space:
            raise ScenarioError(f"key 'levels.{spec.name}.kind': {spec.kind!r} needs a joint-space robot (an arm); "
                                f"the robot is a {type(robot).__name__}")
        model = robot.model
        if model.nq != model.nv or not np.isfinite(model.upperPositionLimit - model.lowerPositionLimit).all():
            raise ScenarioError(f"key 'levels.{spec.name}.kind': {spec.kind!r} needs joints with finite position "
                                f"limits and nq = nv; the arm has nq = {model.nq}, nv = {model.nv}")
    return _TASKS[spec.kind](spec, robot, features)


def hard_rows(constraints: tuple[dict, ...], robot, dt: float) -> tuple[dict, ...]:
    """A stack run's ``constraints`` with what the robot fixes filled in: a ``joint_limits``
    entry takes the arm's position and velocity limits for the parameters it omits, and the
    control period ``dt`` (s) as its look-ahead ``dt_s``."""
    out = []
    for entry in constraints:
        if entry["kind"] == "joint_limits" and robot.joint_space:
            model = robot.model
            entry = {"q_min": model.lowerPositionLimit, "q_max": model.upperPositionLimit,
                     "qdot_max": model.velocityLimit, "dt_s": dt, **entry}
        out.append(entry)
    return tuple(out)
