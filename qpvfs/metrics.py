"""Metrics computed from a trajectory (the arrays of a ``DIR/<label>.npz`` file).

Three axes, each a small function of the logged arrays:

- continuity: :func:`continuity` (largest command jump, acceleration peak overall and over
  each buffer transit bounded by :func:`run_events`), :func:`chattering`; on a stack run,
  :func:`event_peaks` (each insertion and removal of a level or of a row, its peak);
- convergence: :func:`convergence`;
- secondary-task freedom: :func:`secondary_freedom`;
- the robot's limits: :func:`saturation` (iterations where the applied velocity is not the
  command);
- cost: :func:`cost`.

Each metric is registered once in :data:`METRICS` (:func:`register_metric`) with its
function, the values it reports (their report columns and regression tolerances):
:func:`summarize` gathers the reproducible ones of one trajectory into a JSON-ready dict
and :func:`timings` the others (machine-dependent: a report's ``timings.json``), the
report's metrics table takes its columns from :func:`metric_columns`, the regression
tests their tolerances from :func:`tolerances`.
Arrays used: ``t`` (N,) s, ``qdot`` and ``qdot_applied`` (N, n), ``e`` and ``h`` (N, k),
``secondary`` and ``g`` (N, n), ``projector_rank`` (N,), ``law_us`` (N,) µs; a missing
optional array skips its metric (a missing ``qdot_applied`` means the command was applied).
A stack run (:mod:`qpvfs.hierarchy`) adds ``weights`` (N, K), its rows' weights, whose
events replace those of ``h``, and its levels' arrays (:func:`stack_levels`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from qpvfs.errors import DomainError, ShapeError
from qpvfs.trajectory import load_trajectory  # noqa: F401 (re-exported)

__all__ = [
    "CHATTER_STEP",
    "METRICS",
    "REALISED_THRESHOLD",
    "Column",
    "Metric",
    "StackLevel",
    "Tolerance",
    "Value",
    "activation_events",
    "chattering",
    "continuity",
    "convergence",
    "cost",
    "event_peaks",
    "load_trajectory",
    "metric_columns",
    "register_metric",
    "run_events",
    "saturation",
    "secondary_freedom",
    "stack_levels",
    "summarize",
    "timings",
    "tolerances",
]

#: ||part of qdot due to g|| / ||g|| above which the secondary task counts as realised.
REALISED_THRESHOLD = 0.5
#: Steps |Δq̇_j| at most this fraction of the run's largest |q̇| component make no chattering reversal.
CHATTER_STEP = 1e-2


def _dt(traj: Mapping[str, np.ndarray]) -> float:
    t = np.asarray(traj["t"], dtype=float)
    return float(np.median(np.diff(t))) if t.size > 1 else float(traj.get("dt", 1.0))


#: An event's kind -> its test on (value before, value after); the first two begin or end
#: an insertion, the last two a removal.
_KINDS = {
    "leaves 0": lambda a, b: (a == 0.0) & (b > 0.0),
    "reaches 1": lambda a, b: (a < 1.0) & (b == 1.0),
    "leaves 1": lambda a, b: (a == 1.0) & (b < 1.0),
    "reaches 0": lambda a, b: (a > 0.0) & (b == 0.0),
}


def activation_events(h: np.ndarray) -> list[dict]:
    """Iterations where a row's h leaves 0, reaches 1, leaves 1 or reaches 0.

    Rows with identical activation columns (the two rows of an image point) give one
    event; ``row`` is the first of them.
    """
    h = np.asarray(h, dtype=float)
    first_rows: dict[bytes, int] = {}
    for row, column in enumerate(np.ascontiguousarray(h.T) + 0.0):  # + 0.0: -0.0 is 0.0, as np.unique has it
        first_rows.setdefault(column.tobytes(), row)
    events = []
    for row in sorted(first_rows.values()):
        before, after = h[:-1, row], h[1:, row]
        for kind, test in _KINDS.items():
            for i in np.flatnonzero(test(before, after)):
                events.append({"iteration": int(i + 1), "row": int(row), "kind": kind})
    return sorted(events, key=lambda event: (event["iteration"], event["row"]))


def _transits(events: list[dict], last: int) -> list[tuple[int, int]]:
    """For each event, the buffer transit it bounds: (first, last) iterations from its row's h
    leaving 0 or 1 to its reaching 0 or 1 (the run's start or end where h starts or ends
    in the buffer)."""
    spans = [(0, last)] * len(events)
    start: dict[int, tuple[int, int]] = {}  # row -> (index of its open "leaves" event, iteration)
    for index, event in enumerate(events):
        row, i = event["row"], event["iteration"]
        if event["kind"].startswith("leaves"):
            start[row] = (index, i)
            spans[index] = (i, last)
        else:
            opened = start.pop(row, None)
            first = 0 if opened is None else opened[1]
            spans[index] = (first, i)
            if opened is not None:
                spans[opened[0]] = (first, i)
    return spans


class StackLevel(NamedTuple):
    """One level of a stack run, as logged: ``name``, ``kind``, error ``e`` and per-row
    activations ``h`` (N, k), whole-level ``activation`` (N,), and the ``columns`` of
    ``weights`` that are its rows' (``activation * h``)."""

    name: str
    kind: str
    e: np.ndarray
    h: np.ndarray
    activation: np.ndarray
    columns: slice


