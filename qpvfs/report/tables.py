"""The tables of the reports: columns of a comparison's metrics table (the run's, then the
registered metrics'), cell formatting, Markdown and CSV text, page headers."""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence

from qpvfs.metrics import Column, metric_columns

__all__ = ["RUN_COLUMNS", "columns", "timing_columns", "csv_text", "format_cell", "lookup", "markdown_table", "metrics_rows",
           "page_header", "timings_header"]

#: The run's own columns of a comparison's metrics table, before the metrics'.
RUN_COLUMNS = tuple(Column(key, (key,)) for key in ("law", "formulation", "backend", "status", "iterations"))


def columns() -> tuple[Column, ...]:
    """Columns of a comparison's metrics table: the run's, then every registered metric's."""
    return RUN_COLUMNS + metric_columns()


def timing_columns() -> tuple[Column, ...]:
    """Columns of a comparison's timings table: the run's, then the machine-dependent metrics'."""
    return RUN_COLUMNS[:3] + metric_columns(reproducible=False)


def lookup(metrics: dict, path: Sequence[str]):
    """The value at ``path`` in a nested dict, None where a key is missing."""
    for key in path:
        metrics = metrics.get(key) if isinstance(metrics, dict) else None
    return metrics


def format_cell(value) -> str:
    """The default cell text: ``–`` for None, yes/no, floats to 3 significant digits."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def metrics_rows(runs: dict[str, dict], cols: Sequence[Column] | None = None) -> tuple[list[str], list[list]]:
    """Header and raw rows (run label first) of the metrics table (``cols``: default :func:`columns`)."""
    cols = columns() if cols is None else cols
    header = ["run"] + [column.header for column in cols]
    return header, [[label] + [lookup(m, column.path) for column in cols] for label, m in runs.items()]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence],
                   formats: Sequence[Callable[[object], str] | None] | None = None) -> str:
    """A Markdown table; ``formats`` holds one cell formatter per column (None: :func:`format_cell`);
    a ``|`` in a cell is escaped."""
    formats = [f or format_cell for f in formats] if formats else [format_cell] * len(header)
    lines = ["| " + " | ".join(map(_escape, header)) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_escape(f(v)) for f, v in zip(formats, row)) + " |" for row in rows]
    return "\n".join(lines)


def _escape(cell: str) -> str:
    """A cell's text with its ``|`` escaped, so that it does not split the Markdown row."""
    return cell.replace("|", "\\|")


def csv_text(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    """CSV of the raw values (None as an empty cell)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(["" if v is None else v for v in row] for row in rows)
    return buffer.getvalue()


def page_header(title: str, env: dict) -> list[str]:
    """The Markdown lines opening a report: title and versions (no date nor CPU, which are in
    its timings file, so that a report regenerated on an unchanged tree is unchanged)."""
    versions = ", ".join(f"{k} {v}" for k, v in env["versions"].items())
    return [f"# {title}", "", f"Versions: {versions}.", ""]


def timings_header(title: str, env: dict) -> list[str]:
    """The Markdown lines opening a timings file: title, date (UTC) and CPU."""
    return [f"# {title}", "", f"*{env['date']} — {env['cpu']}*", ""]
