"""Cost of one closed-loop iteration and of its law on the same inputs, and the loop's
speed target."""

from __future__ import annotations

from qpvfs.scenario import load_scenario
from qpvfs.simulate import ClosedLoop
from qpvfs.timing import time_call

__all__ = ["BENCH_CASES", "closed_loop_bench", "closed_loop_targets"]

#: (what, bundled scenario, run label) timed by :func:`closed_loop_bench`.
BENCH_CASES = (
    ("free camera, 4 points", "seed003_case1", "classical"),
    ("free camera, 4 points, g", "seed003_case2", "large_projection"),
    ("7-DOF arm, 4 points", "seed003_case1_arm7", "classical"),
)


def closed_loop_bench() -> list[dict]:
    """Median cost of one closed-loop iteration (features, activation, interaction matrix,
    law, integration, log) and of its law on the same inputs, in µs.

    Three rows per case of :data:`BENCH_CASES` ``{"name", "median_us", "p95_us", "n_calls"}``:
    the iteration, the law as the loop calls it (``command_unchecked``) and the law through
    its public ``command`` (with the input checks). The loop runs on along the servo while
    it is timed.
    """
    rows = []
    for what, name, label in BENCH_CASES:
        scenario = load_scenario(name)
        loop = ClosedLoop(scenario, scenario.run(label), iterations=1)
        rows.append({"name": f"closed loop {label}, {what}", **time_call(lambda loop=loop: loop.step(0))})
        features = loop.features
        features.observe(loop.robot.cMo)
        args = (loop.robot.task_jacobian(features.interaction()).copy(), features.s - features.s_star,
                features.h.copy(), None if loop.secondary_motion is None else loop.secondary_motion())
        for how, command in (("in the loop", loop.law.command_unchecked), ("with input checks", loop.law.command)):
            rows.append({"name": f"law {label} {how}, {what}", **time_call(lambda c=command, a=args: c(*a))})
    return rows


def closed_loop_targets(rows: list[dict]) -> list[dict]:
    """The loop's target: one free-camera 4-point ``classical`` iteration under 40 µs (median)."""
    what, _, label = BENCH_CASES[0]
    median = {row["name"]: row["median_us"] for row in rows}[f"closed loop {label}, {what}"]
    return [{"target": f"one closed-loop iteration, {what}, {label} < 40 µs",
             "median_us": median, "met": median < 40.0}]