def stack_levels(traj: Mapping[str, np.ndarray]) -> list[StackLevel]:
    """The levels of a stack run in priority order (``level_names``, ``level_kinds``, and per
    level X ``e_X``, ``h_X``, ``activation_X``; ``weights`` their rows' weights side by side);
    [] for a run without ``level_names``. A missing or misshapen array is a
    :class:`ShapeError` naming it, a name given twice a :class:`DomainError`."""
    if "level_names" not in traj:
        return []
    names, kinds = (np.asarray(traj.get(key, ())).ravel().tolist() for key in ("level_names", "level_kinds"))
    weights = np.asarray(traj.get("weights", ()))
    if not names or len(kinds) != len(names) or weights.ndim != 2:
        raise ShapeError(f"a stack trajectory must hold level_names and level_kinds of one equal, non-zero length "
                         f"and weights (N, K); got {len(names)} names, {len(kinds)} kinds, weights of shape "
                         f"{weights.shape if 'weights' in traj else '(missing)'}")
    if len(set(names)) != len(names):
        raise DomainError(f"level_names must be unique; got {names}")
    levels, start = [], 0
    for name, kind in zip(names, kinds):
        missing = [f"{key}_{name}" for key in ("e", "h", "activation") if f"{key}_{name}" not in traj]
        if missing:
            raise ShapeError(f"level {name!r} of level_names: the trajectory must hold {', '.join(missing)}; "
                             f"it holds {sorted(traj)}")
        e, h, activation = (np.asarray(traj[f"{key}_{name}"]) for key in ("e", "h", "activation"))
        k = h.shape[1] if h.ndim == 2 else -1
        if e.shape != (len(weights), k) or h.shape != e.shape or activation.shape != (len(weights),):
            raise ShapeError(f"level {name!r} must log e_{name} and h_{name} of shape (N, k) and activation_{name} "
                             f"of shape (N,) with N = {len(weights)} (the rows of weights); got "
                             f"{e.shape}, {h.shape}, {activation.shape}")
        levels.append(StackLevel(str(name), str(kind), e, h, activation.astype(float), slice(start, start + k)))
        start += k
    if weights.shape[1] != start:
        raise ShapeError(f"weights must have shape (N, {start}), one column per row of the levels; "
                         f"got {weights.shape}")
    return levels


def run_events(traj: Mapping[str, np.ndarray]) -> list[dict]:
    """The activation events of a run, in time order, each with the buffer ``transit``
    [first, last] it bounds: from the weight (or h) leaving 0 or 1 to its reaching 0 or 1,
    the run's start or end where it starts or ends in between.

    Without ``weights``: :func:`activation_events` of ``h``. With them (a stack run): the
    events of each level's weights (activation x h), a level's identical columns giving one
    event; an event that the level's activation makes too (same kind, same iteration) is
    the whole level's (``row`` None; its transit the activation's own), any other is a
    row's (``row`` its index in the level); every stack event names its ``level``.
    """
    if "weights" not in traj:
        if "h" not in traj:
            return []
        events = activation_events(traj["h"])
        for event, span in zip(events, _transits(events, len(traj["h"]) - 1)):
            event["transit"] = list(span)
        return events
    weights = np.asarray(traj["weights"], dtype=float)
    events = []
    for level in stack_levels(traj):
        own = activation_events(level.activation[:, None])
        whole = {(ev["iteration"], ev["kind"]): list(span) for ev, span in zip(own, _transits(own, len(weights) - 1))}
        rows = activation_events(weights[:, level.columns])
        found: dict[tuple[int, str], dict] = {}
        for event, span in zip(rows, _transits(rows, len(weights) - 1)):
            key = (event["iteration"], event["kind"])
            if key in whole:
                found.setdefault(key, {**event, "row": None, "level": level.name, "transit": whole[key]})
            else:
                found[key + (event["row"],)] = {**event, "level": level.name, "transit": list(span)}
        events += found.values()
    return sorted(events, key=lambda event: event["iteration"])


