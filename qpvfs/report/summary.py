"""The summary report, ``DIR/summary/``: every run of every comparison, normalised within
its comparison, so that runs are only ever compared on the same comparisons.

A run is identified across comparisons by its law, parameters, formulation and backend.
For each metric of :data:`SUMMARY_METRICS`, the summary is a matrix run x comparison of
the ratio of the run's value to the best run's of that comparison (1 = the best, 2 =
twice as bad), both floored at the metric's resolution so that 0 / 0 reads 1. Headlines
rank only runs present in every comparison they rank (:func:`headline_groups`), over
at least :data:`HEADLINE_COMPARISONS` comparisons.
Timings (µs per iteration) are machine-dependent: they go to ``timings.json`` and
``timings.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qpvfs.output import inside, staged_folder
from qpvfs.report.comparison import TIE_RTOL, tied
from qpvfs.report.io import json_text
from qpvfs.report.tables import format_cell, lookup, markdown_table, page_header, timings_header

__all__ = ["HEADLINE_COMPARISONS", "SUMMARY_METRICS", "Normalised", "headline_groups", "normalised", "run_name",
           "write_summary_report"]


@dataclass(frozen=True)
class Normalised:
    """A metric of the summary: ``path`` into a run's metrics, whether lower is better, and
    its ``resolution`` (in its unit), the floor of both terms of the ratio."""

    key: str
    header: str
    path: tuple[str, str]
    lower_is_better: bool
    resolution: float


SUMMARY_METRICS = (
    Normalised("peak_acceleration", "peak accel", ("continuity", "peak_acceleration"), True, 1e-9),
    Normalised("event_peak_acceleration", "peak accel at events", ("continuity", "event_peak_acceleration"), True, 1e-9),
    Normalised("chattering", "chattering", ("continuity", "chattering"), True, 1.0),
    Normalised("iterations_to_tol", "iterations to tolerance", ("convergence", "iterations_to_tol"), True, 1.0),
    Normalised("iterations_realised", "iterations g realised", ("freedom", "iterations_realised"), False, 1.0),
)


def run_name(m: dict) -> str:
    """A run's name across comparisons: law (params) formulation [on backend]; a stack run's
    also names its levels and the kinds of its hard rows."""
    params = ", ".join(f"{k}={v}" for k, v in sorted(m["params"].items()))
    name = f"{m['law']} ({params}) {m['formulation']}" + (f" on {m['backend']}" if m["backend"] else "")
    if "levels" in m:
        kinds = [c["kind"] for c in m.get("constraints", ())]
        name += f" [{', '.join(m['levels'])}]" + (f" with hard {', '.join(kinds)}" if kinds else "")
    return name


def normalised(documents: Sequence[dict], metric: Normalised) -> dict[str, dict[str, float | None]]:
    """run name -> comparison -> the run's value over the best value of the comparison's
    converging runs (of all its runs when none converges: a run that never gets there is
    not a reference), both floored at the resolution; None: no value (iterations to
    tolerance of a run that did not converge)."""
    matrix: dict[str, dict[str, float | None]] = {}
    for document in documents:
        values = {run_name(m): lookup(m, metric.path) for m in document["runs"].values()}
        converged = [lookup(m, metric.path) for m in document["runs"].values() if m["convergence"]["converged"]]
        known = [v for v in (converged or values.values()) if v is not None]
        best = max(min(known) if metric.lower_is_better else max(known), metric.resolution) if known else 0.0
        for name, value in values.items():
            ratio = None if value is None else max(value, metric.resolution) / best
            if ratio is not None and not metric.lower_is_better:
                ratio = 1.0 / ratio
            matrix.setdefault(name, {})[document["comparison"]] = ratio
    return matrix


#: A headline holds over at least this many comparisons (fewer only when no group is that large).
HEADLINE_COMPARISONS = 4


def headline_groups(documents: Sequence[dict], least: int = HEADLINE_COMPARISONS) -> list[tuple[list[str], list[str]]]:
    """(comparisons, runs) groups for the headlines: every set of comparisons that two runs
    or more are all present in and that no larger set shares with the same runs (adding a
    comparison loses a run), over at least ``least`` comparisons (or the largest groups
    when none is that large); the largest first, then those with the most runs."""
    where: dict[str, set[str]] = {}
    for document in documents:
        for m in document["runs"].values():
            where.setdefault(run_name(m), set()).add(document["comparison"])
    sets = {frozenset(places) for places in where.values() if len(places) >= 2}
    while True:  # close under intersection: a shared subset of two runs' comparisons is a candidate
        more = {a & b for a in sets for b in sets if len(a & b) >= 2} - sets
        if not more:
            break
        sets |= more
    runs = {s: sorted(n for n, places in where.items() if s <= places) for s in sets}
    maximal = [s for s in sets if len(runs[s]) >= 2 and not any(s < t and runs[t] == runs[s] for t in sets)]
    if not maximal:
        return []
    size = min(least, max(map(len, maximal)))
    order = [d["comparison"] for d in documents]
    chosen = sorted((s for s in maximal if len(s) >= size),
                    key=lambda s: (-len(s), -len(runs[s]), sorted(order.index(c) for c in s)))
    return [([c for c in order if c in s], runs[s]) for s in chosen]


def _converged_everywhere(documents: Sequence[dict], comparisons: list[str], run: str) -> bool:
    return all(m["convergence"]["converged"] for d in documents if d["comparison"] in comparisons
               for m in d["runs"].values() if run_name(m) == run)


def _headline(documents: Sequence[dict], matrices: dict, comparisons: list[str], runs: list[str]) -> str:
    """One group's headline: among its runs converging in all its comparisons, the lowest
    worst ratio of peak accel and of chattering, and the longest secondary task."""
    ranked = [r for r in runs if _converged_everywhere(documents, comparisons, r)]
    text = (f"over {', '.join(comparisons)} ({len(runs)} runs present in all, {len(ranked)} converging in all"
            + (")" if ranked else "; none ranked)"))
    for key, what in (("peak_acceleration", "smoothest"), ("chattering", "least chattering"),
                      ("iterations_realised", "longest g realised")):
        worst = {r: max(matrices[key][r][c] for c in comparisons) for r in ranked}
        if not worst or (key == "iterations_realised" and not _any_realised(documents, comparisons)):
            continue
        best = tied(worst, min(worst.values()))
        ties = f" (tied within {TIE_RTOL:.0%} with {', '.join(best[1:])})" if len(best) > 1 else ""
        text += f"; {what}: {best[0]}{ties}, worst ratio {worst[best[0]]:.3g} to each comparison's best"
    return text


def _any_realised(documents: Sequence[dict], comparisons: list[str]) -> bool:
    return any(m["freedom"]["iterations_realised"] for d in documents if d["comparison"] in comparisons
               for m in d["runs"].values())


def _matrix_table(matrix: dict, comparisons: list[str], converged: dict) -> str:
    """Markdown of one matrix: a row per run, a column per comparison; † marks a run that
    did not converge there, – a comparison it is not in."""
    rows = []
    for run in sorted(matrix):
        cells = []
        for c in comparisons:
            if c not in matrix[run]:
                cells.append("–")
            else:
                value = matrix[run][c]
                cells.append(("nc" if value is None else format_cell(value)) + ("" if converged[run][c] else " †"))
        rows.append([run, *cells])
    return markdown_table(["run", *comparisons], rows, [str] * (1 + len(comparisons)))


def _timings(documents: Sequence[dict]) -> tuple[list[str], list[list]]:
    """Cost per run name: median of the per-comparison medians, worst p95 (µs)."""
    costs: dict[str, list[dict]] = {}
    for document in documents:
        for m in document["runs"].values():
            if m.get("cost"):
                costs.setdefault(run_name(m), []).append(m["cost"])
    rows = [[name, len(cs), float(np.median([c["median_us"] for c in cs])), max(c["p95_us"] for c in cs)]
            for name, cs in sorted(costs.items())]
    return ["run", "comparisons", "median µs", "p95 µs (worst)"], rows


def write_summary_report(documents: Sequence[dict], out: Path, env: dict) -> dict:
    """``out/summary/``: the normalised matrices (``report.md``, ``metrics.json``) and the
    law's own cost per iteration (``timings.md``, ``timings.json``)."""
    comparisons = [d["comparison"] for d in documents]
    matrices = {metric.key: normalised(documents, metric) for metric in SUMMARY_METRICS}
    converged = {}
    for document in documents:
        for m in document["runs"].values():
            converged.setdefault(run_name(m), {})[document["comparison"]] = m["convergence"]["converged"]
    headlines = [_headline(documents, matrices, cs, runs) for cs, runs in headline_groups(documents)]
    document = {"comparison": "summary", "description": "Every run normalised to the best run of each comparison",
                "versions": env["versions"], "comparisons": comparisons, "matrices": matrices,
                "converged": converged, "headlines": headlines, "finding": "; ".join(headlines) or "no shared runs"}
    header, rows = _timings(documents)
    with staged_folder(inside(out, "summary")) as folder:
        inside(folder, "metrics.json").write_text(json_text(document))
        inside(folder, "timings.json").write_text(json_text({"environment": env, "header": header, "rows": rows}))
        inside(folder, "timings.md").write_text("\n".join(timings_header("Summary: cost per iteration", env) + [
            "The law's own µs per iteration on this machine: median of the per-comparison medians, worst p95.", "",
            markdown_table(header, rows), ""]))
        lines = page_header("Summary: every run against the best of each comparison", env) + [
            "A run is a law with its parameters, formulation and backend. Each matrix below holds, for one "
            "metric, the run's value divided by the best value among the runs of that comparison (column) that "
            "converge (a run that never gets there is no reference; below 1 only for such a run): 1 is "
            "the best, 3 three times worse; for iterations g realised (higher is better) the best value divided "
            "by the run's. Both terms are floored at the metric's resolution (1e-9 for accelerations, 1 for "
            "counts), so 0 / 0 reads 1. – : the run is not in that comparison; † : it did not converge there; "
            "nc: no value (iterations to tolerance of a run that did not converge). Values compare runs of one "
            "comparison only; a headline ranks only the runs present in every comparison it names (each set of "
            f"at least {HEADLINE_COMPARISONS} comparisons that adding one more would leave with fewer runs), "
            f"converging in all of them, by their worst ratio over them, values within {TIE_RTOL:.0%} tied. "
            "Cost per iteration: [timings.md](timings.md).", "",
            "## Headlines", "", *[f"- {h}." for h in headlines], "",
        ]
        for metric in SUMMARY_METRICS:
            lines += [f"## {metric.header}", "", _matrix_table(matrices[metric.key], comparisons, converged), ""]
        lines += ["Comparisons: " + ", ".join(f"[{c}](../{c}/report.md)" for c in comparisons) + ".", ""]
        inside(folder, "report.md").write_text("\n".join(lines))
    return document
