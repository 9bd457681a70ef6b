"""The closed loop: features -> activation -> interaction matrix -> law -> integration.

One iteration i at time t_i = i dt (s): observe the target at the current pose, form
e = s - s*, h (eq. (48)), J = L cVe eJe, ask the law for qdot (with the secondary motion
g), log, integrate qdot over dt. :func:`simulate` returns a
:class:`~qpvfs.trajectory.RunResult`; :func:`run_scenario` writes the trajectory files
(their arrays are listed in :mod:`qpvfs.trajectory`). A scenario with ``[[levels]]`` runs a
:class:`StackLoop`: its stack of tasks resolved by a :mod:`qpvfs.hierarchy` stack. A
:class:`Perturbation` (what one Monte-Carlo sample of :mod:`qpvfs.sweep` perturbs) changes
what the law sees and when its command is applied; the task itself, and so the logged s, e
and status, stay the true ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from math import isfinite, sqrt
from time import perf_counter

import numpy as np
import pinocchio as pin

from qpvfs.camera import PointFeatures
from qpvfs.command import Context
from qpvfs.compiled import compiled
from qpvfs.errors import DomainError, QpvfsError, ShapeError
from qpvfs.hierarchy import Level
from qpvfs.laws.base import Law
from qpvfs.output import out_folder
from qpvfs.robots import Arm, FreeCamera
from qpvfs.scenario import RunSpec, Scenario
from qpvfs.scenario.levels import hard_rows, make_task
from qpvfs.trajectory import RunResult, load_trajectory, save_trajectory
from qpvfs.validation import as_matrix, as_vector, check_count

__all__ = [
    "PROJECTOR_RANK_TOL",
    "ClosedLoop",
    "Perturbation",
    "RunResult",
    "StackLoop",
    "load_trajectory",
    "make_loop",
    "run_scenario",
    "save_trajectory",
    "simulate",
]


PROJECTOR_RANK_TOL = 1e-8
"""Singular values of the matrix applied to g above this count in ``projector_rank``."""
LOG_CHUNK = 4096
"""Rows the log starts with; it doubles when full, up to the horizon."""
SCALE_RANGE = (1e-3, 1e3)
"""Accepted factors of :attr:`Perturbation.depth_scale` and :attr:`Perturbation.intrinsics_scale`
(beyond, no calibration error but another camera or target)."""
MAX_PIXEL_NOISE = 1e4
"""Largest accepted |entry| of :attr:`Perturbation.pixel_noise`, px (ten image widths)."""


@dataclass(frozen=True)
class Perturbation:
    """What one Monte-Carlo sample perturbs inside the closed loop (:mod:`qpvfs.sweep` draws it).

    At iteration i the law sees the target through a miscalibrated camera: the measured
    pixels are the true camera's pixels of the true s plus ``pixel_noise[i]``, converted to
    normalised coordinates by the law's camera (the true one with ``intrinsics_scale``);
    s* is the true camera's pixels of s* (a desired image taught in pixels) converted the
    same way; h (eq. (48)) is the law camera's on the measured s; L (and L*) use each
    point's depth times ``depth_scale``. The robot applies at i the command of i - ``delay``
    (zero before the first).

    Attributes
    ----------
    pixel_noise : array (N, 2p), optional
        px added to the measured (u_j, v_j) at iteration i (row i, N >= the horizon).
    depth_scale : array (p,), optional
        Factors on each point's depth Z in L and Z* in L*, in :data:`SCALE_RANGE`.
    intrinsics_scale : array (4,), optional
        Factors on (px, py, u0, v0) of the camera the law uses, in :data:`SCALE_RANGE`.
    delay : int
        0 or 1: periods between a command and its application.
    """

    pixel_noise: np.ndarray | None = None
    depth_scale: np.ndarray | None = None
    intrinsics_scale: np.ndarray | None = None
    delay: int = 0


class ClosedLoop:
    """One run of a scenario: robot, features, law, secondary motion and the log buffers.

    :meth:`step` is one control iteration, written for speed: validation happens here in
    the constructor; the log buffers are allocated in chunks that double when full. The
    log is one float array of rows (the quantities at the columns of :func:`log_columns`,
    read through the views ``log[name]``), the ``behind`` flags, and the rows kept only to
    derive the trajectory (projector, cMo: not held by the trajectory). The free camera and
    the arms whose joints integrate as q + dq run the kernels of :mod:`qpvfs.kernels.loop`
    when :func:`qpvfs.compiled.compiled` is True as the loop is built; other robots, and
    the numpy reference, run :meth:`_step_reference`; so does a loop given a
    :class:`Perturbation` (it also logs ``s_measured`` and ``e_measured``, the law's s and e,
    and ``qdot_sent``, the command sent to the robot).
    """

    def __init__(self, scenario: Scenario, run: RunSpec, iterations: int | None = None,
                 perturbation: Perturbation | None = None):
        self.scenario, self.run = scenario, run
        self.robot = scenario.build_robot()
        self.features = scenario.features()
        self.law = run.build_law()
        self._needs_context = self._reads_context()  # a Context only for a law reading it
        self.secondary_motion = scenario.secondary_motion(self.robot)
        self.iterations = scenario.iterations if iterations is None else check_count("iterations", iterations, 1)
        self._capacity = min(self.iterations, LOG_CHUNK)  # grown on demand (:meth:`_grow`)
        k, p, n = self._task_size(), self.features.behind.size, self.robot.dof
        self._joint_space = self.robot.joint_space
        self._measure = None if perturbation is None else _Measurement(perturbation, scenario, self.features,
                                                                         self.iterations, n)
        self._columns = log_columns(n, k, self.robot.q.size if self._joint_space else 0, perturbation is not None,
                                    self._extra_columns())
        # the log: rows of floats, the behind flags, and the rows of the projectors and cMo
        self._rows = np.zeros((self._capacity, self._columns.pop("width").stop))
        self._behind = np.zeros((self._capacity, p), dtype=bool)
        self._derived = np.zeros((self._capacity, n * n + 16))
        fast = perturbation is None and self.compiled_step and compiled() and _Kernels.supports(self.robot, self.features)
        self._fast = _Kernels(self) if fast else None
        self._views()

    compiled_step = True
    """Whether the kernels of :mod:`qpvfs.kernels.loop` may run this loop's iteration."""

    def _task_size(self) -> int:
        """k, the logged task's rows (``e``, ``s``, ``h``)."""
        return self.features.s.size

    def _reads_context(self) -> bool:
        """Whether the law reads a :class:`~qpvfs.command.Context`."""
        return self.law.needs_context

    def _extra_columns(self) -> dict[str, int]:
        """Widths of the quantities a subclass logs beyond :func:`log_columns`' (none)."""
        return {}

    def _views(self) -> None:
        """The log's views, and the iteration writing into the current log arrays."""
        self.log = {name: self._rows[:, cols] for name, cols in self._columns.items()}
        self.log["behind"] = self._behind
        n = self.robot.dof
        self._projectors = self._derived[:, :n * n].reshape(-1, n, n)
        self._cMo = self._derived[:, n * n:].reshape(-1, 4, 4)
        self._iteration = None if self._fast is None else self._fast.iteration(self)  # no cycle through self

    def step(self, i: int) -> float:
        """Iteration i: observe, command, log in row i, integrate; returns ||e||.

        Raises the law's :class:`~qpvfs.errors.QpvfsError` (e.g. a non-finite command).
        """
        if i == self._capacity:
            self._grow()
        iteration = self._iteration
        return self._step_reference(i) if iteration is None else iteration(i)

    def _step_reference(self, i: int) -> float:
        """:meth:`step` on the numpy reference; the law sees ``seen``: the true features, or
        their measurement under the loop's perturbation."""
        robot, features, log, measure = self.robot, self.features, self.log, self._measure
        cMo = robot.cMo
        features.observe(cMo)
        seen = features if measure is None else measure.features(i)
        J = robot.task_jacobian(seen.interaction())
        e = np.subtract(features.s, features.s_star, out=log["e"][i])
        e_seen = e if measure is None else np.subtract(seen.s, seen.s_star, out=log["e_measured"][i])
        g = None if self.secondary_motion is None else self.secondary_motion()
        start = perf_counter()
        # J, e, h, g come from validated scenario data and finite projections
        context = Context(s=seen.s, q=robot.q) if self._needs_context else None
        cmd = self.law.command_unchecked(J, e_seen, seen.h, g, context)
        log["law_us"][i] = 1e6 * (perf_counter() - start)
        log["qdot"][i], self._projectors[i] = cmd.qdot, cmd.projector
        if g is not None:  # else the rows stay zero
            log["g"][i], log["secondary"][i] = g, cmd.secondary
        log["s"][i], log["h"][i], log["behind"][i] = features.s, seen.h, features.behind
        if measure is not None:
            log["s_measured"][i] = seen.s
        self._cMo[i] = cMo.homogeneous
        if self._joint_space:
            log["v"][i], log["q"][i] = robot.camera_twist(cmd.qdot), robot.q
        log["error_norm"][i] = norm = sqrt(e @ e)
        if measure is None:
            log["qdot_applied"][i] = robot.step(cmd.qdot, self.scenario.dt)
        else:
            log["qdot_sent"][i] = sent = measure.delayed(cmd.qdot)
            log["qdot_applied"][i] = robot.step(sent, self.scenario.dt)
        return norm

    def _grow(self) -> None:
        """Double the log's rows (up to the horizon): a run stopping at its tolerance, or a
        generous horizon, holds memory only for the iterations it ran. One array at a time,
        its views dropped first: the peak is the log and its largest array, grown (about
        1.1 kB per iteration for the free camera and 8 features, 1.4 kB with 7 joints)."""
        self._capacity = min(2 * self._capacity, self.iterations)
        self.log = self._projectors = self._cMo = self._iteration = None
        for name in ("_rows", "_behind", "_derived"):
            old = getattr(self, name)
            setattr(self, name, None)
            new = np.zeros((self._capacity, *old.shape[1:]), dtype=old.dtype)
            new[:len(old)] = old
            setattr(self, name, new)
            del old, new
        self._views()

    def trajectory(self, done: int) -> dict[str, np.ndarray]:
        """The first ``done`` rows of the log, with the time stamps ``t`` (s)."""
        out = {name: array[:done] for name, array in self.log.items()}
        out["t"] = self.scenario.dt * np.arange(done)
        if not self._joint_space:  # the command is the camera twist
            out["v"] = out["qdot"]
        if self._joint_space:
            out["q_lower"], out["q_upper"] = self.robot.model.lowerPositionLimit, self.robot.model.upperPositionLimit
        out["pose"] = np.hstack([self._cMo[:done, :3, 3], _theta_u(self._cMo[:done, :3, :3])])
        # projectors: singular values in [0, 1], an absolute threshold
        out["projector_rank"] = np.linalg.matrix_rank(self._projectors[:done], tol=PROJECTOR_RANK_TOL)
        return out


