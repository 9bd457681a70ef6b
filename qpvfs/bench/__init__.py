"""``qpvfs bench``: median cost of every operator, law, solver path and closed-loop
iteration, and the speed targets.

Times are medians over repeated batches of calls in one process, pinned to one core where
the OS allows it (the machines are shared and noisy: compare figures from one run only).
Each row is a dict with ``name``, ``median_us``, ``p95_us`` and ``n_calls``; the sections
live in :mod:`~qpvfs.bench.operators`, :mod:`~qpvfs.bench.solvers` and
:mod:`~qpvfs.bench.closed_loop`, the timing primitives in :mod:`qpvfs.timing`.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Callable
from pathlib import Path

from qpvfs.bench.closed_loop import BENCH_CASES, closed_loop_bench, closed_loop_targets
from qpvfs.bench.operators import K, N, continuous_inverse_scaling, law_bench, operator_bench, targets
from qpvfs.bench.solvers import solver_bench, solver_targets
from qpvfs.timing import one_core, time_call

__all__ = [
    "BENCH_CASES",
    "SECTIONS",
    "TARGETS",
    "closed_loop_bench",
    "closed_loop_targets",
    "continuous_inverse_scaling",
    "law_bench",
    "one_core",
    "operator_bench",
    "run",
    "solver_bench",
    "solver_targets",
    "targets",
    "time_call",
]

#: (title, function returning its rows) of every section, in the order they run and print.
SECTIONS: tuple[tuple[str, Callable[[], list[dict]]], ...] = (
    ("operators", operator_bench),
    ("laws", law_bench),
    ("continuous inverse scaling", continuous_inverse_scaling),
    ("solvers", solver_bench),
    ("closed loop", closed_loop_bench),
)
#: Functions turning all the rows into the speed targets' checks.
TARGETS = (targets, solver_targets, closed_loop_targets)


def _table(title: str, rows: list[dict]):
    """A rich table of one section; the scaling section is pivoted to k x b."""
    from rich.table import Table

    if rows and "b" in rows[0]:
        table = Table(title=f"{title}: fast / reference median µs")
        bs = sorted({row["b"] for row in rows})
        table.add_column("k")
        for b in bs:
            table.add_column(f"b={b}", justify="right")
        cell = {(row["k"], row["b"], row["name"].split()[1]): row["median_us"] for row in rows}
        for k in sorted({row["k"] for row in rows}):
            table.add_row(str(k), *(f"{cell[k, b, 'fast']:.0f} / {cell[k, b, 'reference']:.0f}" for b in bs))
        return table
    table = Table(title=f"{title}: µs per call (k={K}, n={N})")
    table.add_column("name")
    for column in ("median µs", "p95 µs", "calls"):
        table.add_column(column, justify="right")
    for row in rows:
        table.add_row(row["name"], f"{row['median_us']:.1f}", f"{row['p95_us']:.1f}", str(row["n_calls"]))
    return table


def run(out: Path | None = Path("bench.json")) -> dict:
    """Run every section, print the tables and targets, and write them as JSON to ``out``."""
    from rich.console import Console
    from rich.progress import Progress

    console = Console()
    rows: list[dict] = []
    with one_core() as cpu, Progress(console=console, transient=True) as progress:
        task = progress.add_task("benchmarking", total=len(SECTIONS))
        for title, section in SECTIONS:
            progress.update(task, description=f"benchmarking {title}")
            rows += [{"section": title, **row} for row in section()]
            progress.advance(task)
    console.print("pinned to CPU " + str(cpu) if cpu is not None else "not pinned: no CPU affinity on this OS")
    for title, _ in SECTIONS:
        console.print(_table(title, [row for row in rows if row["section"] == title]))
    checks = [check for target in TARGETS for check in target(rows)]
    for check in checks:
        mark = "[green]met[/green]" if check["met"] else "[red]missed[/red]"
        figure = f"ratio {check['ratio']:.1f}" if "ratio" in check else f"median {check['median_us']:.1f} µs"
        console.print(f"{check['target']}: {figure} {mark}")
    result = {
        "machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine(),
                    "pinned_cpu": cpu},
        "rows": rows,
        "targets": checks,
    }
    if out is not None:
        out.write_text(json.dumps(result, indent=2))
        console.print(f"wrote {out}")
    return result
