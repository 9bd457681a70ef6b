"""One comparison's report: ``DIR/<name>/`` with ``report.md`` (header, finding, metrics
table, failed runs, figures), ``metrics.json``, ``metrics.csv`` and the PNG figures."""

from __future__ import annotations

from pathlib import Path

from qpvfs.comparison import Comparison, run_metrics
from qpvfs.output import inside, staged_folder
from qpvfs.report.io import json_text
from qpvfs.report.tables import columns, csv_text, markdown_table, metrics_rows, page_header
from qpvfs.simulate import RunResult

__all__ = ["finding", "write_comparison_report"]


def finding(runs: dict[str, dict]) -> str:
    """One line: how many converged; among those, the smoothest, roughest and freest runs."""
    converged = {label: m for label, m in runs.items() if m["convergence"]["converged"]}
    text = f"{len(converged)}/{len(runs)} runs converge"
    if not converged:
        return text
    peak = {label: m["continuity"]["peak_acceleration"] for label, m in converged.items()}
    smooth, rough = min(peak, key=peak.get), max(peak, key=peak.get)
    text += (f"; of those, smoothest {smooth} (peak accel {peak[smooth]:.3g}), "
             f"roughest {rough} ({peak[rough]:.3g}, {peak[rough] / max(peak[smooth], 1e-300):.3g}x)")
    realised = {label: m["freedom"]["iterations_realised"] for label, m in converged.items()}
    freest = max(realised, key=realised.get)
    if realised[freest]:
        text += f"; g realised longest by {freest} ({realised[freest]} iterations)"
    return text


def _figures(comparison: Comparison, results: list[RunResult], folder: Path) -> list[str]:
    """Draw the comparison's figures into ``folder`` as ``<name>.png``; their names."""
    import matplotlib.pyplot as plt

    from qpvfs.report.figures import FIGURES

    runs = {r.label: r.trajectory for r in results if r.iterations}
    camera = comparison.scenario.camera
    names = []
    for name in comparison.figures:
        if name == "secondary" and comparison.scenario.secondary is None:
            continue
        fig = FIGURES[name](runs, camera.bounds, camera.eps) if name == "image" else FIGURES[name](runs)
        fig.savefig(inside(folder, f"{name}.png"), dpi=72)
        plt.close(fig)
        names.append(name)
    return names


def write_comparison_report(comparison: Comparison, results: list[RunResult], out: Path, env: dict) -> dict:
    """Write ``out/<name>/`` for one comparison and return its metrics document."""
    runs = {r.label: run_metrics(comparison, r) for r in results}
    document = {"comparison": comparison.name, "description": comparison.description,
                "scenario": comparison.scenario.name, "environment": env, "runs": runs,
                "finding": finding(runs)}
    header, rows = metrics_rows(runs)
    with staged_folder(inside(out, comparison.name)) as folder:
        figures = _figures(comparison, results, folder)
        inside(folder, "metrics.json").write_text(json_text(document))
        inside(folder, "metrics.csv").write_text(csv_text(header, rows))
        lines = page_header(comparison.name, env) + [
            comparison.description, "",
            f"Scenario `{comparison.scenario.name}` ({comparison.scenario.description}); "
            f"dt = {comparison.scenario.dt} s, tolerance ‖e‖ < {comparison.scenario.tolerance}.", "",
            f"**Finding.** {document['finding']}.", "",
            "## Metrics", "", markdown_table(header, rows, [None] + [c.format for c in columns()]), "",
            "Peak accel is max ‖Δq̇‖/dt; at events, over the buffer transits of the features "
            f"(from h leaving 0 or 1 to h reaching 0 or 1), widened by {comparison.window} iterations. "
            "Oscillations count sign changes of q̇ components while a feature is in the buffer. "
            "g counts as realised when ‖Pg‖/‖g‖ > 0.5. Saturated: the robot applied less "
            "than the command (velocity or position limits). The cost columns are the law's own "
            "time per iteration on this machine (not reproducible).", "",
            *_failures(runs),
            "## Figures", "",
        ] + [f"![{name}]({name}.png)\n" for name in figures]
        inside(folder, "report.md").write_text("\n".join(lines))
    return document


def _failures(runs: dict[str, dict]) -> list[str]:
    """The runs that failed mid-way, each with its message, as Markdown lines."""
    failed = [f"- {label}: {m['message']}" for label, m in runs.items() if m.get("message")]
    return ["## Failed runs", "", *failed, ""] if failed else []