def log_columns(n: int, k: int, nq: int, measured: bool = False, extra: dict[str, int] | None = None) -> dict[str, slice]:
    """Columns of each quantity in a row of the float log, for n commands, k features and nq
    joint positions (nq = 0: the free camera, no ``v`` nor ``q``), and, if ``measured``,
    the law's ``s_measured`` and ``e_measured`` and the command sent to the robot,
    ``qdot_sent`` (``qdot`` one period late with a delay), then the ``extra`` widths by name;
    ``width`` spans the row. The kernels of :mod:`qpvfs.kernels.loop` write the same columns
    (never measured nor extra)."""
    widths = {"qdot": n, "secondary": n, "g": n, "qdot_applied": n, "e": k, "s": k, "h": k,
              "error_norm": 1, "law_us": 1, **({"v": 6, "q": nq} if nq else {}),
              **({"s_measured": k, "e_measured": k, "qdot_sent": n} if measured else {}), **(extra or {})}
    out, at = {}, 0
    for name, width in widths.items():
        out[name], at = slice(at, at + width), at + width
    out["width"] = slice(0, at)
    return out


class _Measurement:
    """The law's view of the target under a :class:`Perturbation` (checked here, once):
    a :class:`~qpvfs.camera.PointFeatures` of the law's camera, set from the true one's at
    each iteration by :meth:`features`, and the command :meth:`delayed`."""

    def __init__(self, perturbation: Perturbation, scenario: Scenario, truth: PointFeatures, iterations: int, n: int):
        if not isinstance(perturbation, Perturbation):
            raise DomainError(f"perturbation must be a qpvfs.simulate.Perturbation; got {perturbation!r}")
        p, camera = truth.behind.size, scenario.camera
        noise, depth_scale, k = perturbation.pixel_noise, perturbation.depth_scale, perturbation.intrinsics_scale
        if noise is not None:
            noise = as_matrix("perturbation.pixel_noise", noise)
            if noise.shape[0] < iterations or noise.shape[1] != 2 * p:
                raise ShapeError(f"perturbation.pixel_noise must have shape (N, {2 * p}) with N >= {iterations} "
                                 f"(a row per iteration of the horizon, (u, v) per point); got {noise.shape}")
            largest = float(np.abs(noise).max(initial=0.0))
            if largest > MAX_PIXEL_NOISE:
                raise DomainError(f"perturbation.pixel_noise must have entries in [-{MAX_PIXEL_NOISE:g}, "
                                  f"{MAX_PIXEL_NOISE:g}] px (MAX_PIXEL_NOISE); found {largest:g}")
        self.law_camera = camera if k is None else replace(
            camera, **dict(zip(("px", "py", "u0", "v0"), _scales("perturbation.intrinsics_scale", k, 4)
                                * (camera.px, camera.py, camera.u0, camera.v0))))
        self._depth_scale = np.ones(p) if depth_scale is None else _scales("perturbation.depth_scale", depth_scale, p)
        delay = check_count("perturbation.delay", perturbation.delay)
        if delay > 1:
            raise DomainError(f"perturbation.delay must be 0 or 1 (periods); got {delay}")
        self.truth, self._delay, self._pending = truth, delay, np.zeros(n)
        # pixels u = u0 + px x measured as u + noise, read as x' = (u - u0') / px'
        focal, law_focal = np.tile([camera.px, camera.py], p), np.tile([self.law_camera.px, self.law_camera.py], p)
        self._noise = None if noise is None else noise[:iterations] / focal
        self._gain = focal / law_focal
        self._offset = np.tile([camera.u0 - self.law_camera.u0, camera.v0 - self.law_camera.v0], p) / law_focal
        self.seen = PointFeatures(self.law_camera, truth.points, scenario.desired, truth.mode)
        self.seen.set_desired(self._gain * truth.s_star + self._offset, self._depth_scale * truth.depth_star)

    def features(self, i: int) -> PointFeatures:
        """The law's features at iteration i, from the true ones just observed."""
        truth = self.truth
        s = truth.s if self._noise is None else truth.s + self._noise[i]
        self.seen.measure(self._gain * s + self._offset, self._depth_scale * truth.depth, truth.behind)
        return self.seen

    def delayed(self, qdot: np.ndarray) -> np.ndarray:
        """The command to apply now, given the law's ``qdot`` of this iteration."""
        if not self._delay:
            return qdot
        out, self._pending = self._pending, qdot.copy()
        return out