def continuity(traj: Mapping[str, np.ndarray], window: int = 5) -> dict:
    """Largest ||Δq̇|| and acceleration peak ||Δq̇|| / dt, overall and per event.

    Computed on the command q̇ in the robot's own coordinates: joint space on arms (rad/s,
    so the peak is in rad/s²), the camera twist on the free camera ((m/s, rad/s), a norm
    mixing the two as the papers' figures do); dt is the median step of ``t`` (s).
    An event's peak is the largest acceleration over the buffer transit it bounds (from a
    row's h, or weight on a stack run, leaving 0 or 1 to its reaching 0 or 1; a whole
    level's: its activation's; :func:`run_events`), widened by ``window`` iterations on each
    side: the rank change of a discontinuous law happens inside the transit, where h is
    tiny but not 0, rather than at its ends. ``noise_floor`` is the median acceleration
    over the steps outside every widened transit (None if there is none): the run's own
    background (under pixel noise, the noise's), against which a peak at an event is
    read.
    """
    qdot = np.asarray(traj["qdot"], dtype=float)
    jumps = np.linalg.norm(np.diff(qdot, axis=0), axis=1) if len(qdot) > 1 else np.zeros(1)
    accel = jumps / _dt(traj)
    events = run_events(traj)
    transits = [tuple(event["transit"]) for event in events]
    for event, (first, last) in zip(events, transits):
        lo, hi = max(0, first - window - 1), min(accel.size, last + window)
        event["peak_acceleration"] = float(accel[lo:hi].max()) if hi > lo else 0.0
    inside = _event_mask(transits, len(qdot), window)
    quiet = accel[~(inside[:-1] | inside[1:])] if len(qdot) > 1 else np.zeros(0)
    return {"max_jump": float(jumps.max()), "peak_acceleration": float(accel.max()), "events": events,
            "noise_floor": float(np.median(quiet)) if quiet.size else None}


def event_peaks(traj: Mapping[str, np.ndarray], window: int = 5) -> list[dict]:
    """One record per insertion or removal of a run: the buffer transits of
    :func:`run_events`, each with the acceleration peak :func:`continuity` gives its events.

    A record holds ``level`` (None without a stack), ``row`` (None: the whole level),
    ``change`` ("insertion" when the transit begins with the weight (or h, or a whole
    level's activation) leaving 0, or, open at the run's start, ends with it reaching 1;
    "removal" otherwise), ``complete`` (it ends at the other end, 1 after an insertion, 0
    after a removal: False for a row entering its buffer and going back, or a transit the
    run ends in), ``first`` and ``last`` iterations and their times ``t_first``, ``t_last``
    (s), ``peak_acceleration`` (as :func:`continuity`'s) and ``peak_over_floor``, that peak
    over the run's noise floor (no unit; None without a floor).
    """
    return _event_records(continuity(traj, window), traj)


