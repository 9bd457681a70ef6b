"""One comparison's report: ``DIR/<name>/`` with ``report.md`` (header, finding, metrics
table, failed runs, for a stack comparison its insertions and removals, figures),
``metrics.json``, ``metrics.csv`` and the PNG figures."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from qpvfs.comparison import Comparison, run_metrics
from qpvfs.metrics import METRICS
from qpvfs.output import inside, staged_folder
from qpvfs.report.io import json_text
from qpvfs.report.refinement import REFINEMENT_FILES, read_refinement, refinement_lines
from qpvfs.report.sensitivity import CHAOTIC_MARK, chaotic_keys, chaotic_lines
from qpvfs.report.tables import (columns, csv_text, format_cell, markdown_table, metrics_rows, page_header,
                                 timing_columns, timings_header)
from qpvfs.sensitivity import load_sensitivity
from qpvfs.simulate import RunResult

__all__ = ["STACK_FIGURES", "TIE_RTOL", "finding", "tied", "write_comparison_report"]


#: Values within this relative distance of the best are a tie in a finding (1 %).
TIE_RTOL = 0.01
#: The figures drawn only in a stack comparison (one of whose runs has levels): every other
#: report stays as it was whatever its ``figures`` list (the default lists every figure).
STACK_FIGURES = ("levels", "joints", "jumps")


def tied(values: dict[str, float], best: float) -> list[str]:
    """The labels whose value is within :data:`TIE_RTOL` of ``best`` (relative), in order."""
    return [label for label, value in values.items() if abs(value - best) <= TIE_RTOL * abs(best)]


def _named(labels: list[str]) -> str:
    return labels[0] + (f" (tied within {TIE_RTOL:.0%} with {', '.join(labels[1:])})" if len(labels) > 1 else "")


def finding(runs: dict[str, dict]) -> str:
    """One line: how many converged; among those, the smoothest and roughest (peak accel),
    those chattering at events and the one realising g longest, values within
    :data:`TIE_RTOL` of the best named together as a tie."""
    converged = {label: m for label, m in runs.items() if m["convergence"]["converged"]}
    text = f"{len(converged)}/{len(runs)} runs converge"
    if not converged:
        return text
    peak = {label: m["continuity"]["peak_acceleration"] for label, m in converged.items()}
    low, high = min(peak.values()), max(peak.values())
    smooth, rough = tied(peak, low), tied(peak, high)
    text += f"; of those, smoothest {_named(smooth)} (peak accel {low:.3g})"
    if rough != smooth:
        text += f", roughest {_named(rough)} ({high:.3g}, {high / max(low, 1e-300):.3g}x)"
    chatter = {label: m["continuity"]["chattering_at_events"] for label, m in converged.items()}
    if most := max(chatter.values()):
        text += (f"; {sum(c > 0 for c in chatter.values())} chatter at events, most {_named(tied(chatter, most))} "
                 f"({most} reversals)")
    realised = {label: m["freedom"]["iterations_realised"] for label, m in converged.items()}
    most = max(realised.values())
    if most:
        text += f"; g realised longest by {_named(tied(realised, most))} ({most} iterations)"
    return text


def _figures(comparison: Comparison, results: list[RunResult], folder: Path) -> list[str]:
    """Draw the comparison's figures into ``folder`` as ``<name>.png``; their names."""
    from qpvfs.report.figures import FIGURES, save

    runs = {r.label: r.trajectory for r in results if r.iterations}
    camera, arm = comparison.scenario.camera, comparison.scenario.robot.kind != "free_camera"
    context = {"image": {"bounds": camera.bounds, "eps": camera.eps}, "velocity": {"arm": arm},
               "acceleration": {"arm": arm}, "levels": {"window": comparison.window},
               "jumps": {"window": comparison.window}}
    stack = _is_stack(runs.values())
    joints = stack and any({"q", "q_lower", "q_upper"} <= set(traj) for traj in runs.values())
    context["joints"] = {"buffer": _joint_buffer(comparison, runs)}
    names = []
    for name in comparison.figures:
        if ((name == "secondary" and comparison.scenario.secondary is None) or (name in STACK_FIGURES and not stack)
                or (name == "joints" and not joints)):
            continue
        save(FIGURES[name](runs, **context.get(name, {})), inside(folder, f"{name}.png"))
        names.append(name)
    return names


