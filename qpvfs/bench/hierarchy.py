"""Cost of a stack of tasks (:mod:`qpvfs.hierarchy`) against its depth.

Each method at depth 1 to 4 (n = 7, 2 rows a level, one of them in the buffer, the last
level at activation 0.7, with g) in closed form and on its QP formulations, as the loop
calls it (``command_unchecked``), with the error cycling through 32 perturbations. Rows
carry ``ratio`` (to the calibration), ``x_depth1`` (the row's ratio over the same method's
closed form at depth 1) and ``sweep`` / ``size`` / ``series`` (the depth plot of
``qpvfs bench --report``).
"""

from __future__ import annotations

import itertools

import numpy as np

from qpvfs.backends import available_backends
from qpvfs.hierarchy import NATIVE_BACKEND, Level, get_stack
from qpvfs.timing import time_call

__all__ = ["CASES", "DEPTHS", "N", "depth_table", "hierarchy_bench", "stacks"]

N = 7
DEPTHS = (1, 2, 3, 4)
#: (method, formulation, backend) of the rows; the closed forms first (the references)
CASES = (
    ("classical", "closed_form", None), ("continuous", "closed_form", None),
    ("intermediate", "closed_form", None), ("weighted", "closed_form", None),
    ("classical", "hqp", "proxsuite"), ("continuous", "hqp", "proxsuite"), ("intermediate", "hqp", "proxsuite"),
    ("classical", "hqp", NATIVE_BACKEND), ("weighted", "wls", "proxsuite"),
)


def stacks(depth: int, seed: int = 0, count: int = 32):
    """``count`` seeded stacks of ``depth`` levels (their errors perturbed) and g (N,)."""
    rng = np.random.default_rng(seed + depth)
    J = [rng.standard_normal((2, N)) for _ in range(depth)]
    e = [rng.standard_normal(2) for _ in range(depth)]
    h = np.array([1.0, 0.5])
    out = [[Level(J[i], e[i] + 0.05 * rng.standard_normal(2), h, activation=0.7 if i == depth - 1 else 1.0)
            for i in range(depth)] for _ in range(count)]
    return out, rng.standard_normal(N)


def hierarchy_bench(depths=DEPTHS, cases=CASES, timing=None) -> list[dict]:
    """One row per case and depth (cases whose backend is not installed are skipped)."""
    rows, reference = [], {}
    for (method, formulation, backend), depth in itertools.product(cases, depths):
        if backend not in (None, NATIVE_BACKEND, *available_backends()):
            continue
        stack = get_stack(method, formulation, backend)
        levels, g = stacks(depth)
        cycle = itertools.cycle(levels)
        stack.command_unchecked(levels[0], g)  # the solver objects, outside the timing
        row = time_call(lambda: stack.command_unchecked(next(cycle), g), **(timing or {}))
        series = f"stack {stack.name}"
        if formulation == "closed_form" and depth == depths[0]:
            reference[method] = row["ratio"]
        rows.append({"name": f"{series} depth={depth}", "sweep": "depth", "size": depth, "series": series,
                     **row, "x_depth1": row["ratio"] / reference[method] if method in reference else None})
    return rows


def depth_table(title: str, rows: list[dict]):
    """The rich table of the section: x svd and x the closed form at depth 1."""
    from rich.table import Table

    table = Table(title=f"{title} (n={N}, 2 rows a level)")
    for column in ("name", "x svd", "x depth-1 closed form", "median µs"):
        table.add_column(column, justify="left" if column == "name" else "right")
    for row in rows:
        ratio = "–" if row["x_depth1"] is None else f"{row['x_depth1']:.2f}"
        table.add_row(row["name"], f"{row['ratio']:.2f}", ratio, f"{row['median_us']:.1f}")
    return table