def _event_records(cont: dict, traj: Mapping[str, np.ndarray]) -> list[dict]:
    """:func:`event_peaks` from the output of :func:`continuity`."""
    records: dict[tuple, dict] = {}
    floor, t = cont["noise_floor"], np.asarray(traj["t"], dtype=float)
    levels = {level.name: level for level in stack_levels(traj)} if "weights" in traj else {}
    for event in cont["events"]:
        first, last = event["transit"]
        key = (event.get("level"), event["row"], first, last)
        if key in records:
            continue
        level, row = levels.get(event.get("level")), event["row"]
        value = (np.asarray(traj["h"])[:, row] if level is None else level.activation if row is None
                 else np.asarray(traj["weights"])[:, level.columns][:, row])
        inserted = value[first - 1] == 0.0 if first > 0 else value[last] == 1.0  # from 0, or open and up to 1
        peak = event["peak_acceleration"]
        records[key] = {"level": event.get("level"), "row": row, "change": "insertion" if inserted else "removal",
                        "complete": bool(value[last] == (1.0 if inserted else 0.0)), "first": first, "last": last,
                        "t_first": float(t[first]), "t_last": float(t[last]),
                        "peak_acceleration": peak, "peak_over_floor": peak / floor if floor else None}
    return list(records.values())


def _event_mask(transits: list[tuple[int, int]], size: int, window: int) -> np.ndarray:
    """(size,) bool: the iterations of every buffer transit widened by ``window``."""
    mask = np.zeros(size, dtype=bool)
    for first, last in transits:
        mask[max(0, first - window):last + window + 1] = True
    return mask


def chattering(traj: Mapping[str, np.ndarray], window: int = 5) -> dict:
    """Reversals of the command: (component, iteration) pairs where q̇_j turns back with a step
    larger than :data:`CHATTER_STEP` times the run's largest |q̇| component on both sides (count, no unit).

    A reversal at iteration i is Δq̇_j(i-1 -> i) and Δq̇_j(i -> i+1) of opposite signs, each
    larger than that floor. Where a continuous command turns, its steps shrink to 0 (as dt²),
    so only a command that jumps back and forth is counted, whatever h does. ``total`` counts
    over the run, ``at_events`` over the buffer transits of :func:`continuity` widened by
    ``window`` iterations on each side.
    """
    qdot = np.asarray(traj["qdot"], dtype=float)
    step = np.diff(qdot, axis=0)
    big = np.abs(step) > CHATTER_STEP * np.abs(qdot).max(initial=0.0)
    reversal = (np.sign(step[1:]) * np.sign(step[:-1]) < 0.0) & big[1:] & big[:-1]
    per_iteration = np.r_[0, reversal.sum(axis=1), 0][: len(qdot)] if len(qdot) else np.zeros(0, int)
    transits = [tuple(event["transit"]) for event in run_events(traj)]
    at_events = per_iteration[_event_mask(transits, len(qdot), window)]
    return {"total": int(per_iteration.sum()), "at_events": int(at_events.sum())}


def convergence(traj: Mapping[str, np.ndarray], tol: float) -> dict:
    """Converged (||e|| <= tol from some iteration to the end of the run), that first
    iteration (``iterations_to_tol``, an index; None when not converged), the final ||e||
    (``final_error``, in the units of e: normalised image coordinates for points; None for
    an empty run), and ``components_decreasing``: no |e_i| grows by more than
    1e-12 + 1e-9 |e_i| from one iteration to the next."""
    e = np.asarray(traj["e"], dtype=float)
    norm = np.linalg.norm(e, axis=1)
    above = np.flatnonzero(~(norm <= tol))  # a NaN is not within tol
    settled = int(above[-1]) + 1 if above.size else 0
    converged = settled < norm.size
    magnitude = np.abs(e)
    slack = 1e-12 + 1e-9 * magnitude[:-1]
    return {
        "converged": converged,
        "iterations_to_tol": settled if converged else None,
        "final_error": float(norm[-1]) if norm.size else None,
        "components_decreasing": bool(np.all(np.diff(magnitude, axis=0) <= slack)),
    }