def _joint_buffer(comparison: Comparison, runs) -> np.ndarray | None:
    """The width (rad, per joint) of the scenario's ``joint_limits`` level's buffer, None
    without one: ``buffer`` x each joint's range."""
    spec = next((level for level in comparison.scenario.levels if level.kind == "joint_limits"), None)
    traj = next((t for t in runs.values() if "q_lower" in t), None)
    if spec is None or traj is None:
        return None
    return spec.params["buffer"] * (np.asarray(traj["q_upper"]) - np.asarray(traj["q_lower"]))


def _is_stack(trajectories) -> bool:
    """A stack comparison: one of its runs logs a stack's levels (:mod:`qpvfs.hierarchy`)."""
    return any("level_names" in traj for traj in trajectories)


def _events_section(results: list[RunResult], window: int, arm: bool) -> list[str]:
    """The Markdown lines of a stack comparison's events table: one row per run and insertion
    or removal (:func:`qpvfs.metrics.event_peaks`)."""
    from qpvfs.report.figures import stack_records

    records, kinds = stack_records({r.label: r.trajectory for r in results if r.iterations}, window)
    rows = [row for label, rs in records.items() for row in _event_rows(label, rs, kinds)]
    quiet = [label for label, rs in records.items() if not rs]
    return ["## Insertions and removals", "",
            markdown_table(["run", "level or row", "change", "t (s)", "peak accel", "peak / floor"], rows), "",
            "One row per insertion or removal: of a whole level (its activation leaving 0 until it reaches 1, "
            "or leaving 1 until it reaches 0) or of one of its rows (its weight, activation × h, doing so; a "
            "run without a stack: its camera task's h); t is that transit; partial: the weight went back (a "
            "row entering its buffer and leaving it again) or the run ended first. A row's repeated insertions "
            "(or removals) share a line: the first one's t, how many more, the largest peak. Peak accel is the "
            f"largest ‖Δq̇‖/dt over the transit widened by {window} iterations, {_accel_unit(arm)}; peak / floor "
            "divides it by the run's noise floor (the median ‖Δq̇‖/dt outside every widened transit; "
            "metrics.json's continuity.noise_floor): near 1, the command does not feel the change. A stack "
            "run's events are in its metrics.json too, one by one (continuity.stack_events)."
            + (f" No insertion nor removal in: {', '.join(quiet)}." if quiet else ""), ""]


def _event_rows(label: str, records: list[dict], kinds: dict[str, str]) -> list[list]:
    """The events table's rows of one run: a whole level's insertions and removals one by one,
    a row's of one change together (the first one's time, how many more, the largest peak)."""
    from qpvfs.report.figures import event_label

    groups: dict[object, list[dict]] = {}
    for index, r in enumerate(records):
        groups.setdefault(index if r["row"] is None else (r["level"], r["row"], r["change"], r["complete"]),
                          []).append(r)
    rows = []
    for first, *more in groups.values():
        worst = max([first, *more], key=lambda r: r["peak_acceleration"])
        span = f"{first['t_first']:.4g}" + (f" to {first['t_last']:.4g}" if first["last"] > first["first"] else "")
        change = first["change"] + ("" if all(r["complete"] for r in (first, *more)) else " (partial)")
        rows.append([label, event_label(first["level"], kinds.get(first["level"], ""), first["row"]), change,
                     span + (f" and {len(more)} more" if more else ""), worst["peak_acceleration"],
                     worst["peak_over_floor"]])
    return rows


