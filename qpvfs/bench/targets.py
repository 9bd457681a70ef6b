"""The speed targets of ``qpvfs bench`` (issue 11) and their check against a run's rows.

Every target is a ratio of medians from one run: a row's ``ratio`` to the calibration
(``numpy.linalg.svd`` of an 8x6 matrix, timed interleaved with it), or the quotient of two
rows' ratios (a speed-up: each row against its own interleaved calibration, so the drift
of the machine between the two rows cancels). The first-call target is in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TARGETS", "Target", "check_targets", "missed"]


@dataclass(frozen=True)
class Target:
    """``row``'s ``key`` (over ``over``'s ratio when given) <= ``bound`` (>= when
    ``at_least``); a ``stretch`` goal is reported but not checked by ``--check``."""

    label: str
    row: str
    bound: float
    over: str | None = None
    at_least: bool = False
    stretch: bool = False
    key: str = "ratio"
    unit: str = "x svd"


_LOOP, _ARM, _G, _B2 = ("free camera, 4 points", "7-DOF arm, 4 points, posture g",
                        "free camera, 4 points, g", "free camera, 4 points, b = 2")
TARGETS = (
    Target("closed-loop iteration, free camera, 4 points, classical", f"closed loop classical, {_LOOP}", 0.7),
    Target("  stretch goal (2x a compiled servo)", f"closed loop classical, {_LOOP}", 0.35, stretch=True),
    Target("closed-loop iteration, large_projection", f"closed loop large_projection, {_G}", 0.8),
    Target("closed-loop iteration, continuous (43), b = 2", f"closed loop continuous, {_B2}", 1.0),
    Target("closed-loop iteration, 7-DOF arm, classical + posture", f"closed loop classical, {_ARM}", 1.2),
    Target("law classical as the loop calls it (k=8, n=6)", f"law classical in the loop, {_LOOP}", 0.35),
    Target("law continuous as the loop calls it (k=8, b=2)", f"law continuous in the loop, {_B2}", 0.5),
    Target("law classical, public call with input checks", f"law classical with input checks, {_LOOP}", 0.6),
    Target("QP: wls classical on proxsuite (k=8, n=6)", "law wls classical proxsuite", 1.0),
    Target("QP: two-level hqp classical on proxsuite (task, then g; n=7)", "law hqp classical proxsuite", 1.6),
    Target("QP: persistent proxsuite vs qpsolvers:proxqp, wls classical", "law wls classical qpsolvers:proxqp",
           2.0, over="law wls classical proxsuite", at_least=True, unit="x faster"),
    Target("continuous_inverse (k=8, b=2) vs numpy.linalg.pinv", "continuous_inverse", 5.0,
           over="numpy.linalg.pinv", unit="x pinv"),
    Target("continuous_inverse (k=8, b=2) vs the reference (Algorithms 1-2)", "continuous_inverse_reference",
           100.0, over="continuous_inverse", at_least=True, unit="x faster"),
    Target("first call: import qpvfs + kernels loaded, warm cache", "first call, warm cache", 2.0,
           key="total_s", unit="s"),
)
"""The targets, in the order they print."""


def check_targets(rows: list[dict], targets=TARGETS) -> list[dict]:
    """One check per target: ``{"target", "value", "bound", "unit", "at_least", "stretch",
    "met"}``; a target whose rows were not measured (a backend not installed) has value
    None and is missed."""
    by_name = {row["name"]: row for row in rows}
    checks = []
    for t in targets:
        value = None
        if t.row in by_name and (t.over is None or t.over in by_name):
            value = by_name[t.row][t.key] / (1.0 if t.over is None else by_name[t.over]["ratio"])
        met = value is not None and (value >= t.bound if t.at_least else value <= t.bound)
        checks.append({"target": t.label, "value": value, "bound": t.bound, "unit": t.unit,
                       "at_least": t.at_least, "stretch": t.stretch, "met": met})
    return checks


def missed(checks: list[dict]) -> list[dict]:
    """The checks that fail ``qpvfs bench --check``: missed, stretch goals aside."""
    return [c for c in checks if not c["met"] and not c["stretch"]]
