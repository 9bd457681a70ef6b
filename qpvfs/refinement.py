"""dt refinement: is a peak at an event a jump of the command or a steep but continuous turn?

A peak acceleration max ||Δq̇|| / dt measured at one dt cannot tell: a law whose command
jumps by ||Δq̇|| = J at an event peaks at J / dt, which grows without bound as dt shrinks,
while a continuous command's peak converges to its largest ||q̈||. :func:`refine` re-runs a
comparison at dt / f for each factor f (the same physical horizon: iterations x f, the
event window x f iterations; gains are in 1/s and schedules in s, so nothing else moves)
and :func:`verdict` reads each run's peak at its events against f: the least-squares
slope of log(peak) on log(f) is 1 for a jump (its size peak x dt converges) and 0 for a
continuous command. A slope of at least :data:`JUMP_SLOPE` is a ``jump``, at most
:data:`CONTINUOUS_SLOPE` ``continuous``, in between ``undecided``; a run without an event
(or whose event peak is 0) has ``no event``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from qpvfs.comparison import Comparison, run_comparison, run_metrics
from qpvfs.errors import DomainError

__all__ = ["CONTINUOUS_SLOPE", "FACTORS", "JUMP_SLOPE", "Refined", "refine", "refined_comparison", "slope",
           "verdict", "verdicts"]

#: the default refinement factors: dt, dt/2, dt/4
FACTORS = (1, 2, 4)
#: slope of log(event peak) on log(1/dt) from which a run's events are jumps (1: a jump)
JUMP_SLOPE = 0.75
#: slope up to which they are continuous (0: a converged peak)
CONTINUOUS_SLOPE = 0.25


@dataclass(frozen=True)
class Refined:
    """One run at one refinement: ``factor`` f, ``dt`` (s), ``status`` of the closed loop,
    the largest acceleration peak at its events (``event_peak_acceleration``, max ||Δq̇|| /
    dt over the widened buffer transits, in the robot's units per s) and the jump there
    (``event_max_jump`` = that peak x dt, ||Δq̇|| in the robot's units), ``events``."""

    run: str
    factor: int
    dt: float
    status: str
    events: int
    event_peak_acceleration: float
    event_max_jump: float


def refined_comparison(comparison: Comparison, factor: int) -> Comparison:
    """``comparison`` at dt / ``factor``, over the same physical horizon and event window."""
    if not (isinstance(factor, int) and not isinstance(factor, bool) and factor >= 1):
        raise DomainError(f"factor must be an integer >= 1; got {factor!r}")
    scenario = comparison.scenario
    fine = replace(scenario, dt=scenario.dt / factor, iterations=scenario.iterations * factor)
    return replace(comparison, scenario=fine, window=comparison.window * factor,
                   iterations=None if comparison.iterations is None else comparison.iterations * factor)


def refine(comparison: Comparison, factors=FACTORS, on_run=None) -> list[Refined]:
    """Every run of ``comparison`` at each of ``factors`` (distinct integers >= 1, at least
    two); ``on_run(factor, label)`` is called before each run."""
    factors = _checked(factors)
    rows = []
    for factor in factors:
        fine = refined_comparison(comparison, factor)
        results = run_comparison(fine, None if on_run is None else lambda label, f=factor: on_run(f, label))
        for result in results:
            continuity = run_metrics(fine, result)["continuity"]
            peak = continuity["event_peak_acceleration"]
            rows.append(Refined(result.label, factor, fine.scenario.dt, result.status, continuity["events"],
                                peak, peak * fine.scenario.dt))
    return rows


def slope(factors, peaks) -> float | None:
    """The least-squares slope of log(peak) on log(factor) (None if a peak is 0)."""
    peaks = np.asarray(peaks, dtype=float)
    if not np.all(peaks > 0.0):
        return None
    return float(np.polyfit(np.log(np.asarray(factors, dtype=float)), np.log(peaks), 1)[0])


def verdict(rows: list[Refined]) -> tuple[str, float | None]:
    """(``jump``, ``continuous``, ``undecided`` or ``no event``, the slope) of one run's
    refinements (module docstring)."""
    if any(row.events == 0 for row in rows):
        return "no event", None
    fitted = slope([row.factor for row in rows], [row.event_peak_acceleration for row in rows])
    if fitted is None:
        return "no event", None
    if fitted >= JUMP_SLOPE:
        return "jump", fitted
    return ("continuous" if fitted <= CONTINUOUS_SLOPE else "undecided"), fitted


def verdicts(rows: list[Refined]) -> dict[str, tuple[str, float | None]]:
    """Each run's :func:`verdict`, by label in the order of ``rows``."""
    return {label: verdict([row for row in rows if row.run == label]) for label in dict.fromkeys(r.run for r in rows)}


def _checked(factors) -> tuple[int, ...]:
    ok = (isinstance(factors, (list, tuple)) and len(factors) >= 2
          and all(isinstance(f, int) and not isinstance(f, bool) and f >= 1 for f in factors)
          and len(set(factors)) == len(factors))
    if not ok:
        raise DomainError(f"factors must be at least two distinct integers >= 1 (e.g. 1, 2, 4); got {factors!r}")
    return tuple(sorted(factors))