def write_comparison_report(comparison: Comparison, results: list[RunResult], out: Path, env: dict) -> dict:
    """Write ``out/<name>/`` for one comparison and return its metrics document (whose runs
    also hold their machine-dependent metrics, e.g. ``cost``, which are written to
    ``timings.json`` and ``timings.md`` only)."""
    from qpvfs.report.figures import caption

    runs = {r.label: run_metrics(comparison, r) for r in results}
    document = {"comparison": comparison.name, "description": comparison.description,
                "scenario": comparison.scenario.name, "versions": env["versions"], "runs": runs,
                "finding": finding(runs)}
    machine = {name for name, metric in METRICS.items() if not metric.reproducible}
    reproducible = {**document, "runs": {label: {k: v for k, v in m.items() if k not in machine}
                                         for label, m in runs.items()}}
    header, rows = metrics_rows(runs)
    timing_header, timing_rows = metrics_rows(runs, timing_columns())
    arm = comparison.scenario.robot.kind != "free_camera"
    stack = _is_stack(r.trajectory for r in results if r.iterations)
    sensitivity = load_sensitivity(out)
    final = inside(out, comparison.name)
    refined = read_refinement(final)  # written by qpvfs refine: kept, and summarised below
    with staged_folder(final) as folder:
        for name in REFINEMENT_FILES if refined else ():
            shutil.copy2(final / name, folder / name)
        figures = _figures(comparison, results, folder)
        inside(folder, "metrics.json").write_text(json_text(reproducible))
        inside(folder, "metrics.csv").write_text(csv_text(header, rows))
        inside(folder, "timings.json").write_text(json_text(
            {"comparison": comparison.name, "environment": env,
             "runs": {label: {k: m.get(k) for k in sorted(machine)} for label, m in runs.items()}}))
        inside(folder, "timings.md").write_text("\n".join(timings_header(f"{comparison.name}: cost per iteration", env) + [
            "The law's own wall time per iteration on this machine, µs (median and 95th percentile over the run; "
            "not reproducible across machines). Metrics: [report.md](report.md).", "",
            markdown_table(timing_header, timing_rows, [None] + [c.format for c in timing_columns()]), ""]))
        lines = page_header(comparison.name, env) + [
            comparison.description, "",
            f"Scenario `{comparison.scenario.name}` ({comparison.scenario.description}); "
            f"dt = {comparison.scenario.dt} s, tolerance ‖e‖ < {comparison.scenario.tolerance}.", "",
            f"**Finding.** {document['finding']}.", "",
            "## Metrics", "", markdown_table(header, _marked(rows, chaotic_keys(sensitivity, comparison.name))), "",
            f"Peak accel is max ‖Δq̇‖/dt, {_accel_unit(arm)}; at events, over the buffer transits of "
            f"{_transits_text(stack)}, widened by {comparison.window} iterations. "
            "Chattering counts the reversals of q̇: (component, iteration) pairs where q̇_j turns back with "
            "steps larger than 1 % of the run's largest |q̇| component on both sides (a continuous command's "
            "steps shrink to 0 where it turns); at events, over the widened buffer transits. "
            "g counts as realised when ‖Pg‖/‖g‖ > 0.5. Saturated: the robot applied less "
            "than the command (velocity or position limits). Findings treat values within "
            f"{TIE_RTOL:.0%} of the best as a tie. The law's cost per iteration on the machine that "
            "ran this report: [timings.md](timings.md).", "",
            *chaotic_lines(sensitivity, comparison.name),
            *_failures(runs),
            *(_events_section(results, comparison.window, arm) if stack else []),
            *(_refinement_section(comparison.name, refined, arm) if refined else []),
            "## Figures", "",
        ]
        for number, name in enumerate(figures, 1):
            buffer = name == "joints" and any(level.kind == "joint_limits" for level in comparison.scenario.levels)
            lines += [f"![{name}]({name}.png)", "", f"*Figure {number}. {caption(name, arm, buffer)}*", ""]
        inside(folder, "report.md").write_text("\n".join(lines))
    return document


def _refinement_section(name: str, refined: list[dict], arm: bool) -> list[str]:
    """The dt refinement of ``qpvfs refine`` (refinement.csv, kept from the last run of it)."""
    return ["## dt refinement", "", f"From [refinement.csv](refinement.csv) (`qpvfs refine {name}`; "
            "[refinement.md](refinement.md)); not re-run by `qpvfs report`.", "",
            *refinement_lines(refined, arm)]


def _marked(rows: list[list], chaotic: dict[str, dict]) -> list[list[str]]:
    """The metrics table's cells as text, :data:`CHAOTIC_MARK` after each chaotic one."""
    keys = [None] + [".".join(c.path) for c in columns()]
    formats = [format_cell] + [c.format or format_cell for c in columns()]
    return [[f(value) + (CHAOTIC_MARK if key in chaotic.get(row[0], {}) else "")
             for f, key, value in zip(formats, keys, row)] for row in rows]


def _transits_text(stack: bool) -> str:
    """What the events of the metrics table are: the features' transits, and a stack's levels' and rows'."""
    if not stack:
        return "the features (from h leaving 0 or 1 to h reaching 0 or 1)"
    return ("the features and, on a stack run, of its levels and their rows (from a level's activation, or a row's "
            "weight activation × h, leaving 0 or 1 to its reaching 0 or 1)")


def _accel_unit(arm: bool) -> str:
    """The unit of peak accel: joint space on arms, the camera twist on the free camera."""
    if not arm:
        return "with q̇ the camera twist (m/s and rad/s in one norm, as in the papers' figures)"
    return "in joint space (rad/s²)"


def _failures(runs: dict[str, dict]) -> list[str]:
    """The runs that failed mid-way, each with its message, as Markdown lines."""
    failed = [f"- {label}: {m['message']}" for label, m in runs.items() if m.get("message")]
    return ["## Failed runs", "", *failed, ""] if failed else []
