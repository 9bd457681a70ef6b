"""Figures in the papers' style, drawn from trajectories with matplotlib (Agg, no screen).

Each function takes ``runs``, a mapping label -> trajectory arrays (see
:mod:`qpvfs.trajectory`), and returns a :class:`matplotlib.figure.Figure`; :data:`FIGURES`
maps the names used in comparison files to them and :func:`caption` says what each shows.
Every figure: fonts of at least :data:`MIN_FONT` pt, a unit on every axis, a (colour, line
style) per series that no other series of the figure shares (up to 20 runs), a layout
that keeps text apart (constrained layout), saved at :data:`DPI` by :func:`save`. Time
series share one axis in seconds, cropped by :func:`time_span` to where things happen
(the error figure's by :func:`convergence_span`, to convergence).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import wraps
from itertools import product
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402

from qpvfs.errors import DomainError  # noqa: E402
from qpvfs.metrics import event_peaks, run_events, stack_levels  # noqa: E402
from qpvfs.validation import as_float_array, as_vector  # noqa: E402

__all__ = [
    "DPI",
    "FIGURES",
    "MIN_FONT",
    "acceleration_figure",
    "activation_figure",
    "caption",
    "convergence_span",
    "error_figure",
    "event_label",
    "image_figure",
    "joints_figure",
    "jumps_figure",
    "levels_figure",
    "save",
    "secondary_figure",
    "stack_records",
    "styles",
    "sweep_figure",
    "time_span",
    "velocity_figure",
]

Runs = Mapping[str, Mapping[str, np.ndarray]]

#: Resolution of the saved PNGs (dots per inch) and smallest font size (pt).
DPI, MIN_FONT = 150, 8
_STYLE = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "xtick.labelsize": 8, "ytick.labelsize": 8,
          "legend.fontsize": 8, "figure.titlesize": 10, "axes.formatter.useoffset": False,
          "figure.constrained_layout.use": True}
_COLOURS = [plt.get_cmap("tab10")(i) for i in range(10)]
_LINESTYLES = ("-", "--", ":", "-.")


def styles(count: int) -> list[tuple[tuple, str]]:
    """``count`` (colour, line style) pairs, all different: the ten tab10 colours solid, then
    dashed, dotted, dash-dotted (40 pairs; beyond, pairs repeat)."""
    pairs = [(colour, ls) for ls, colour in product(_LINESTYLES, _COLOURS)]
    return [pairs[i % len(pairs)] for i in range(count)]


def _styled(draw: Callable[..., Figure]) -> Callable[..., Figure]:
    """Draw within the figures' font sizes and layout."""
    @wraps(draw)
    def styled(*args, **kwargs) -> Figure:
        with plt.rc_context(_STYLE):
            return draw(*args, **kwargs)
    return styled


def save(fig: Figure, path: Path) -> None:
    """Write ``fig`` as a PNG at :data:`DPI` and close it."""
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    plt.close(fig)


def time_span(runs: Runs) -> float:
    """The end (s) of the common time axis: 1.5 x the last activation event of any run
    (:func:`~qpvfs.metrics.run_events`: of the weights on a stack run) when there are
    events, else :func:`convergence_span`; never beyond the longest run."""
    last_event = max([0] + [ev["iteration"] for traj in runs.values() for ev in run_events(traj)])
    return _time_at(runs, int(1.5 * last_event)) if last_event else convergence_span(runs)


def convergence_span(runs: Runs) -> float:
    """The end (s) of the error figure's time axis: when every run that gets there has ||e||
    below 1e-3 of its start (the whole horizon when none does)."""
    settled, horizon = [], 1
    for traj in runs.values():
        norm = np.linalg.norm(np.asarray(traj["e"]), axis=1)
        horizon = max(horizon, norm.size)
        below = np.flatnonzero(norm < 1e-3 * norm[0]) if norm.size else []
        if len(below):
            settled.append(int(below[0]) + 1)
    return _time_at(runs, max(settled) if settled else horizon)


def _time_at(runs: Runs, iteration: int) -> float:
    """t (s) at ``iteration`` of the longest run (its last t beyond it)."""
    t = max((np.asarray(traj["t"]) for traj in runs.values()), key=len)
    return float(t[min(max(iteration, 1), len(t) - 1)]) if len(t) > 1 else 1.0


