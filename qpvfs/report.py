"""``qpvfs report`` and ``qpvfs classify``: run comparisons and write Markdown reports.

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
from collections.abc import Sequence
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

from qpvfs import __version__
from qpvfs.comparison import Comparison, bundled_comparisons, load_comparison, run_comparison, run_metrics
from qpvfs.metrics import Column, metric_columns
from qpvfs.output import inside, out_folder, staged_folder, write_atomic
from qpvfs.simulate import RunResult

__all__ = [
    "COLUMNS",
    "TABLE_I_FORMULATIONS",
    "environment",
    "finding",
    "metrics_rows",
    "report",
    "summary_rows",
    "table1",
    "write_comparison_report",
    "write_summary_report",
    "write_table1_report",
]

#: The run's own columns of a comparison's metrics table, before the metrics'.
RUN_COLUMNS = tuple(Column(key, (key,)) for key in ("law", "formulation", "backend", "status", "iterations"))


def columns() -> tuple[Column, ...]:
    """Columns of a comparison's metrics table: the run's, then every registered metric's."""
    return RUN_COLUMNS + metric_columns()


def __getattr__(name: str):
    if name == "COLUMNS":  # computed on access, so that it follows the metrics registry
        return columns()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    cols = columns()
    header = ["run"] + [column.header for column in cols]
    return header, [[label] + [_get(m, column.path) for column in cols] for label, m in runs.items()]


def _markdown_table(header: Sequence[str], rows: Sequence[Sequence], formats: Sequence | None = None) -> str:
    """A Markdown table; ``formats`` holds one cell formatter per column (None: the default)."""
    formats = [f or _fmt for f in formats] if formats else [_fmt] * len(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(f(v) for f, v in zip(formats, row)) + " |" for row in rows]
    return "\n".join(lines)