def secondary_freedom(traj: Mapping[str, np.ndarray], threshold: float = REALISED_THRESHOLD) -> dict:
    """How much of g survives: the ratio ||secondary|| / ||g|| (no unit; 0 where g = 0), its
    maximum and mean over the run, and ``iterations_realised``, the iterations where it is
    above ``threshold``.

    ``projector_rank_min`` / ``_max`` are the extremes of the logged ``projector_rank``: the
    singular values of the matrix applied to g above ``qpvfs.simulate.PROJECTOR_RANK_TOL``
    (1e-8). A damped inverse (19) passes η²/(σ²+η²) of g along a direction of singular
    value σ: that direction counts in the rank however little it lets through, so the rank
    tells where g can act at all, the ratio how much of it does.
    """
    secondary = np.linalg.norm(np.asarray(traj["secondary"], dtype=float), axis=1)
    g = np.linalg.norm(np.asarray(traj["g"], dtype=float), axis=1) if "g" in traj else np.zeros_like(secondary)
    ratio = np.divide(secondary, g, out=np.zeros_like(secondary), where=g > 0.0)
    result = {
        "realised_ratio_max": float(ratio.max(initial=0.0)),
        "realised_ratio_mean": float(ratio.mean()) if ratio.size else 0.0,
        "iterations_realised": int((ratio > threshold).sum()),
        "threshold": threshold,
    }
    if "projector_rank" in traj and len(traj["projector_rank"]):
        rank = np.asarray(traj["projector_rank"])
        result["projector_rank_min"], result["projector_rank_max"] = int(rank.min()), int(rank.max())
    return result


def saturation(traj: Mapping[str, np.ndarray]) -> dict:
    """``iterations_saturated``: the number of iterations where the robot did not apply the
    command sent (``qdot_applied`` differs from it by more than 1e-9 (1 + |qdot|) in some
    component: a velocity or position limit). The command sent is ``qdot_sent`` where the
    run logged it (a perturbed run: one period late with a delay), else ``qdot``."""
    qdot = np.asarray(traj.get("qdot_sent", traj["qdot"]), dtype=float)
    applied = np.asarray(traj.get("qdot_applied", qdot), dtype=float)
    limited = np.abs(applied - qdot) > 1e-9 * (1.0 + np.abs(qdot))
    return {"iterations_saturated": int(limited.any(axis=1).sum())}


def cost(traj: Mapping[str, np.ndarray]) -> dict | None:
    """Median and 95th percentile µs per law call, or None when the run logged no timing."""
    if "law_us" not in traj or not len(traj["law_us"]):
        return None
    us = np.asarray(traj["law_us"], dtype=float)
    return {"median_us": float(np.median(us)), "p95_us": float(np.percentile(us, 95))}


@dataclass(frozen=True)
class Tolerance:
    """How far a regenerated value may be from the committed one: |new - old| <= atol + rtol |old|."""

    rtol: float
    atol: float


@dataclass(frozen=True)
class Value:
    """One value of a metric's dict: ``key`` in it; ``header`` of its column in the report's
    metrics table (None: not a column) and ``format`` of its cells (None: the report's default,
    3 significant digits); ``tolerance`` against the committed reports (None: not checked)."""

    key: str
    header: str | None = None
    tolerance: Tolerance | None = None
    format: Callable[[object], str] | None = None


@dataclass(frozen=True)
class Metric:
    """A metric: ``compute(traj, tol, window)`` returns the dict stored under ``name`` in a
    run's metrics (or None when the trajectory lacks its arrays); ``values`` are the entries
    of that dict reported or checked. ``reproducible`` is False for machine-dependent
    metrics (timings): :func:`summarize` leaves them out and nothing checks them."""

    name: str
    compute: Callable[[Mapping[str, np.ndarray], float, int], dict | None]
    values: tuple[Value, ...]
    reproducible: bool = True


class Column(NamedTuple):
    """A column of a metrics table: ``header``, ``path`` of keys into a run's metrics, cell
    ``format`` (None: the report's default)."""

    header: str
    path: tuple[str, ...]
    format: Callable[[object], str] | None = None


#: name -> Metric, in the order of the report's columns.
METRICS: dict[str, Metric] = {}


def register_metric(metric: Metric) -> Metric:
    """Add ``metric`` to :data:`METRICS` (its columns come after those already there); a
    name already registered is a :class:`DomainError`."""
    if metric.name in METRICS:
        raise DomainError(f"metric {metric.name!r}: already registered")
    METRICS[metric.name] = metric
    return metric


def metric_columns(reproducible: bool = True) -> tuple[Column, ...]:
    """The column of every reported value of the reproducible metrics (with False: of the
    others, the timings), in registration order; paths are (metric, key)."""
    return tuple(Column(v.header, (m.name, v.key), v.format) for m in METRICS.values()
                 if m.reproducible == reproducible for v in m.values if v.header)