def _grid(count: int, cols: int, width: float, height: float):
    cols = max(1, min(count, cols))
    rows = -(-count // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows + 0.6), squeeze=False)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:count])


def _legend_below(fig: Figure, handles, labels, columns: int | None = None) -> None:
    fig.legend(handles, labels, loc="outside lower center", ncols=columns or min(len(labels), 4), frameon=False)


@_styled
def image_figure(runs: Runs, bounds, eps) -> Figure:
    """Image-point trajectories (normalised x, y), one panel per run, border and buffer drawn.

    Circles mark the start, crosses the desired positions; the solid rectangle is the image
    border, the dashed one the inner edge of the activation buffer of eq. (48).
    """
    x_min, x_max, y_min, y_max = bounds
    eps_x, eps_y = eps
    fig, axes = _grid(len(runs), 4, 3.0, 2.5)
    points = max(np.asarray(traj["s"]).shape[1] // 2 for traj in runs.values())
    colours = [c for c, _ in styles(points)]
    for ax, (label, traj) in zip(axes, runs.items()):
        s, e = np.asarray(traj["s"]), np.asarray(traj["e"])
        s_star = s[0] - e[0]
        ax.add_patch(Rectangle((x_min, y_min), x_max - x_min, y_max - y_min, fill=False, lw=1.2, color="k"))
        ax.add_patch(Rectangle((x_min + eps_x, y_min + eps_y), x_max - x_min - 2 * eps_x, y_max - y_min - 2 * eps_y,
                               fill=False, lw=0.8, ls="--", color="0.5"))
        for p in range(s.shape[1] // 2):
            ax.plot(s[:, 2 * p], s[:, 2 * p + 1], lw=1.0, color=colours[p])
            ax.plot(s[0, 2 * p], s[0, 2 * p + 1], "o", ms=4, color=colours[p])
            ax.plot(s_star[2 * p], s_star[2 * p + 1], "x", ms=6, color=colours[p])
        ax.set_title(label)
        ax.set_aspect("equal")
        ax.invert_yaxis()  # image convention: y grows downwards
        ax.set_xlabel("x = X/Z (normalised)")
        ax.set_ylabel("y = Y/Z (normalised)")
    handles = [Line2D([], [], color=colours[p], lw=1.0) for p in range(points)] + [
        Line2D([], [], ls="", marker="o", color="k", ms=4), Line2D([], [], ls="", marker="x", color="k", ms=6),
        Line2D([], [], color="k", lw=1.2), Line2D([], [], color="0.5", lw=0.8, ls="--")]
    labels = [f"P{p + 1}" for p in range(points)] + ["start", "desired", "image border", "buffer inner edge (48)"]
    _legend_below(fig, handles, labels, columns=min(len(labels), 6))
    return fig


def _series_panels(runs: Runs, panels, span: float) -> Figure:
    """One row per run, one column per panel (title, unit, traj -> (names, values (N, c)));
    components coloured alike in every panel of a column, one legend per column."""
    fig, axes = plt.subplots(len(runs), len(panels), figsize=(4.2 * len(panels), 1.7 * len(runs) + 0.9),
                             squeeze=False, sharex=True)
    legends = {}
    for row, (label, traj) in enumerate(runs.items()):
        t = np.asarray(traj["t"])
        keep = t <= span
        for col, (title, unit, values) in enumerate(panels):
            ax = axes[row, col]
            names, y = values(traj)
            for (name, column), (colour, ls) in zip(zip(names, np.asarray(y).T), styles(len(names))):
                line, = ax.plot(t[keep], column[keep], lw=1.0, color=colour, ls=ls)
                legends.setdefault(col, {}).setdefault(name, line)
            ax.set_title(f"{label}: {title}")
            ax.set_ylabel(unit)
        axes[row, 0].set_xlim(0.0, span)
    for col in range(len(panels)):
        axes[-1, col].set_xlabel("t (s)")
        entries = legends.get(col, {})
        axes[0, col].legend(list(entries.values()), list(entries), ncols=min(len(entries), 4), loc="lower center",
                            bbox_to_anchor=(0.5, 1.18), frameon=False)
    return fig


@_styled
def velocity_figure(runs: Runs, arm: bool = False) -> Figure:
    """Per run: the camera twist ``v`` (translation cm/s, rotation deg/s, in the camera frame)
    and, on an ``arm``, the joint velocities q̇ (rad/s); the command, before any saturation."""
    span = time_span(runs)
    panels = [("camera translation", "cm/s", lambda tr: (("vx", "vy", "vz"), 100.0 * _twist(tr)[:, :3])),
              ("camera rotation", "deg/s", lambda tr: (("ωx", "ωy", "ωz"), np.degrees(_twist(tr)[:, 3:6])))]
    if arm:
        panels.append(("joint velocities", "rad/s",
                       lambda tr: (tuple(f"q̇{j + 1}" for j in range(np.shape(tr["qdot"])[1])), tr["qdot"])))
    return _series_panels(runs, panels, span)


def _twist(traj) -> np.ndarray:
    return np.asarray(traj["v"] if "v" in traj else traj["qdot"])


def _overlay(runs: Runs, ylabel: str, series, log: bool = False, span: float | None = None) -> Figure:
    """One curve per run of ``series(traj) -> (t, y)`` against time, up to ``span`` (s;
    default :func:`time_span`)."""
    span = time_span(runs) if span is None else span
    fig, ax = plt.subplots(figsize=(9.0, 3.6))
    for (label, traj), (colour, ls) in zip(runs.items(), styles(len(runs))):
        t, y = series(traj)
        keep = np.asarray(t) <= span
        ax.plot(np.asarray(t)[keep], np.asarray(y)[keep], lw=1.1, color=colour, ls=ls, label=label)
    if log:
        ax.set_yscale("log")
    ax.set_xlim(0.0, span)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", lw=0.4, color="0.85")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5),
              ncols=1 if len(runs) <= 12 else 2, frameon=False)
    return fig


@_styled
def acceleration_figure(runs: Runs, arm: bool = False) -> Figure:
    """||Δq̇|| / dt per iteration (plotted at the iteration it leads to), every run
    overlaid, log scale; q̇ in joint space on an arm, the camera twist otherwise."""

    def series(traj):
        qdot, t = np.asarray(traj["qdot"]), np.asarray(traj["t"])
        acc = np.linalg.norm(np.diff(qdot, axis=0), axis=1) / np.diff(t)
        return t[1:], np.maximum(acc, 1e-12)

    unit = "‖Δq̇‖/dt (rad/s², joint space)" if arm else "‖Δq̇‖/dt (m/s² and rad/s²)"
    return _overlay(runs, unit, series, log=True)


@_styled
def error_figure(runs: Runs) -> Figure:
    """||e|| against time, every run overlaid, log scale, until :func:`convergence_span`."""

    def series(traj):
        return np.asarray(traj["t"]), np.maximum(np.linalg.norm(np.asarray(traj["e"]), axis=1), 1e-12)

    return _overlay(runs, "‖e‖ (normalised image units)", series, log=True, span=convergence_span(runs))


@_styled
def activation_figure(runs: Runs) -> Figure:
    """The activation h of each image point (one curve per point), one panel per run."""
    span = time_span(runs)
    fig, axes = _grid(len(runs), 3, 3.6, 2.0)
    points = max(np.asarray(traj["h"]).shape[1] // 2 for traj in runs.values())
    pairs = styles(points)
    for ax, (label, traj) in zip(axes, runs.items()):
        h, t = np.asarray(traj["h"]), np.asarray(traj["t"])
        keep = t <= span
        for p in range(h.shape[1] // 2):
            ax.plot(t[keep], h[keep, 2 * p], lw=1.0, color=pairs[p][0], ls=pairs[p][1])
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlim(0.0, span)
        ax.set_title(label)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("h (0 to 1)")
    _legend_below(fig, [Line2D([], [], color=c, ls=ls) for c, ls in pairs], [f"P{p + 1}" for p in range(points)],
                  columns=min(points, 8))
    return fig


@_styled
def secondary_figure(runs: Runs) -> Figure:
    """||part of q̇ due to g|| / ||g|| per iteration, every run overlaid."""

    def series(traj):
        sec = np.linalg.norm(np.asarray(traj["secondary"]), axis=1)
        g = np.linalg.norm(np.asarray(traj["g"]), axis=1) if "g" in traj else np.zeros_like(sec)
        return np.asarray(traj["t"]), np.divide(sec, g, out=np.zeros_like(sec), where=g > 0)

    fig = _overlay(runs, "‖Pg‖/‖g‖ (ratio, 0 to 1)", series)
    fig.axes[0].set_ylim(-0.05, 1.05)
    fig.axes[0].axhline(0.5, color="0.4", lw=0.8, ls=":")
    return fig


@_styled
def sweep_figure(sweeps: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str = "") -> Figure:
    """Seed 000 Fig. 1: ||q̇(h) - q̇(h=1)|| as one row's h goes from 1 to 0, log-log on the
    left (h > 0), linear h on the right with the value at h = 0 marked by a circle; the gap
    on a log scale (values below 1e-16 drawn at 1e-16)."""
    fig, (log_ax, lin_ax) = plt.subplots(1, 2, figsize=(10.0, 3.8))
    for (label, (hs, qdots)), (colour, ls) in zip(sweeps.items(), styles(len(sweeps))):
        hs, qdots = np.asarray(hs), np.asarray(qdots)
        gap = np.maximum(np.linalg.norm(qdots - qdots[0], axis=1), 1e-16)
        positive = hs > 0
        log_ax.loglog(hs[positive], gap[positive], lw=1.1, color=colour, ls=ls, label=label)
        lin_ax.semilogy(hs, gap, lw=1.1, color=colour, ls=ls, label=label)
        lin_ax.plot(0.0, gap[~positive].max(initial=gap[-1]), "o", ms=4, color=colour)
    for ax, scale in ((log_ax, "log"), (lin_ax, "linear")):
        ax.set_xlabel(f"h of the swept row ({scale} scale, no unit)")
        ax.set_ylabel("‖q̇(h) − q̇(1)‖ (unit-norm data)")
        ax.grid(True, which="major", lw=0.4, color="0.85")
    lin_ax.legend(loc="upper right", frameon=False)
    if title:
        fig.suptitle(title)
    return fig


#: The hatch of a bar, by the line style of its run's (colour, line style) pair.
_HATCHES = {"-": None, "--": "//", ":": "..", "-.": "xx"}
#: Units of a level's error, by task kind (other kinds: "task units").
_LEVEL_UNITS = {"image_points": "normalised image units", "point_centering": "normalised image units",
                "joint_limits": "rad", "posture": "rad"}


def _run_levels(traj, camera: str) -> list[tuple[str, str, np.ndarray, np.ndarray, np.ndarray | None]]:
    """(name, kind, e, h, activation) of each level of a run: its stack's, or for a run
    without one its camera task (``e``, ``h``) as level ``camera``, with no activation."""
    levels = stack_levels(traj)
    if levels:
        return [(lv.name, lv.kind, lv.e, lv.h, lv.activation) for lv in levels]
    return [(camera, "image_points", np.asarray(traj["e"]), np.asarray(traj["h"]), None)]


def _camera_level(runs: Runs) -> str:
    """The level a run without a stack is drawn with: the first image_points level of the
    stack runs (their camera task, whose e and h the plain runs log), else "camera task"."""
    return next((lv.name for traj in runs.values() for lv in stack_levels(traj) if lv.kind == "image_points"),
                "camera task")


def stack_records(runs: Runs, window: int = 5) -> tuple[dict[str, list[dict]], dict[str, str]]:
    """label -> :func:`~qpvfs.metrics.event_peaks` of each run (the events of a run without a
    stack named as the stack runs' camera level), and level name -> task kind."""
    camera = _camera_level(runs)
    stacks_first = sorted(runs.values(), key=lambda traj: "level_names" not in traj)  # levels in priority order
    kinds = {name: kind for traj in stacks_first for name, kind, *_ in _run_levels(traj, camera)}
    return {label: [{**r, "level": r["level"] or camera} for r in event_peaks(traj, window)]
            for label, traj in runs.items()}, kinds


def event_label(level: str, kind: str, row: int | None) -> str:
    """A readable name for the row ``row`` of a level of ``kind`` (None: the whole level):
    image points by point (P1 for rows 0 and 1), joint limits by joint (joint 1 for row 0)."""
    if row is None:
        return f"{level} (whole level)"
    names = {"image_points": f"P{row // 2 + 1}", "joint_limits": f"joint {row + 1}"}
    return f"{level} {names.get(kind, f'row {row}')}"


@_styled
def levels_figure(runs: Runs, window: int = 5) -> Figure:
    """Per level of the stack (one column each, in priority order): its error
    sqrt(Σ_i h_i e_i²) over the active rows, every run overlaid, log scale (a gap where no
    row is active), with a marker at each of the run's insertions (▲) and removals (▼) of
    the level (filled) or of one of its rows (hollow); below, its activation (the schedule).
    A run without a stack is drawn as its camera task, with no activation."""
    span, camera = time_span(runs), _camera_level(runs)
    every, columns = stack_records(runs, window)
    fig, axes = plt.subplots(2, len(columns), figsize=(4.2 * len(columns), 5.0), squeeze=False,
                             gridspec_kw={"height_ratios": (3, 1)})
    for (label, traj), (colour, ls) in zip(runs.items(), styles(len(runs))):
        t = np.asarray(traj["t"])
        keep = t <= span
        records = every[label]
        for name, kind, e, h, activation in _run_levels(traj, camera):
            col = list(columns).index(name)
            weighted = np.sum(np.asarray(h) * np.asarray(e) ** 2, axis=1)
            norm = np.where(np.sum(h, axis=1) > 0.0, np.sqrt(np.maximum(weighted, 1e-24)), np.nan)
            axes[0, col].plot(t[keep], norm[keep], lw=1.0, color=colour, ls=ls, label=label)
            for r in (r for r in records if r["level"] == name and r["t_first"] <= span):
                axes[0, col].plot(r["t_first"], norm[r["first"]], "^" if r["change"] == "insertion" else "v",
                                  ms=5, color=colour, mfc=colour if r["row"] is None else "none")
            if activation is not None:
                axes[1, col].plot(t[keep], activation[keep], lw=1.0, color=colour, ls=ls)
    for col, (name, kind) in enumerate(columns.items()):
        axes[0, col].set_yscale("log")
        axes[0, col].set_title(f"level {col + 1}: {name} ({kind})")
        axes[0, col].set_ylabel(f"√(Σ h e²) ({_LEVEL_UNITS.get(kind, 'task units')})")
        axes[1, col].set_ylim(-0.05, 1.05)
        axes[1, col].set_ylabel("activation (0 to 1)")
        for ax in axes[:, col]:
            ax.set_xlabel("t (s)")
            ax.set_xlim(0.0, span)
            ax.grid(True, which="major", lw=0.4, color="0.85")
    markers = {"level inserted": ("^", "k"), "level removed": ("v", "k"), "row inserted": ("^", "none"),
               "row removed": ("v", "none")}
    handles = [Line2D([], [], color=c, ls=ls) for c, ls in styles(len(runs))] + [
        Line2D([], [], ls="", marker=m, color="k", mfc=f, ms=5) for m, f in markers.values()]
    _legend_below(fig, handles, list(runs) + list(markers), columns=min(len(runs) + 4, 6))
    return fig


@_styled
def joints_figure(runs: Runs, buffer=None) -> Figure:
    """Each joint's position in its range, (q - q_lower) / (q_upper - q_lower), one panel per
    arm run: 0 and 1 are the limits (solid); with ``buffer`` (rad, a scalar or one per
    joint), the dashed lines mark the buffer's inner edges, ``buffer`` inside each limit.
    Joints without a finite range (continuous joints) are left out, as are runs without
    ``q``, ``q_lower`` and ``q_upper``; none with them is a :class:`DomainError`."""
    arms = {label: traj for label, traj in runs.items() if {"q", "q_lower", "q_upper"} <= set(traj)}
    if not arms:
        raise DomainError(f"joints figure: needs runs of an arm (logging q, q_lower, q_upper); got runs "
                          f"{list(runs)} without them")
    span = time_span(runs)
    fig, axes = _grid(len(arms), 3, 3.6, 2.2)
    count = max(np.shape(traj["q"])[1] for traj in arms.values())
    pairs = styles(count)
    for ax, (label, traj) in zip(axes, arms.items()):
        lower, upper, q, t = (np.asarray(traj[key], dtype=float) for key in ("q_lower", "q_upper", "q", "t"))
        width = upper - lower
        finite = np.isfinite(width) & (width > 0.0)
        edge = None if buffer is None else _joint_buffer(buffer, width.size) / width
        keep = t <= span
        for j in np.flatnonzero(finite):
            colour, ls = pairs[j]
            ax.plot(t[keep], (q[keep, j] - lower[j]) / width[j], lw=1.0, color=colour, ls=ls)
            if edge is not None:
                for level in (edge[j], 1.0 - edge[j]):
                    ax.axhline(level, color=colour, lw=0.6, ls="--")
        for limit in (0.0, 1.0):
            ax.axhline(limit, color="k", lw=1.2)
        skipped = np.flatnonzero(~finite) + 1
        ax.set_title(label + (f" (joints {', '.join(map(str, skipped))}: no limits)" if skipped.size else ""))
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlim(0.0, span)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("q in range (0 lower, 1 upper)")
    handles = [Line2D([], [], color=c, ls=ls) for c, ls in pairs] + [Line2D([], [], color="k", lw=1.2)]
    labels = [f"joint {j + 1}" for j in range(count)] + ["limits"]
    if buffer is not None:
        handles.append(Line2D([], [], color="0.4", lw=0.6, ls="--"))
        labels.append("buffer inner edge")
    _legend_below(fig, handles, labels, columns=min(len(labels), 5))
    return fig


def _joint_buffer(buffer, joints: int) -> np.ndarray:
    """(joints,) the buffer widths (rad, >= 0) from a scalar or one per joint."""
    widths = as_float_array("buffer", buffer)
    widths = np.full(joints, float(widths)) if widths.ndim == 0 else as_vector("buffer", widths, joints)
    if not np.all(np.isfinite(widths) & (widths >= 0.0)):
        raise DomainError(f"buffer must be finite widths >= 0 (rad); got {widths.tolist()}")
    return widths


@_styled
def jumps_figure(runs: Runs, window: int = 5) -> Figure:
    """The velocity jump at each kind of insertion and removal: for each (level or row,
    insertion or removal), one horizontal bar per run from the floor (1) to the largest over
    its occurrences of the peak ‖Δq̇‖/dt over the transit (widened by ``window``
    iterations) divided by the run's noise floor (:func:`~qpvfs.metrics.event_peaks`), log
    scale, a dot at its end (seen when the ratio is about 1); runs told apart by colour,
    then hatch (beyond 10). Runs without a floor have no bars."""
    records, kinds = stack_records(runs, window)
    levels = list(kinds)
    order = sorted(((r["t_first"], levels.index(r["level"]), -1 if r["row"] is None else r["row"], r["change"])
                    for rs in records.values() for r in rs))
    groups = list(dict.fromkeys((levels[level], None if row < 0 else row, change) for _, level, row, change in order))
    height = 0.8 / max(len(runs), 1)
    fig, ax = plt.subplots(figsize=(8.0, 0.9 + max(len(groups), 1) * max(0.5, 0.16 * len(runs))))
    lowest = 1.0
    for index, ((label, rs), (colour, ls)) in enumerate(zip(records.items(), styles(len(runs)))):
        worst = {}
        for r in rs:
            if r["peak_over_floor"] is not None:
                key = (r["level"], r["row"], r["change"])
                worst[key] = max(worst.get(key, 0.0), r["peak_over_floor"])
        y = [groups.index(key) - 0.4 + (index + 0.5) * height for key in worst]
        ax.barh(y, [ratio - 1.0 for ratio in worst.values()], height=height, left=1.0, color=colour,
                hatch=_HATCHES[ls], edgecolor="k", lw=0.3)
        ax.plot(list(worst.values()), y, "o", ms=3, color=colour, mec="k", mew=0.3)  # seen where a bar is not
        lowest = min([lowest, *worst.values()])
    ax.set_xscale("log")
    ax.set_xlim(left=0.5 * lowest)  # the floor's line in view
    ax.axvline(1.0, color="k", lw=0.8, ls=":")
    ax.set_yticks(range(len(groups)), [f"{event_label(level, kinds.get(level, ''), row)} "
                                       f"{'inserted' if change == 'insertion' else 'removed'}"
                                       for level, row, change in groups])
    ax.set_ylim(max(len(groups), 1) - 0.5, -0.5)
    if not groups:
        ax.text(0.5, 0.5, "no insertion nor removal in any run", transform=ax.transAxes, ha="center")
    ax.set_xlabel("peak ‖Δq̇‖/dt at the event / the run's noise floor (ratio, log scale)")
    ax.set_ylabel("event (level or row)")
    ax.grid(True, axis="x", which="major", lw=0.4, color="0.85")
    handles = [Patch(facecolor=colour, hatch=_HATCHES[ls], edgecolor="k", lw=0.3) for colour, ls in styles(len(runs))]
    ax.legend(handles, list(runs), loc="center left", bbox_to_anchor=(1.01, 0.5), ncols=1 if len(runs) <= 12 else 2,
              frameon=False)
    return fig


FIGURES: dict[str, Callable[..., Figure]] = {
    "image": image_figure,
    "velocity": velocity_figure,
    "acceleration": acceleration_figure,
    "error": error_figure,
    "activation": activation_figure,
    "secondary": secondary_figure,
    "levels": levels_figure,
    "joints": joints_figure,
    "jumps": jumps_figure,
}

_CAPTIONS = {
    "image": "Image-point trajectories in normalised coordinates, one panel per run: circles mark the start, "
             "crosses the desired positions; the solid rectangle is the image border, the dashed one the inner "
             "edge of the activation buffer (48): between the two, a point's h is between 0 and 1.",
    "velocity": "The command, one row per run: the camera twist (translation in cm/s, rotation in deg/s, camera "
                "frame){joints}. A discontinuous law shows as vertical jumps, chattering as a dense band.",
    "acceleration": "‖Δq̇‖/dt at each iteration, every run overlaid, log scale ({unit}); a discontinuity is a "
                    "spike one iteration wide, chattering a comb of spikes. Its maximum is the table's peak accel.",
    "error": "‖e‖ against time, every run overlaid, log scale; a straight line is the exponential decrease of "
             "the classical law, a plateau a run that does not converge.",
    "activation": "The activation h of each image point (both rows of a point share it), one panel per run: 1 in "
                  "view, 0 out of view or rejected, in between while the point crosses the buffer.",
    "secondary": "‖Pg‖/‖g‖, the share of the secondary motion g the command realises, every run overlaid; the "
                 "dotted line is the 0.5 above which an iteration counts as realising g.",
    "levels": "Each level of the stack, in priority order (one column each): above, its error over its active "
              "rows, √(Σ h_i e_i²), every run overlaid, log scale (a gap while no row is active; the level's own "
              "activation is left out, so a removed level's error drifts in view), with a marker at each of the "
              "run's insertions (▲) and removals (▼) of the whole level (filled) or of a row (hollow); below, "
              "the level's activation, its schedule. A run without a stack is drawn as its camera task.",
    "joints": "Each joint's position in its range, (q − q_lower)/(q_upper − q_lower), one panel per run: the solid "
              "lines at 0 and 1 are the joint limits{buffer}; a joint without a finite range is left out.",
    "jumps": "The velocity jump at each insertion and removal: per level (whole) or row and per insertion or "
             "removal, one bar per run from 1 (the dotted line) to the dot at the peak ‖Δq̇‖/dt over the event's "
             "transit (widened by the comparison's window) divided by the run's noise floor (the median ‖Δq̇‖/dt "
             "away from every transit), the largest over the run's occurrences (each one is in the events table), "
             "log scale. A dot near 1 is an event the command does not feel; a discontinuous law's jump stands "
             "orders of magnitude above.",
}


def caption(name: str, arm: bool, buffer: bool = False) -> str:
    """What figure ``name`` shows and how to read it, for a report's caption (``buffer``: the
    joints figure draws the joint-limit buffer); the time axis is common to the time
    series and cropped by :func:`time_span`."""
    text = _CAPTIONS[name].format(joints=", and the joint velocities (rad/s)" if arm else "",
                                  unit="rad/s², joint space" if arm else "camera twist, m/s² and rad/s² in one norm",
                                  buffer=", the dashed ones the inner edges of the joint-limit buffer" if buffer
                                  else "")
    if name == "error":
        return text + " Time in seconds, until every converging run has ‖e‖ below 1e-3 of its start."
    return text + (" Time in seconds, common to the time series, cropped to 1.5 x the last activation event (or "
                   "to convergence when no feature is activated)." if name not in ("image", "jumps") else "")