def _csv(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(["" if v is None else v for v in row] for row in rows)
    return buffer.getvalue()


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
    import matplotlib.pyplot as plt

    from qpvfs.figures import FIGURES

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
    with staged_folder(inside(out, comparison.name)) as folder:
        figures = _figures(comparison, results, folder)
        inside(folder, "metrics.json").write_text(json.dumps(document, indent=2, default=_json_default) + "\n")
        inside(folder, "metrics.csv").write_text(_csv(header, rows))
        lines = _header(comparison.name, env) + [
            comparison.description, "",
            f"Scenario `{comparison.scenario.name}` ({comparison.scenario.description}); "
            f"dt = {comparison.scenario.dt} s, tolerance ‖e‖ < {comparison.scenario.tolerance}.", "",
            f"**Finding.** {document['finding']}.", "",
            "## Metrics", "", _markdown_table(header, rows, [None] + [c.format for c in columns()]), "",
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
    write_atomic(inside(out, "README.md"), "\n".join(lines) + "\n")


#: Formulations and backends of the measured Table I (closed form first).
TABLE_I_FORMULATIONS = (("closed_form", None), ("wls", "numpy"), ("hqp", "numpy"), ("hqp", "proxsuite"))


def table1(formulations=TABLE_I_FORMULATIONS) -> dict:
    """Measured Table I: rate and verdict per (formulation, backend), law and Jacobian class."""
    from qpvfs.classify import TABLE_I, TABLE_I_LAWS, classify, verdict
    from qpvfs.errors import QpvfsError

    measured = {}
    for formulation, backend in formulations:
        key = formulation if backend is None else f"{formulation}/{backend}"
        table = {}
        for law, params in TABLE_I_LAWS.items():
            try:
                rates = classify({law: params}, formulation=formulation, backend=backend)[law]
            except QpvfsError as err:  # e.g. a damping the backend cannot resolve
                table[law] = {"error": str(err)}
                continue
            table[law] = {cls: {"rate": rate, "verdict": verdict(rate), "paper": TABLE_I[law][cls]}
                          for cls, rate in rates.items()}
        measured[key] = table
    return measured


def _table1_markdown(measured: dict) -> list[str]:
    from qpvfs.classify import JACOBIAN_CLASSES

    classes = list(JACOBIAN_CLASSES)
    lines = []
    for key, table in measured.items():
        lines += [f"### {key}", "", "| law | " + " | ".join(classes) + " |", "|---|" + "---|" * len(classes)]
        for law, row in table.items():
            if "error" in row:
                lines.append(f"| {law} | " + " | ".join(["not run"] * len(classes)) + " |")
                continue
            cells = []
            for cls in classes:
                cell = row[cls]
                mark = "" if cell["verdict"] == cell["paper"] else " **≠ paper**"
                cells.append(f"{cell['verdict']} ({cell['rate']:.2g}){mark}")
            lines.append(f"| {law} | " + " | ".join(cells) + " |")
        notes = [f"- {law}: {row['error']}" for law, row in table.items() if "error" in row]
        lines += [""] + notes + ([""] if notes else [])
    return lines


def write_table1_report(out: Path, env: dict) -> dict:
    """``out/table1/``: the measured Table I next to the paper's, and the sweep figure (Fig. 1)."""
    import matplotlib.pyplot as plt

    from qpvfs.classify import CONTINUITY_THRESHOLD, TABLE_I, activation_sweep, non_redundant, redundant
    from qpvfs.figures import sweep_figure
    from qpvfs.laws import get_law

    measured = table1()
    agree = sum(cell["verdict"] == cell["paper"] for table in measured.values() for row in table.values()
                if "error" not in row for cell in row.values())
    total = sum(len(row) for table in measured.values() for row in table.values() if "error" not in row)
    closed = measured["closed_form"]
    closed_agree = all(cell["verdict"] == cell["paper"] for row in closed.values() for cell in row.values())
    document = {"comparison": "table1", "description": "Seed 000 Table I measured on constructed Jacobians, every formulation",
                "environment": env, "measured": measured,
                "finding": (f"closed form reproduces Table I {'exactly' if closed_agree else 'with differences'}; "
                            f"{agree}/{total} verdicts agree with the paper over all formulations")}
    rng = np.random.default_rng(0)
    with staged_folder(inside(out, "table1")) as folder:
        for name, make in (("non_redundant", non_redundant), ("redundant", redundant)):
            J, row = make(rng)
            e = rng.standard_normal(J.shape[0])
            sweeps = {}
            for law, params in (("no_approx", {}), ("dls", {"eta": 1e-6}), ("continuous", {})):
                hs = np.concatenate([np.logspace(0, -12, 400), [0.0]])
                sweeps[f"{law} {params or ''}".strip()] = (hs, activation_sweep(get_law(law, **params), J, e, row, hs))
            fig = sweep_figure(sweeps)
            fig.suptitle(f"adding a {name.replace('_', '-')} feature", fontsize=9)
            fig.savefig(inside(folder, f"sweep_{name}.png"), dpi=72)
            plt.close(fig)
        inside(folder, "metrics.json").write_text(json.dumps(document, indent=2) + "\n")
        paper = ["| law | " + " | ".join(TABLE_I["no_approx"]) + " |", "|---|" + "---|" * 4]
        paper += [f"| {law} | " + " | ".join(row.values()) + " |" for law, row in TABLE_I.items()]
        lines = _header("Table I, measured", env) + [
            "Each law is swept by moving one row's activation h from 1 to 0 (geometric grid to 1e-12, then 0) "
            "with the other rows active, on unit-row Jacobians of each class (`qpvfs.classify`). The rate is the "
            f"largest ‖Δq̇‖/Δh; a rate above {CONTINUITY_THRESHOLD:g} is called discontinuous. Cells give the "
            "verdict and the rate; (19) uses eta = 1e-6 as in the paper.", "",
            f"**Finding.** {document['finding']}.", "",
            "## The paper's Table I (with (43) continuous everywhere, Theorem 5.1)", "", *paper, "",
            "## Measured", "", *_table1_markdown(measured),
            "## Fig. 1: the sweeps behind the verdicts", "",
            "![non-redundant](sweep_non_redundant.png)", "", "![redundant](sweep_redundant.png)", "",
        ]
        inside(folder, "report.md").write_text("\n".join(lines))
    return document


def _law_key(m: dict) -> tuple[str, str, str, str]:
    params = ", ".join(f"{k}={v}" for k, v in sorted(m["params"].items()))
    return m["law"], params, m["formulation"], m["backend"]


def summary_rows(documents: Sequence[dict]) -> tuple[list[str], list[list]]:
    """The three axes for every law x formulation x backend, over every comparison run."""
    groups: dict[tuple, list[tuple[str, dict]]] = {}
    for document in documents:
        for m in document.get("runs", {}).values():
            groups.setdefault(_law_key(m), []).append((document["comparison"], m))
    header = ["law", "params", "formulation", "backend", "comparisons", "converged",
              "worst peak accel", "worst peak accel at events", "iters g realised (best)",
              "median µs", "p95 µs (worst)"]
    rows = []
    for key, entries in sorted(groups.items()):
        ms = [m for _, m in entries]
        costs = [m["cost"] for m in ms if m.get("cost")]
        rows.append([*key, len(ms), f"{sum(m['convergence']['converged'] for m in ms)}/{len(ms)}",
                     max(m["continuity"]["peak_acceleration"] for m in ms),
                     max(m["continuity"]["event_peak_acceleration"] for m in ms),
                     max(m["freedom"]["iterations_realised"] for m in ms),
                     float(np.median([c["median_us"] for c in costs])) if costs else None,
                     max(c["p95_us"] for c in costs) if costs else None])
    return header, rows


def write_summary_report(documents: Sequence[dict], out: Path, env: dict) -> dict:
    """``out/summary/``: continuity, secondary-task freedom and cost side by side."""
    header, rows = summary_rows(documents)
    reliable = [r for r in rows if r[5].split("/")[0] == r[5].split("/")[1]] or rows

    def name(r):
        return f"{r[0]} ({r[1]}) {r[2]}" + (f" on {r[3]}" if r[3] else "")

    smooth, free = min(reliable, key=lambda r: r[6]), max(reliable, key=lambda r: r[8])
    document = {"comparison": "summary", "description": "The three axes side by side, every law x formulation x backend",
                "environment": env, "header": header, "rows": rows,
                "finding": (f"of the laws converging in every run, lowest worst-case peak accel: {name(smooth)} "
                            f"({smooth[6]:.3g}); longest secondary task: {name(free)} ({free[8]} iterations)")}
    with staged_folder(inside(out, "summary")) as folder:
        inside(folder, "metrics.json").write_text(json.dumps(document, indent=2, default=_json_default) + "\n")
        inside(folder, "summary.csv").write_text(_csv(header, rows))
        lines = _header("Summary: continuity, freedom, cost", env) + [
            "Every run of every comparison in this folder, grouped by law, parameters, formulation and backend. "
            "Worst peak accel is the largest max ‖Δq̇‖/dt over the comparisons the law ran in; iterations with "
            "g realised count those with ‖Pg‖/‖g‖ > 0.5 (non-zero only in comparisons with a secondary task); "
            "cost is the law's own µs per iteration (median of the per-run medians, worst p95).", "",
            f"**Finding.** {document['finding']}.", "", _markdown_table(header, rows), "",
            "Comparisons: " + ", ".join(f"[{d['comparison']}](../{d['comparison']}/report.md)" for d in documents) + ".",
        ]
        inside(folder, "report.md").write_text("\n".join(lines) + "\n")
    return document


def report(names: Sequence[str] | None = None, out: Path = Path("reports"), console=None) -> list[dict]:
    """Run the comparisons ``names`` (default: every bundled one) and write their reports."""
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import Progress

    console = console or Console()
    every = not names
    names = list(names) if names else [name for name, _ in bundled_comparisons()]
    comparisons = [load_comparison(name) for name in names]
    out = out_folder(out)
    for comparison in comparisons:  # its folder's name, checked before any run
        inside(out, comparison.name)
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
            console.print(escape(f"{comparison.name}: {documents[-1]['finding']}"))
            for label, m in documents[-1]["runs"].items():
                if m.get("message"):
                    console.print(f"  [red]{label}[/]: {escape(m['message'])}")
    if every:
        documents.append(write_table1_report(out, env))
        documents.append(write_summary_report([d for d in documents if "runs" in d], out, env))
    entries = _merge_index(out, [(d["comparison"], d["description"], d["finding"]) for d in documents])
    _index(out, entries, env)
    console.print(f"wrote {len(documents)} reports and {out / 'README.md'}")
    return documents


def _merge_index(out: Path, entries: list[tuple[str, str, str]]) -> list[tuple[str, str, str]]:
    """The new entries plus those of the other reports already in ``out``."""
    fresh = {name for name, _, _ in entries}
    for path in sorted(out.glob("*/metrics.json")):
        try:
            document = json.loads(path.read_text())
        except (OSError, ValueError):  # not a report of ours: not indexed
            continue
        if isinstance(document, dict) and document.get("comparison") not in fresh and "finding" in document:
            entries.append((document["comparison"], document.get("description", ""), document["finding"]))
    return sorted(entries)
