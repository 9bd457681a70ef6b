"""The summary report: the three axes (continuity, secondary-task freedom, cost) for every
law x formulation x backend over every comparison run; ``DIR/summary/``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qpvfs.output import inside, staged_folder
from qpvfs.report.io import json_text
from qpvfs.report.tables import csv_text, markdown_table, page_header

__all__ = ["SUMMARY_COLUMNS", "summary_rows", "write_summary_report"]

#: key -> header of the summary table's columns, in order.
SUMMARY_COLUMNS = {
    "law": "law", "params": "params", "formulation": "formulation", "backend": "backend",
    "comparisons": "comparisons", "converged": "converged",
    "peak_acceleration": "worst peak accel", "event_peak_acceleration": "worst peak accel at events",
    "iterations_realised": "iters g realised (best)", "median_us": "median µs", "p95_us": "p95 µs (worst)",
}


def _law_key(m: dict) -> tuple[str, str, str, str]:
    params = ", ".join(f"{k}={v}" for k, v in sorted(m["params"].items()))
    return m["law"], params, m["formulation"], m["backend"]


def _summary_records(documents: Sequence[dict]) -> list[dict]:
    """One dict per law x formulation x backend (keys of :data:`SUMMARY_COLUMNS`), sorted."""
    groups: dict[tuple, list[dict]] = {}
    for document in documents:
        for m in document.get("runs", {}).values():
            groups.setdefault(_law_key(m), []).append(m)
    records = []
    for (law, params, formulation, backend), ms in sorted(groups.items()):
        costs = [m["cost"] for m in ms if m.get("cost")]
        records.append({
            "law": law, "params": params, "formulation": formulation, "backend": backend,
            "comparisons": len(ms),
            "converged": f"{sum(m['convergence']['converged'] for m in ms)}/{len(ms)}",
            "peak_acceleration": max(m["continuity"]["peak_acceleration"] for m in ms),
            "event_peak_acceleration": max(m["continuity"]["event_peak_acceleration"] for m in ms),
            "iterations_realised": max(m["freedom"]["iterations_realised"] for m in ms),
            "median_us": float(np.median([c["median_us"] for c in costs])) if costs else None,
            "p95_us": max(c["p95_us"] for c in costs) if costs else None,
        })
    return records


def summary_rows(documents: Sequence[dict]) -> tuple[list[str], list[list]]:
    """Header and rows of the summary table (the three axes for every law x formulation x
    backend, over every comparison run)."""
    return list(SUMMARY_COLUMNS.values()), [list(r.values()) for r in _summary_records(documents)]


def _name(r: dict) -> str:
    return f"{r['law']} ({r['params']}) {r['formulation']}" + (f" on {r['backend']}" if r["backend"] else "")


def write_summary_report(documents: Sequence[dict], out: Path, env: dict) -> dict:
    """``out/summary/``: continuity, secondary-task freedom and cost side by side."""
    records = _summary_records(documents)
    header, rows = list(SUMMARY_COLUMNS.values()), [list(r.values()) for r in records]
    reliable = [r for r in records if r["converged"] == f"{r['comparisons']}/{r['comparisons']}"] or records
    smooth = min(reliable, key=lambda r: r["peak_acceleration"])
    free = max(reliable, key=lambda r: r["iterations_realised"])
    document = {"comparison": "summary", "description": "The three axes side by side, every law x formulation x backend",
                "environment": env, "header": header, "rows": rows,
                "finding": (f"of the laws converging in every run, lowest worst-case peak accel: {_name(smooth)} "
                            f"({smooth['peak_acceleration']:.3g}); longest secondary task: {_name(free)} "
                            f"({free['iterations_realised']} iterations)")}
    with staged_folder(inside(out, "summary")) as folder:
        inside(folder, "metrics.json").write_text(json_text(document))
        inside(folder, "summary.csv").write_text(csv_text(header, rows))
        lines = page_header("Summary: continuity, freedom, cost", env) + [
            "Every run of every comparison in this folder, grouped by law, parameters, formulation and backend. "
            "Worst peak accel is the largest max ‖Δq̇‖/dt over the comparisons the law ran in; iterations with "
            "g realised count those with ‖Pg‖/‖g‖ > 0.5 (non-zero only in comparisons with a secondary task); "
            "cost is the law's own µs per iteration (median of the per-run medians, worst p95).", "",
            f"**Finding.** {document['finding']}.", "", markdown_table(header, rows), "",
            "Comparisons: " + ", ".join(f"[{d['comparison']}](../{d['comparison']}/report.md)" for d in documents) + ".",
        ]
        inside(folder, "report.md").write_text("\n".join(lines) + "\n")
    return document
