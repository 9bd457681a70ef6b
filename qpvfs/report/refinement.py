"""``out/<comparison>/refinement.csv`` and ``refinement.md``: the dt refinement of a
comparison (:mod:`qpvfs.refinement`), written by ``qpvfs refine`` and kept, and summarised,
by the comparison's report."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from qpvfs.comparison import Comparison
from qpvfs.output import inside, out_folder, write_atomic
from qpvfs.refinement import CONTINUOUS_SLOPE, JUMP_SLOPE, Refined, verdicts
from qpvfs.report.tables import csv_text, format_cell, markdown_table, page_header

__all__ = ["REFINEMENT_FILES", "read_refinement", "refinement_lines", "write_refinement_report"]

#: the files ``qpvfs refine`` writes in a comparison's folder (kept by ``qpvfs report``)
REFINEMENT_FILES = ("refinement.csv", "refinement.md")
_HEADER = ["run", "factor", "dt", "status", "events", "event_peak_acceleration", "event_max_jump", "verdict", "slope"]


def write_refinement_report(comparison: Comparison, rows: list[Refined], out: Path, env: dict) -> Path:
    """Write ``out/<name>/refinement.csv`` (one row per run and dt) and ``refinement.md``;
    return the folder."""
    folder = out_folder(inside(out_folder(out), comparison.name))
    found = verdicts(rows)
    table = [[r.run, r.factor, r.dt, r.status, r.events, r.event_peak_acceleration, r.event_max_jump,
              *found[r.run]] for r in rows]
    write_atomic(inside(folder, "refinement.csv"), csv_text(_HEADER, table))
    arm = comparison.scenario.robot.kind != "free_camera"
    lines = page_header(f"{comparison.name}: dt refinement", env) + [
        f"{comparison.description}", "",
        f"Every run re-run at dt = {', '.join(f'{dt:g}' for dt in _dts(rows))} s over the same "
        f"{comparison.scenario.dt * (comparison.iterations or comparison.scenario.iterations):g} s "
        f"(`qpvfs refine {comparison.name}`; data: [refinement.csv](refinement.csv)).", "",
        *refinement_lines(read_refinement(folder), arm), ""]
    write_atomic(inside(folder, "refinement.md"), "\n".join(lines))
    return folder


def read_refinement(folder: Path) -> list[dict] | None:
    """The rows of ``folder/refinement.csv`` (numbers as floats), or None without one."""
    path = Path(folder) / "refinement.csv"
    if not path.is_file():
        return None
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    for row in rows:
        for key in ("factor", "dt", "events", "event_peak_acceleration", "event_max_jump", "slope"):
            row[key] = float(row[key]) if row[key] not in ("", "None") else None
    return rows


def refinement_lines(rows: list[dict], arm: bool) -> list[str]:
    """The Markdown of a refinement: the method, each run's event peak and jump at every dt
    with its verdict, and the headline ratio to the smoothest continuous run at every dt."""
    dts = sorted({row["dt"] for row in rows}, reverse=True)
    unit, jump_unit = ("rad/s²", "rad/s") if arm else ("mixed (m/s², rad/s²)", "mixed (m/s, rad/s)")
    by_run = {}
    for row in rows:
        by_run.setdefault(row["run"], {})[row["dt"]] = row
    first = {label: next(iter(runs.values())) for label, runs in by_run.items()}  # verdict and slope: per run
    header = ["run", "verdict", "slope"] + [f"peak at {dt:g} s" for dt in dts] + [f"jump at {dt:g} s" for dt in dts]
    table = [[label, first[label]["verdict"], first[label]["slope"]]
             + [runs[dt]["event_peak_acceleration"] if dt in runs else None for dt in dts]
             + [runs[dt]["event_max_jump"] if dt in runs else None for dt in dts] for label, runs in by_run.items()]
    lines = [
        f"Peak: the largest ‖Δq̇‖/dt at the run's events ({unit}; over the buffer transits widened by the same "
        f"physical window at every dt); jump: that peak × dt, ‖Δq̇‖ ({jump_unit}). The slope of log(peak) on "
        f"log(1/dt) is 1 where the command jumps (the peak grows as 1/dt, the jump stays) and 0 where it is "
        f"continuous (the peak converges): a slope ≥ {JUMP_SLOPE:g} is a **jump**, ≤ {CONTINUOUS_SLOPE:g} "
        f"**continuous**, in between undecided. A ratio of peaks between a jump and a continuous run grows as "
        f"1/dt: it is no headline; the jump is.", "",
        markdown_table(header, [[format_cell(c) if not isinstance(c, str) else c for c in row] for row in table]), ""]
    smooth = [label for label in by_run if first[label]["verdict"] == "continuous"]
    converging = [label for label in smooth if all(row["status"] == "converged" for row in by_run[label].values())]
    jumps = [label for label in by_run if first[label]["verdict"] == "jump"]
    pool = [label for label in converging or smooth if set(by_run[label]) >= set(dts)]
    if pool and jumps:
        best = {dt: min(pool, key=lambda label: by_run[label][dt]["event_peak_acceleration"]) for dt in dts}
        ratios = [f"`{label}` " + ", ".join(
            f"{by_run[label][dt]['event_peak_acceleration'] / by_run[best[dt]][dt]['event_peak_acceleration']:.3g}x"
            for dt in dts) for label in jumps if set(by_run[label]) >= set(dts)]
        which = "that converges at every dt" if converging else "(none converges at every dt)"
        lines += [f"At dt = {', '.join(f'{dt:g}' for dt in dts)} s the smoothest continuous run at events {which} is "
                  f"{', '.join(f'`{best[dt]}`' for dt in dts)}; the jumps peak above it by " + "; ".join(ratios)
                  + ".", ""]
    return lines


def _dts(rows: list[Refined]) -> list[float]:
    return sorted({row.dt for row in rows}, reverse=True)