def _scales(name: str, value, size: int) -> np.ndarray:
    """``size`` factors in :data:`SCALE_RANGE`."""
    scale = as_vector(name, value, size)
    lo, hi = SCALE_RANGE
    if not np.all((scale >= lo) & (scale <= hi)):
        raise DomainError(f"{name} must hold factors in [{lo:g}, {hi:g}]; got {scale.tolist()}")
    return scale


class _Kernels:
    """The compiled iteration: the kernels' constant and work vector, the views of it the law
    reads (J, e, h, s), and :meth:`iteration`; for a free camera or a :meth:`supports`-ed arm."""

    def __init__(self, loop: ClosedLoop):
        from qpvfs.kernels import loop as kernels

        self.kernels, robot, features = kernels, loop.robot, loop.features
        p, n = features.behind.size, robot.dof
        self.buffers = kernels.buffers(features, n, robot.wMo.homogeneous if robot.joint_space else None)
        self.s, self.h, self.e, self.J = kernels.work_views(self.buffers, p, n, robot.joint_space)

    @staticmethod
    def supports(robot, features) -> bool:
        """The free camera, or an :class:`~qpvfs.robots.Arm` whose joints all integrate as
        q + dq (revolute and prismatic joints of one axis); point features."""
        if type(features) is not PointFeatures:
            return False
        if type(robot) is FreeCamera:
            return True
        return type(robot) is Arm and robot.euclidean_joints

    def iteration(self, loop: ClosedLoop) -> Callable[[int], float]:
        """:meth:`ClosedLoop.step` without the log's growth, on the loop's current log arrays
        (made again when they grow): everything it reads is bound here, once."""
        kernels, robot, buffers, J, e, h, s = self.kernels, loop.robot, self.buffers, self.J, self.e, self.h, self.s
        rows, behind, derived, dt = loop._rows, loop._behind, loop._derived, loop.scenario.dt
        law, motion, needs_context = loop.law, loop.secondary_motion, loop._needs_context
        into = law.command_into if isinstance(law, Law) else None
        n = robot.dof
        out = np.empty(n), np.empty((n, n)), np.empty(n)  # the kernel's qdot, projector, secondary

        def command(g, q):
            """(qdot, projector, secondary) at (J, e, h, g): the law's kernel into ``out`` (read
            by ``advance`` before the next call), else its command (which raises its errors)."""
            if into is not None and into(J, e, h, g, out[0], out[2], out[1]):
                return out
            cmd = law.command_unchecked(J, e, h, g, Context(s=s, q=q) if needs_context else None)
            return cmd.qdot, cmd.projector, cmd.secondary

        if robot.joint_space:
            observe, advance, update = kernels.observe_arm, kernels.advance_arm, robot.update_kinematics
            placement = robot.data.oMf[robot.frame]  # live views of Pinocchio's frame placement
            oR, ot = placement.rotation, placement.translation
            limits = robot.limits

            def iteration(i: int) -> float:
                norm = observe(i, rows, behind, derived, buffers, oR, ot, robot.cJc)
                g = None if motion is None else motion()
                start = perf_counter()
                qdot, projector, secondary = command(g, robot.q)
                law_us = 1e6 * (perf_counter() - start)
                advance(i, rows, derived, qdot, projector, g, None if g is None else secondary,
                        law_us, dt, robot.cJc, robot.q, limits)
                update()
                return norm
        else:
            observe, advance, pose = kernels.observe, kernels.advance, robot.pose

            def iteration(i: int) -> float:
                norm = observe(i, rows, behind, derived, buffers, pose)
                g = None if motion is None else motion()
                start = perf_counter()
                qdot, projector, secondary = command(g, None)
                law_us = 1e6 * (perf_counter() - start)
                advance(i, rows, derived, qdot, projector, g, None if g is None else secondary, law_us, dt, pose)
                return norm
        return iteration


