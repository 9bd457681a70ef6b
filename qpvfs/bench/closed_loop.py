"""Cost of one closed-loop iteration and of its law on the same inputs.

Every case is timed from its initial state: before each batch of iterations the robot goes
back to its initial pose (untimed), so a batch replays the first iterations of the servo
and the buffer rows of the ``continuous`` case stay in the buffer.
"""

from __future__ import annotations

import numpy as np

from qpvfs.scenario import Scenario, load_scenario
from qpvfs.simulate import ClosedLoop
from qpvfs.timing import time_call

__all__ = ["BENCH_CASES", "CAMERA", "buffer_case", "closed_loop_bench", "free_camera_scenario", "law_inputs",
           "loop_row", "start"]

#: The camera of seed 003's Case 1 (pixels): 640x480, focal length 800 px, 20 px buffer.
CAMERA = {"px": 800.0, "py": 800.0, "u0": 320.0, "v0": 240.0, "width": 640.0, "height": 480.0,
          "buffer_px": 20.0}


def free_camera_scenario(points, desired, initial, runs, interaction: str = "current") -> Scenario:
    """A free-camera scenario of seed 003's camera: target ``points`` (m, object frame),
    ``desired`` and ``initial`` object poses in the camera frame (t m, theta-u rad),
    ``runs`` as in a scenario file's ``[[runs]]`` (dicts)."""
    return load_scenario({
        "robot": {"kind": "free_camera"}, "camera": CAMERA, "target": {"points": np.asarray(points).tolist()},
        "poses": {"rotation_unit": "rad", "initial": list(initial), "desired": list(desired)},
        "control": {"interaction": interaction, "dt": 0.04, "iterations": 1500, "stop_at_tolerance": False},
        "runs": list(runs),
    })


def buffer_case() -> Scenario:
    """Four points, the second one held in the image's right buffer (48) throughout (its x
    goes from 0.380 to 0.3875, the buffer being 0.375 < x < 0.4): two buffer rows, b = 2;
    law (43) ``continuous``."""
    points = [[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.05, 0.1, 0.0], [-0.1, 0.1, 0.0]]
    return free_camera_scenario(points, [0.09375, 0.0, 0.5, 0, 0, 0], [0.09, 0.01, 0.5, 0, 0, 0],
                                [{"label": "continuous", "law": "continuous", "params": {"gain": 0.5}}])


#: (what, scenario: a bundled name or a builder, run label) timed by :func:`closed_loop_bench`.
BENCH_CASES = (
    ("free camera, 4 points", "seed003_case1", "classical"),
    ("free camera, 4 points, g", "seed003_case2", "large_projection"),
    ("free camera, 4 points, b = 2", buffer_case, "continuous"),
    ("7-DOF arm, 4 points, posture g", "seed003_case2_arm7_posture", "classical"),
)


def start(loop: ClosedLoop) -> None:
    """The loop back to its initial state (the law's solver objects keep their warm start)."""
    loop.robot.reset()


def law_inputs(loop: ClosedLoop) -> tuple:
    """(J, e, h, g) of the loop's first iteration, copied: what the loop passes its law."""
    start(loop)
    features = loop.features
    features.observe(loop.robot.cMo)
    g = None if loop.secondary_motion is None else loop.secondary_motion()
    return (loop.robot.task_jacobian(features.interaction()).copy(), features.s - features.s_star,
            features.h.copy(), g)


def loop_row(name: str, loop: ClosedLoop, **timing) -> dict:
    """The timing of one iteration of ``loop``, replaying its first iterations."""
    return {"name": name, **time_call(lambda: loop.step(0), setup=lambda: start(loop), **timing)}


def closed_loop_bench() -> list[dict]:
    """Three rows per case of :data:`BENCH_CASES`: one closed-loop iteration (observe,
    activation, interaction matrix, law, log, integrate), the law on trusted inputs
    (``command_unchecked``: the compiled loop calls ``command_into``, the same kernel on its
    own buffers) and the law's public ``command`` (with the input checks), on the inputs of
    the first iteration."""
    rows = []
    for what, source, label in BENCH_CASES:
        scenario = load_scenario(source) if isinstance(source, str) else source()
        loop = ClosedLoop(scenario, scenario.run(label), iterations=1)
        rows.append(loop_row(f"closed loop {label}, {what}", loop))
        J, e, h, g = law_inputs(loop)
        law = loop.law
        rows.append({"name": f"law {label} in the loop, {what}",
                     **time_call(lambda: law.command_unchecked(J, e, h, g))})
        rows.append({"name": f"law {label} with input checks, {what}", **time_call(lambda: law.command(J, e, h, g))})
    return rows
