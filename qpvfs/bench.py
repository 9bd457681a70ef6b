"""``qpvfs bench``: median cost of every operator and law, and the speed targets as ratios.

Times are medians over repeated batches of calls in one process, pinned to one core where
the OS allows it (the machines are shared and noisy: compare figures from one run only).
Each row is a dict with ``name``, ``median_us``, ``p95_us`` and ``n_calls``.
"""

from __future__ import annotations

import json
import os
import platform
import timeit
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from qpvfs import operators
from qpvfs.activation import adaptive_gain, border_activation, switching_weight, transient
from qpvfs.laws import LAWS, get_law

__all__ = ["continuous_inverse_scaling", "law_bench", "operator_bench", "run", "targets", "time_call"]

K, N = 8, 6
#: Wall time of one batch of calls, s: long enough to swamp the timer, short enough to repeat.
BATCH_S = 2e-3


def time_call(fn: Callable[[], object], repeats: int = 15, batch_s: float = BATCH_S) -> dict:
    """Median and 95th percentile of the per-call time of ``fn``, in µs."""
    timer = timeit.Timer(fn)
    once = min(timer.repeat(repeat=3, number=1))
    number = max(1, int(batch_s / max(once, 1e-9)))
    if once > 0.05:  # slow calls (the literal Algorithms 1-2 at large k): fewer samples
        repeats = 3
    per_call = np.array(timer.repeat(repeat=repeats, number=number)) / number * 1e6
    return {
        "median_us": float(np.median(per_call)),
        "p95_us": float(np.percentile(per_call, 95)),
        "n_calls": number * repeats,
    }


def _problem(k: int = K, n: int = N, b: int = 2, seed: int = 0):
    """A seeded task: J (k, n), e (k,), h with b rows in the buffer, one row off, g (n,)."""
    rng = np.random.default_rng(seed)
    J, e, g = rng.standard_normal((k, n)), rng.standard_normal(k), rng.standard_normal(n)
    h = np.ones(k)
    h[:b] = np.linspace(0.2, 0.8, b)
    if b < k:
        h[-1] = 0.0
    return J, e, h, g


def operator_bench() -> list[dict]:
    """Every operator at k = 8, n = 6 (b = 2 for the activation-dependent ones)."""
    J, e, h, _ = _problem()
    s = np.random.default_rng(1).uniform(-0.45, 0.45, K)
    cases = {
        "numpy.linalg.pinv": lambda: np.linalg.pinv(J),
        "pinv": lambda: operators.pinv(J),
        "damped_pinv": lambda: operators.damped_pinv(J, 1e-3),
        "continuous_inverse": lambda: operators.continuous_inverse(J, h),
        "continuous_inverse_reference": lambda: operators.continuous_inverse_reference(J, h),
        "projector": lambda: operators.projector(J),
        "norm_projector": lambda: operators.norm_projector(J, e),
        "switched_projector": lambda: operators.switched_projector(J, 0.3 * e / np.linalg.norm(e), 0.1, 0.5),
        "transient": lambda: transient(0.01, 0.05),
        "border_activation": lambda: border_activation(s, (-0.5, 0.5, -0.5, 0.5), 0.05),
        "switching_weight": lambda: switching_weight(0.3, 0.1, 0.5),
        "adaptive_gain": lambda: adaptive_gain(0.3, 0.1, 0.5),
    }
    return [{"name": name, **time_call(fn)} for name, fn in cases.items()]


def law_bench() -> list[dict]:
    """Every closed-form law at k = 8, n = 6, b = 2, with a secondary task g."""
    J, e, h, g = _problem()
    rows = []
    for name in LAWS:
        law = get_law(name)
        rows.append({"name": f"law {name}", **time_call(lambda law=law: law(J, e, h, g))})
    return rows


def continuous_inverse_scaling(ks=range(4, 11), bs=range(0, 5)) -> list[dict]:
    """Fast and reference continuous inverse for each k and b: the cost follows b, not k."""
    rows = []
    for k in ks:
        for b in bs:
            J, _, h, _ = _problem(k=k, b=b)
            for impl, fn in (
                ("fast", operators.continuous_inverse),
                ("reference", operators.continuous_inverse_reference),
            ):
                timing = time_call(lambda fn=fn: fn(J, h))
                rows.append({"name": f"continuous_inverse {impl} k={k} b={b}", "k": k, "b": b, **timing})
    return rows


def targets(rows: list[dict]) -> list[dict]:
    """The foundation's speed targets, as ratios of medians from the same run."""
    t = {row["name"]: row["median_us"] for row in rows}
    fast, ref = t["continuous_inverse fast k=8 b=2"], t["continuous_inverse reference k=8 b=2"]
    return [
        {
            "target": "continuous_inverse (k=8, b=2) <= 5x numpy.linalg.pinv",
            "ratio": fast / t["numpy.linalg.pinv"],
            "met": fast / t["numpy.linalg.pinv"] <= 5.0,
        },
        {
            "target": "continuous_inverse (k=8, b=2) >= 100x faster than the reference",
            "ratio": ref / fast,
            "met": ref / fast >= 100.0,
        },
    ]


def _sections() -> list[tuple[str, Callable[[], list[dict]]]]:
    from qpvfs.simulate import closed_loop_bench
    from qpvfs.solver_bench import solver_bench

    return [
        ("operators", operator_bench),
        ("laws", law_bench),
        ("continuous inverse scaling", continuous_inverse_scaling),
        ("solvers", solver_bench),
        ("closed loop", closed_loop_bench),
    ]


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


@contextmanager
def one_core() -> Iterator[int | None]:
    """Pin this process to one of its CPUs for the duration (Linux); yields the CPU, or
    None where the OS has no affinity call. The previous affinity is restored."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    allowed = os.sched_getaffinity(0)
    cpu = min(allowed)
    os.sched_setaffinity(0, {cpu})
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, allowed)


def run(out: Path | None = Path("bench.json")) -> dict:
    """Run every section, print the tables and targets, and write them as JSON to ``out``."""
    from rich.console import Console
    from rich.progress import Progress

    console = Console()
    sections = _sections()
    rows: list[dict] = []
    with one_core() as cpu, Progress(console=console, transient=True) as progress:
        task = progress.add_task("benchmarking", total=len(sections))
        for title, section in sections:
            progress.update(task, description=f"benchmarking {title}")
            rows += [{"section": title, **row} for row in section()]
            progress.advance(task)
    console.print("pinned to CPU " + str(cpu) if cpu is not None else "not pinned: no CPU affinity on this OS")
    for title, _ in sections:
        console.print(_table(title, [row for row in rows if row["section"] == title]))
    from qpvfs.simulate import closed_loop_targets
    from qpvfs.solver_bench import solver_targets

    checks = targets(rows) + solver_targets(rows) + closed_loop_targets(rows)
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