class StackLoop(ClosedLoop):
    """One stack run of a scenario with ``[[levels]]``: at t = i dt (s), observe the target,
    form the camera task's J = L cJc, read every level's rows (J, e, h) from its task kind
    and its activation from its schedule (:mod:`qpvfs.scenario.levels`), ask the run's stack
    for qdot (the scenario's g at the bottom), log, integrate. The numpy iteration: the
    compiled kernels run single-task loops only."""

    compiled_step = False

    def __init__(self, scenario: Scenario, run: RunSpec, iterations: int | None = None,
                 perturbation: Perturbation | None = None):
        if perturbation is not None:
            raise DomainError(f"scenario {scenario.name!r} is a stack of tasks: its runs take no perturbation "
                              f"(Monte-Carlo sweeps run single-task scenarios); got {perturbation!r}")
        self.specs = scenario.stack_levels(run)
        super().__init__(scenario, run, iterations)
        self.tasks = [make_task(spec, self.robot, self.features) for spec in self.specs]
        self._hard = hard_rows(run.constraints, self.robot, scenario.dt)
        camera = next((task for task in self.tasks if task.spec.kind == "image_points"), None)
        self._camera_rows = slice(None) if camera is None else camera.feature_rows
        self._rule_sources = [None if spec.schedule.kind != "rule" else
                              next(j for j, other in enumerate(self.specs) if other.name == spec.schedule.level)
                              for spec in self.specs]

    def _reads_context(self) -> bool:
        return bool(self.run.constraints)

    def _task_size(self) -> int:
        """The camera task's rows: its level's points (every point without one)."""
        camera = next((spec for spec in self.specs if spec.kind == "image_points"), None)
        points = None if camera is None else camera.params.get("points")
        return self.features.s.size if points is None else 2 * len(points)

    def _extra_columns(self) -> dict[str, int]:
        """e_X, h_X (k_X) and activation_X (1) of every level X, then ``weights`` (K)."""
        robot, features = self.robot, self.features
        camera_J = np.zeros((features.s.size, robot.dof))
        widths, total = {}, 0
        for spec in self.specs:
            k = make_task(spec, robot, features).rows(camera_J)[1].size
            widths.update({f"e_{spec.name}": k, f"h_{spec.name}": k, f"activation_{spec.name}": 1})
            total += k
        return {**widths, "weights": total}

    def _activations(self, i: int, rows: list[tuple]) -> list[float]:
        """Every level's activation at iteration i, given the levels' rows at i."""
        t, dt, out = i * self.scenario.dt, self.scenario.dt, []
        for j, spec in enumerate(self.specs):
            schedule, source = spec.schedule, self._rule_sources[j]
            if source is None:
                out.append(schedule.value(t))
                continue
            _, e, h = rows[source]
            holds = (sqrt(float(h @ (e * e))) < schedule.threshold) == schedule.below
            previous = schedule.initial if i == 0 else float(self.log[f"activation_{spec.name}"][i - 1, 0])
            out.append(previous if i == 0 else schedule.follow(previous, holds, dt))
        return out

    def _step_reference(self, i: int) -> float:
        robot, features, log = self.robot, self.features, self.log
        cMo = robot.cMo
        features.observe(cMo)
        camera_J = robot.task_jacobian(features.interaction())
        rows = [task.rows(camera_J) for task in self.tasks]
        activations = self._activations(i, rows)
        levels, weights, at = [], log["weights"][i], 0
        for j, (spec, (J, e, h), a) in enumerate(zip(self.specs, rows, activations)):
            name = spec.name
            log[f"e_{name}"][i], log[f"h_{name}"][i], log[f"activation_{name}"][i] = e, h, a
            weights[at:at + e.size] = a * h
            at += e.size
            levels.append(Level(J, e, h, a, spec.gain, self._hard if j == 0 else ()))
        g = None if self.secondary_motion is None else self.secondary_motion()
        context = Context(s=features.s, q=robot.q) if self._needs_context else None
        start = perf_counter()
        cmd = self.law.command_unchecked(levels, g, context)
        log["law_us"][i] = 1e6 * (perf_counter() - start)
        rows = self._camera_rows
        log["e"][i] = e = (features.s - features.s_star)[rows]
        log["qdot"][i], self._projectors[i] = cmd.qdot, cmd.projector
        if g is not None:
            log["g"][i], log["secondary"][i] = g, cmd.secondary
        log["s"][i], log["h"][i], log["behind"][i] = features.s[rows], features.h[rows], features.behind
        self._cMo[i] = cMo.homogeneous
        if self._joint_space:
            log["v"][i], log["q"][i] = robot.camera_twist(cmd.qdot), robot.q
        log["error_norm"][i] = norm = sqrt(e @ e)
        log["qdot_applied"][i] = robot.step(cmd.qdot, self.scenario.dt)
        return norm

    def trajectory(self, done: int) -> dict[str, np.ndarray]:
        out = super().trajectory(done)
        out["level_names"] = np.array([spec.name for spec in self.specs])
        out["level_kinds"] = np.array([spec.kind for spec in self.specs])
        for spec in self.specs:
            out[f"activation_{spec.name}"] = out[f"activation_{spec.name}"][:, 0]
        return out


