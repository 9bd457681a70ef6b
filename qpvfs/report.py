"""``qpvfs report``: run comparisons and write Markdown reports with figures and metrics.

For each comparison, ``DIR/<name>/`` receives ``report.md`` (header, metrics table,
figures), ``metrics.json``, ``metrics.csv`` and the PNG figures. ``DIR/table1/`` holds the
measured Table I, ``DIR/summary/`` the three axes side by side, and ``DIR/README.md``
indexes them with one line of findings each.

Writing is atomic per report: files go to a hidden staging folder that replaces the
previous report only once complete, so an interrupted run leaves the old one intact.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import shutil
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

from qpvfs import __version__
from qpvfs.comparison import Comparison, bundled_comparisons, load_comparison, run_comparison, run_metrics
from qpvfs.simulate import RunResult

__all__ = ["COLUMNS", "environment", "finding", "metrics_rows", "report", "write_comparison_report"]

#: Columns of a comparison's metrics table: (header, path into a run's metrics).
COLUMNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("law", ("law",)),
    ("formulation", ("formulation",)),
    ("backend", ("backend",)),
    ("status", ("status",)),
    ("iterations", ("iterations",)),
    ("final ‖e‖", ("convergence", "final_error")),
    ("iters to tol", ("convergence", "iterations_to_tol")),
    ("every |e_i| decreasing", ("convergence", "components_decreasing")),
    ("max ‖Δq̇‖", ("continuity", "max_jump")),
    ("peak accel", ("continuity", "peak_acceleration")),
    ("peak accel at events", ("continuity", "event_peak_acceleration")),
    ("oscillations", ("continuity", "oscillations")),
    ("iters g realised", ("freedom", "iterations_realised")),
    ("max ‖Pg‖/‖g‖", ("freedom", "realised_ratio_max")),
    ("median µs", ("cost", "median_us")),
    ("p95 µs", ("cost", "p95_us")),
)
_PACKAGES = ("numpy", "scipy", "pin", "proxsuite", "osqp", "qpsolvers", "casadi", "matplotlib")


def environment() -> dict:
    """qpvfs and solver versions, date (UTC) and CPU, for a report's header."""
    versions = {"qpvfs": __version__, "python": platform.python_version()}
    for package in _PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    return {"versions": versions, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "cpu": _cpu()}


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({os.cpu_count()} cores)"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} ({os.cpu_count()} cores)"


@contextmanager
def _staged(final: Path) -> Iterator[Path]:
    """A staging folder that replaces ``final`` on success; on failure ``final`` is untouched."""
    final.parent.mkdir(parents=True, exist_ok=True)
    staging, old = final.with_name(f".{final.name}.partial"), final.with_name(f".{final.name}.old")
    for leftover in (staging, old):
        shutil.rmtree(leftover, ignore_errors=True)
    staging.mkdir()
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if final.exists():
        final.rename(old)
    staging.rename(final)
    shutil.rmtree(old, ignore_errors=True)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _get(metrics: dict, keys: tuple[str, ...]):
    for key in keys:
        metrics = metrics.get(key) if isinstance(metrics, dict) else None
    return metrics


