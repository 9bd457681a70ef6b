"""``qpvfs bench``: the cost of every operator, law, solver path and closed-loop iteration
as a ratio to a calibration call, and the speed targets of issue 11.

Every row is timed in short batches interleaved with batches of the calibration,
``numpy.linalg.svd`` of an 8x6 matrix (:func:`qpvfs.timing.time_call`), in one process
pinned to one core where the OS allows it; its ``ratio`` (median over the median of the
interleaved calibration) is what the targets read (:mod:`~qpvfs.bench.targets`). Rows are
dicts with ``name``, ``median_us``, ``p95_us``, ``n_calls``, ``svd_us`` and ``ratio``; the
sections live in :mod:`~qpvfs.bench.operators`, :mod:`~qpvfs.bench.solvers`,
:mod:`~qpvfs.bench.closed_loop`, :mod:`~qpvfs.bench.hierarchy` (stacks of tasks) and
:mod:`~qpvfs.bench.first_call` (fresh interpreters);
``qpvfs bench --report`` adds the scaling sweeps of :mod:`~qpvfs.bench.report`.
"""

from __future__ import annotations

import platform
from collections.abc import Callable

import numpy as np

from qpvfs.bench.closed_loop import BENCH_CASES, closed_loop_bench
from qpvfs.bench.first_call import first_call_bench
from qpvfs.bench.hierarchy import depth_table, hierarchy_bench
from qpvfs.bench.operators import K, N, continuous_inverse_scaling, law_bench, operator_bench
from qpvfs.bench.solvers import solver_bench
from qpvfs.bench.targets import TARGETS, Target, check_targets, missed
from qpvfs.timing import CALIBRATION, environment, one_core, time_call

__all__ = [
    "BENCH_CASES",
    "SECTIONS",
    "TARGETS",
    "Target",
    "calibration_summary",
    "check_targets",
    "closed_loop_bench",
    "continuous_inverse_scaling",
    "first_call_bench",
    "format_check",
    "hierarchy_bench",
    "law_bench",
    "missed",
    "one_core",
    "operator_bench",
    "run",
    "solver_bench",
    "time_call",
]

#: (title, function returning its rows) of every section, in the order they run and print.
SECTIONS: tuple[tuple[str, Callable[[], list[dict]]], ...] = (
    ("operators", operator_bench),
    ("laws", law_bench),
    ("continuous inverse scaling", continuous_inverse_scaling),
    ("solvers", solver_bench),
    ("closed loop", closed_loop_bench),
    ("hierarchy", hierarchy_bench),
    ("first call", first_call_bench),
)


def calibration_summary(rows: list[dict]) -> dict:
    """The calibration over a run: what it is, the median, min and max (µs) of its
    per-row medians, and the environment it depends on (:func:`qpvfs.timing.environment`)."""
    svd = np.array([row["svd_us"] for row in rows if "svd_us" in row])
    spread = (float(np.median(svd)), float(svd.min()), float(svd.max())) if svd.size else (None, None, None)
    return {"call": CALIBRATION, **dict(zip(("median_us", "min_us", "max_us"), spread)), "environment": environment()}


def format_check(check: dict) -> str:
    """One target as a line: label, value, bound, met or missed."""
    sign = ">=" if check["at_least"] else "<="
    value = "not measured" if check["value"] is None else f"{check['value']:.2f} {check['unit']}"
    verdict = "met" if check["met"] else "missed"
    bound = f"{check['bound']:g}{' s' if check['unit'] == 's' else 'x'}"
    return f"{check['target']}: {value} (target {sign} {bound}) {verdict}{' (stretch)' if check['stretch'] else ''}"


def _table(title: str, rows: list[dict]):
    """A rich table of one section; the scaling section is pivoted to k x b."""
    from rich.table import Table

    if rows and "b" in rows[0]:
        table = Table(title=f"{title}: fast / reference, x svd")
        bs = sorted({row["b"] for row in rows})
        table.add_column("k")
        for b in bs:
            table.add_column(f"b={b}", justify="right")
        cell = {(row["k"], row["b"], row["name"].split()[1]): row["ratio"] for row in rows}
        for k in sorted({row["k"] for row in rows}):
            table.add_row(str(k), *(f"{cell[k, b, 'fast']:.2f} / {cell[k, b, 'reference']:.0f}" for b in bs))
        return table
    if rows and "x_depth1" in rows[0]:
        return depth_table(title, rows)
    if rows and "total_s" in rows[0]:
        table = Table(title=f"{title}: fresh interpreter, s")
        for column in ("name", "import qpvfs", "first iterations", "total", "process"):
            table.add_column(column, justify="left" if column == "name" else "right")
        for row in rows:
            table.add_row(row["name"], *(f"{row[key]:.2f}" for key in ("import_s", "first_calls_s", "total_s",
                                                                       "process_s")))
        return table
    table = Table(title=f"{title} (k={K}, n={N} unless named)")
    table.add_column("name")
    for column in ("x svd", "median µs", "p95 µs", "calls"):
        table.add_column(column, justify="right")
    for row in rows:
        table.add_row(row["name"], f"{row['ratio']:.2f}", f"{row['median_us']:.1f}", f"{row['p95_us']:.1f}",
                      str(row["n_calls"]))
    return table


def run(sections=SECTIONS, console=None) -> dict:
    """Run ``sections`` pinned to one core, print their tables, the calibration and the
    targets; returns ``{"machine", "calibration", "rows", "targets"}``."""
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import Progress

    console = console or Console()
    rows: list[dict] = []
    with one_core() as cpu, Progress(console=console, transient=True) as progress:
        task = progress.add_task("benchmarking", total=len(sections))
        for title, section in sections:
            progress.update(task, description=f"benchmarking {title}")
            rows += [{"section": title, **row} for row in section()]
            progress.advance(task)
    for title, _ in sections:
        console.print(_table(title, [row for row in rows if row["section"] == title]))
    calibration = calibration_summary(rows)
    env = calibration["environment"]
    timed = "no row timed" if calibration["median_us"] is None else (
        f"median {calibration['median_us']:.1f} µs (per-row medians {calibration['min_us']:.1f} to "
        f"{calibration['max_us']:.1f})")
    console.print(escape(f"calibration: {CALIBRATION}: {timed}; "
                         f"BLAS {env['blas']['blas']}; OpenBLAS at run time {env['openblas_runtime']}; "
                         f"environment {env['env']}"))
    console.print("pinned to CPU " + str(cpu) if cpu is not None else "not pinned: no CPU affinity on this OS")
    checks = check_targets(rows)
    for check in checks:
        style = "green" if check["met"] else ("yellow" if check["stretch"] else "red")
        console.print(f"[{style}]{escape(format_check(check))}[/{style}]")
    machine = {"python": platform.python_version(), "cpu": platform.processor() or platform.machine(),
               "pinned_cpu": cpu}
    return {"machine": machine, "calibration": calibration, "rows": rows, "targets": checks}
