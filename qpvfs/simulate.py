"""The closed loop: features -> activation -> interaction matrix -> law -> integration.

One iteration i at time t_i = i dt (s): observe the target at the current pose, form
e = s - s*, h (eq. (48)), J = L cVe eJe, ask the law for qdot (with the secondary motion
g), log, integrate qdot over dt. A trajectory file ``DIR/<label>.npz`` holds, one row per
iteration:

- ``t`` (N,) s; ``qdot`` (N, n) the command; ``secondary`` (N, n) its part due to g;
- ``e``, ``s``, ``h`` (N, k); ``error_norm`` (N,); ``behind`` (N, p) bool, points at or
  behind the camera plane;
- ``v`` (N, 6) camera twist in the camera frame (m/s, rad/s);
- ``pose`` (N, 6) object pose in the camera frame (t m, theta-u rad); ``q`` (N, nq) joint
  positions (rad), arms only;
- ``label``, ``law``, ``params`` (JSON), ``status``, ``dt``: the run's metadata.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pinocchio as pin

from qpvfs.errors import QpvfsError, ScenarioError
from qpvfs.laws import get_law
from qpvfs.robots import Arm, FreeCamera
from qpvfs.scenario import RunSpec, Scenario, SecondarySpec

__all__ = ["RunResult", "run_scenario", "save_trajectory", "simulate"]


@dataclass
class RunResult:
    """Outcome of one run: ``status`` is "converged", "max_iterations" or "diverged"."""

    label: str
    law: str
    status: str
    iterations: int
    final_error: float
    message: str = ""
    trajectory: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    path: Path | None = None

    @property
    def converged(self) -> bool:
        """True when ||e|| reached the scenario's tolerance."""
        return self.status == "converged"


def _secondary_motion(spec: SecondarySpec | None, robot) -> Callable[[], np.ndarray] | None:
    """g as a function of the robot state, or None without a secondary task."""
    if spec is None:
        return None
    if spec.kind == "twist":
        twist = np.array(spec.g)
        return (lambda: twist) if isinstance(robot, FreeCamera) else (lambda: robot.twist_to_command(twist))
    if not isinstance(robot, Arm):
        raise ScenarioError(f"secondary.kind {spec.kind!r} needs an arm; the robot is a free camera")
    if spec.kind == "joint":
        g = np.array(spec.g)
        if g.size != robot.dof:
            raise ScenarioError(f"key 'secondary.g': expected {robot.dof} joint velocities; found {spec.g!r}")
        return lambda: g
    model = robot.model
    q_ref = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit) if spec.q_ref is None else np.array(spec.q_ref)
    if q_ref.size != model.nq:
        raise ScenarioError(f"key 'secondary.q_ref': expected {model.nq} joint positions; found {spec.q_ref!r}")
    return lambda: -spec.gain * (robot.q - q_ref)


def _allocate(N: int, k: int, n: int, p: int, nq: int | None) -> dict[str, np.ndarray]:
    log = {
        "qdot": np.zeros((N, n)), "secondary": np.zeros((N, n)), "v": np.zeros((N, 6)),
        "e": np.zeros((N, k)), "s": np.zeros((N, k)), "h": np.zeros((N, k)),
        "error_norm": np.zeros(N), "behind": np.zeros((N, p), dtype=bool), "pose": np.zeros((N, 6)),
    }
    if nq is not None:
        log["q"] = np.zeros((N, nq))
    return log


def simulate(scenario: Scenario, run: RunSpec, iterations: int | None = None, on_step=None) -> RunResult:
    """Run the closed loop of ``scenario`` with the law of ``run``.

    Parameters
    ----------
    iterations : int, optional
        Horizon; default the scenario's ``control.iterations``.
    on_step : callable(i), optional
        Called every 100 iterations with the iteration index (progress display).
    """
    robot = scenario.build_robot()
    features = scenario.features()
    law = get_law(run.law, **run.params)
    g_of = _secondary_motion(scenario.secondary, robot)
    N = scenario.iterations if iterations is None else int(iterations)
    k, p = features.s.size, features.behind.size
    log = _allocate(N, k, robot.dof, p, robot.model.nq if isinstance(robot, Arm) else None)
    qdot_log, sec_log, v_log, e_log = log["qdot"], log["secondary"], log["v"], log["e"]
    s_log, h_log, norm_log, behind_log, pose_log = log["s"], log["h"], log["error_norm"], log["behind"], log["pose"]
    q_log = log.get("q")
    s_star, dt, tol = features.s_star, scenario.dt, scenario.tolerance
    status, message, done = "max_iterations", "", 0
    for i in range(N):
        cMo = robot.cMo
        features.observe(cMo)
        J = robot.task_jacobian(features.interaction())
        e = np.subtract(features.s, s_star, out=e_log[i])
        try:
            cmd = law.command(J, e, features.h, None if g_of is None else g_of())
        except QpvfsError as err:
            status, message = "diverged", f"iteration {i}: {err}"
            break
        s_log[i], h_log[i], behind_log[i] = features.s, features.h, features.behind
        qdot_log[i], sec_log[i], v_log[i] = cmd.qdot, cmd.secondary, robot.camera_twist(cmd.qdot)
        pose_log[i, :3], pose_log[i, 3:] = cMo.translation, pin.log3(cMo.rotation)
        if q_log is not None:
            q_log[i] = robot.q
        norm_log[i] = norm = float(np.sqrt(e @ e))
        done = i + 1
        if on_step is not None and i % 100 == 0:
            on_step(i)
        if norm <= tol:
            status = "converged"
            if scenario.stop_at_tolerance:
                break
        else:
            status = "max_iterations"
        robot.step(cmd.qdot, dt)
    trajectory = {name: array[:done] for name, array in log.items()}
    trajectory["t"] = dt * np.arange(done)
    final = float(norm_log[done - 1]) if done else float("nan")
    return RunResult(run.label, run.law, status, done, final, message, trajectory)


def save_trajectory(result: RunResult, run: RunSpec, dt: float, out_dir) -> Path:
    """Write ``out_dir/<label>.npz`` (arrays and metadata) and return its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{result.label}.npz"
    np.savez(
        path, **result.trajectory, label=result.label, law=result.law, params=json.dumps(run.params),
        status=result.status, dt=dt,
    )
    result.path = path
    return path


def run_scenario(scenario: Scenario, out_dir=None, labels=None, iterations=None, on_step=None) -> list[RunResult]:
    """Every run of ``scenario`` (or those whose label or law is in ``labels``).

    Trajectories go to ``out_dir/<label>.npz`` when ``out_dir`` is given. ``on_step(label,
    i)`` reports progress.
    """
    runs = [r for r in scenario.runs if labels is None or r.label in labels or r.law in labels]
    if labels is not None and not runs:
        raise ScenarioError(f"scenario {scenario.name!r} has no run named {list(labels)}; "
                            f"runs: {[r.label for r in scenario.runs]}")
    results = []
    for run in runs:
        step = None if on_step is None else (lambda i, label=run.label: on_step(label, i))
        result = simulate(scenario, run, iterations, step)
        if out_dir is not None:
            save_trajectory(result, run, scenario.dt, out_dir)
        results.append(result)
    return results