def _fmt(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def metrics_rows(runs: dict[str, dict]) -> tuple[list[str], list[list]]:
    """Header and raw rows (run label first) of the metrics table."""
    header = ["run"] + [name for name, _ in COLUMNS]
    return header, [[label] + [_get(m, keys) for _, keys in COLUMNS] for label, m in runs.items()]


def _markdown_table(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def _csv(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(["" if v is None else v for v in row] for row in rows)
    return buffer.getvalue()


def finding(runs: dict[str, dict]) -> str:
    """One line: how many converged, the smoothest and roughest runs, the freest one."""
    peak = {label: m["continuity"]["peak_acceleration"] for label, m in runs.items()}
    smooth, rough = min(peak, key=peak.get), max(peak, key=peak.get)
    converged = sum(m["convergence"]["converged"] for m in runs.values())
    text = (f"{converged}/{len(runs)} runs converge; smoothest {smooth} (peak accel {peak[smooth]:.3g}), "
            f"roughest {rough} ({peak[rough]:.3g}, {peak[rough] / max(peak[smooth], 1e-300):.3g}x)")
    realised = {label: m["freedom"]["iterations_realised"] for label, m in runs.items()}
    freest = max(realised, key=realised.get)
    if realised[freest]:
        text += f"; g realised longest by {freest} ({realised[freest]} iterations)"
    return text


def _figures(comparison: Comparison, results: list[RunResult], folder: Path) -> list[str]:
    import matplotlib.pyplot as plt

    from qpvfs.figures import FIGURES

    runs = {r.label: r.trajectory for r in results if r.iterations}
    camera = comparison.scenario.camera
    names = []
    for name in comparison.figures:
        if name == "secondary" and comparison.scenario.secondary is None:
            continue
        fig = FIGURES[name](runs, camera.bounds, camera.eps) if name == "image" else FIGURES[name](runs)
        fig.savefig(folder / f"{name}.png", dpi=72)
        plt.close(fig)
        names.append(name)
    return names


def _header(title: str, env: dict) -> list[str]:
    versions = ", ".join(f"{k} {v}" for k, v in env["versions"].items())
    return [f"# {title}", "", f"*{env['date']} — {env['cpu']}*", "", f"Versions: {versions}.", ""]


def write_comparison_report(comparison: Comparison, results: list[RunResult], out: Path, env: dict) -> dict:
    """Write ``out/<name>/`` for one comparison and return its metrics document."""
    runs = {r.label: run_metrics(comparison, r) for r in results}
    document = {"comparison": comparison.name, "description": comparison.description,
                "scenario": comparison.scenario.name, "environment": env, "runs": runs,
                "finding": finding(runs)}
    header, rows = metrics_rows(runs)
    with _staged(out / comparison.name) as folder:
        figures = _figures(comparison, results, folder)
        (folder / "metrics.json").write_text(json.dumps(document, indent=2, default=_json_default) + "\n")
        (folder / "metrics.csv").write_text(_csv(header, rows))
        lines = _header(comparison.name, env) + [
            comparison.description, "",
            f"Scenario `{comparison.scenario.name}` ({comparison.scenario.description}); "
            f"dt = {comparison.scenario.dt} s, tolerance ‖e‖ < {comparison.scenario.tolerance}.", "",
            f"**Finding.** {document['finding']}.", "",
            "## Metrics", "", _markdown_table(header, rows), "",
            "Peak accel is max ‖Δq̇‖/dt; at events, within "
            f"{comparison.window} iterations of a feature's h leaving or reaching 0 or 1. "
            "Oscillations count sign changes of q̇ components while a feature is in the buffer. "
            "g counts as realised when ‖Pg‖/‖g‖ > 0.5. The cost columns are the law's own "
            "time per iteration on this machine (not reproducible).", "",
            "## Figures", "",
        ] + [f"![{name}]({name}.png)\n" for name in figures]
        (folder / "report.md").write_text("\n".join(lines))
    return document


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _index(out: Path, entries: list[tuple[str, str, str]], env: dict) -> None:
    lines = _header("qpvfs reports", env) + [
        "Generated by `qpvfs report`; each folder holds report.md, metrics.json, metrics.csv and figures.", "",
        "| report | what it compares | finding |", "|---|---|---|",
    ] + [f"| [{name}]({name}/report.md) | {desc} | {text} |" for name, desc, text in entries]
    _write_atomic(out / "README.md", "\n".join(lines) + "\n")


def report(names: Sequence[str] | None = None, out: Path = Path("reports"), console=None) -> list[dict]:
    """Run the comparisons ``names`` (default: every bundled one) and write their reports."""
    from rich.console import Console
    from rich.progress import Progress

    console = console or Console()
    names = list(names) if names else [name for name, _ in bundled_comparisons()]
    comparisons = [load_comparison(name) for name in names]
    env = environment()
    documents = []
    with Progress(console=console, transient=True) as progress:
        task = progress.add_task("comparisons", total=sum(len(c.runs) for c in comparisons))
        for comparison in comparisons:
            def on_run(label, comparison=comparison):
                progress.update(task, description=f"{comparison.name}: {label}")
                progress.advance(task)

            results = run_comparison(comparison, on_run)
            documents.append(write_comparison_report(comparison, results, out, env))
            console.print(f"{comparison.name}: {documents[-1]['finding']}")
    entries = _merge_index(out, [(d["comparison"], d["description"], d["finding"]) for d in documents])
    _index(out, entries, env)
    console.print(f"wrote {len(documents)} reports and {out / 'README.md'}")
    return documents


def _merge_index(out: Path, entries: list[tuple[str, str, str]]) -> list[tuple[str, str, str]]:
    """The new entries plus those of the other reports already in ``out``."""
    fresh = {name for name, _, _ in entries}
    for path in sorted(out.glob("*/metrics.json")):
        document = json.loads(path.read_text())
        if document.get("comparison") not in fresh and "finding" in document:
            entries.append((document["comparison"], document.get("description", ""), document["finding"]))
    return sorted(entries)