def _theta_u(R: np.ndarray) -> np.ndarray:
    """theta-u vectors (N, 3) of rotation matrices (N, 3, 3), rad, as ``pinocchio.log3``."""
    return np.array([pin.log3(r) for r in R]).reshape(-1, 3)


def make_loop(scenario: Scenario, run: RunSpec, iterations: int | None = None,
              perturbation: Perturbation | None = None) -> ClosedLoop:
    """The closed loop of ``run``: a :class:`StackLoop` for a scenario with
    ``[[levels]]``, else a :class:`ClosedLoop`."""
    if scenario.levels:
        return StackLoop(scenario, run, iterations, perturbation)
    return ClosedLoop(scenario, run, iterations, perturbation)


def simulate(scenario: Scenario, run: RunSpec, iterations: int | None = None, on_step=None,
             perturbation: Perturbation | None = None) -> RunResult:
    """Run the closed loop of ``scenario`` with the law of ``run``.

    A run that fails mid-way (a :class:`~qpvfs.errors.QpvfsError` from the law or its
    solver, or a non-finite error) ends with status "diverged" and the reason in
    ``message``; the trajectory holds the iterations done. Invalid ``scenario``, ``run`` or
    ``iterations`` raise before the first iteration.

    Parameters
    ----------
    iterations : int, optional
        Horizon; default the scenario's ``control.iterations``.
    on_step : callable(done), optional
        Called every 100 iterations and at the end with the iterations done (progress).
    perturbation : Perturbation, optional
        What the law sees and when its command applies; the status is the true task's.
    """
    loop = make_loop(scenario, run, iterations, perturbation)
    status, message, done = "max_iterations", "", 0
    for i in range(loop.iterations):
        try:
            norm = loop.step(i)
        except QpvfsError as err:  # the law or its solver failed (SolverError, a non-finite command...)
            status, message = "diverged", f"iteration {i}: {err}"
            break
        done = i + 1
        if not isfinite(norm):
            status, message = "diverged", f"iteration {i}: the task error is not finite (||e|| = {norm})"
            break
        if on_step is not None and done % 100 == 0:
            on_step(done)
        status = "converged" if norm <= scenario.tolerance else "max_iterations"
        if status == "converged" and scenario.stop_at_tolerance:
            break
    if on_step is not None:
        on_step(done)
    last = loop.log["e"][max(done - 1, 0)]  # a law failing at iteration 0 has seen e_0
    final = float(np.hypot.reduce(last))  # no overflow at huge errors
    return RunResult(run.label, run.law, status, done, final, message, loop.trajectory(done))


def run_scenario(scenario: Scenario, out_dir=None, labels=None, iterations=None, on_step=None) -> list[RunResult]:
    """Every run of ``scenario`` (or those whose label or law is in ``labels``).

    Trajectories go to ``out_dir/<label>.npz`` when ``out_dir`` is given (checked writable
    before the first run). ``on_step(label, done)`` reports progress.
    """
    runs = scenario.select(labels)
    if out_dir is not None:
        out_dir = out_folder(out_dir)
    results = []
    for run in runs:
        step = None if on_step is None else (lambda done, label=run.label: on_step(label, done))
        result = simulate(scenario, run, iterations, step)
        if out_dir is not None:
            save_trajectory(result, run, scenario.dt, out_dir)
        results.append(result)
    return results