def tolerances() -> dict[tuple[str, str], Tolerance]:
    """(metric, key) -> tolerance of every value checked against the committed reports."""
    return {(m.name, v.key): v.tolerance for m in METRICS.values() if m.reproducible
            for v in m.values if v.tolerance is not None}


def _continuity_summary(traj: Mapping[str, np.ndarray], tol: float, window: int) -> dict:
    """The scalars of :func:`continuity` and :func:`chattering`; ``event_peak_over_floor`` is the
    largest peak at an event over the noise floor (no unit; None without an event or a floor).
    A stack run (with ``weights``) adds ``stack_events``, its :func:`event_peaks`; the other
    runs' metrics keep their keys."""
    cont, chatter = continuity(traj, window), chattering(traj, window)
    event_peak = max((ev["peak_acceleration"] for ev in cont["events"]), default=0.0)
    floor = cont["noise_floor"]
    stack = {"stack_events": _event_records(cont, traj)} if "weights" in traj else {}
    return {
        "max_jump": cont["max_jump"],
        "peak_acceleration": cont["peak_acceleration"],
        "event_peak_acceleration": event_peak,
        "noise_floor": floor,
        "event_peak_over_floor": event_peak / floor if cont["events"] and floor else None,
        "events": len(cont["events"]),
        "chattering": chatter["total"],
        "chattering_at_events": chatter["at_events"],
        **stack,
    }


#: Floats compared to 0.1 %, counts to 2 iterations (floating-point differences between
#: machines move a switch by an iteration or two), verdicts exactly.
_FLOAT, _COUNT, _EXACT = Tolerance(1e-3, 1e-9), Tolerance(0.0, 2.0), Tolerance(0.0, 0.0)
#: Chattering counts: each rank-threshold crossing a machine moves adds or removes a reversal
#: per component, so 2 % of the count on top of the 2 of any count.
_CHATTER = Tolerance(2e-2, 2.0)

register_metric(Metric("convergence", lambda traj, tol, window: convergence(traj, tol), (
    Value("converged", tolerance=_EXACT),
    Value("final_error", "final ‖e‖", Tolerance(1e-2, 1e-8)),
    Value("iterations_to_tol", "iters to tol", _COUNT),
    Value("components_decreasing", "every |e_i| decreasing", _EXACT),
)))
register_metric(Metric("continuity", _continuity_summary, (
    Value("max_jump", "max ‖Δq̇‖", _FLOAT),
    Value("peak_acceleration", "peak accel", _FLOAT),
    Value("event_peak_acceleration", "peak accel at events", _FLOAT),
    Value("noise_floor", tolerance=_FLOAT),
    Value("event_peak_over_floor", tolerance=_FLOAT),
    Value("events", tolerance=_COUNT),
    Value("chattering", "chattering", _CHATTER),
    Value("chattering_at_events", "chattering at events", _CHATTER),
)))
register_metric(Metric("freedom", lambda traj, tol, window: secondary_freedom(traj), (
    Value("iterations_realised", "iters g realised", _COUNT),
    Value("realised_ratio_max", "max ‖Pg‖/‖g‖", Tolerance(0.0, 1e-3)),
)))
register_metric(Metric("limits", lambda traj, tol, window: saturation(traj), (
    Value("iterations_saturated", "iters saturated"),
)))
register_metric(Metric("cost", lambda traj, tol, window: cost(traj), (
    Value("median_us", "median µs"),
    Value("p95_us", "p95 µs"),
), reproducible=False))


def timings(traj: Mapping[str, np.ndarray], tol: float, window: int = 5) -> dict:
    """Every machine-dependent metric of :data:`METRICS` (``reproducible=False``: the
    timings) on one trajectory, by name; the complement of :func:`summarize`."""
    return {name: METRICS[name].compute(traj, tol, window)
            for name in sorted(METRICS) if not METRICS[name].reproducible}


def summarize(traj: Mapping[str, np.ndarray], tol: float, window: int = 5) -> dict:
    """Every reproducible metric of :data:`METRICS` on one trajectory, by name in
    alphabetical order (``cost`` excluded: it is not reproducible); ``tol`` is the
    convergence tolerance on ||e||, ``window`` the iterations added on each side of a
    buffer transit."""
    return {name: METRICS[name].compute(traj, tol, window)
            for name in sorted(METRICS) if METRICS[name].reproducible}
