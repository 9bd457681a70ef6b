"""Regression tests on the sweeps: the small sweep ``seed000_exp1_short`` (8 samples, 400
iterations, ``comparisons/sweeps/``) is re-run and compared with its committed tables in
``reports/sweeps/seed000_exp1_short/``: every metric of samples.csv, every statistic of
summary.csv and every paired comparison of pairs.csv.

Metric columns are compared with pytest-regressions' ``ndarrays_regression`` under the
tolerances the metrics are registered with (:func:`qpvfs.metrics.tolerances`); a quantile
or a bootstrap bound of a column is an order statistic of its values, so it takes the same
tolerance. Counts, statuses and pair verdicts (ties within that tolerance) are exact. To
accept a deliberate change, rerun ``qpvfs sweep seed000_exp1_short --out reports/sweeps``
into an emptied folder and commit its tables.
"""

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from qpvfs.metrics import tolerances
from qpvfs.sweep import plan_sweep, run_sweep
from qpvfs.sweep.command import load_sweep

NAME = "seed000_exp1_short"
COMMITTED = Path(__file__).resolve().parents[1] / "reports" / "sweeps" / NAME
TOLERANCES = {".".join(path): dataclasses.asdict(tol) for path, tol in tolerances().items()}
_EXACT = ("sample", "run", "law", "formulation", "backend", "status", "iterations", "samples", "errors", "successes",
          "run_a", "run_b", "metric", "pairs", "ties", "a_smoother", "b_smoother")


def _rows(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as file:
        return list(csv.DictReader(file))


def _metric(column: str) -> str | None:
    """The registered metric of a column: ``continuity.peak_acceleration.median_low`` ->
    ``continuity.peak_acceleration``; None for a column without one."""
    return next((m for m in TOLERANCES if column == m or column.startswith(m + ".")), None)


def _split(rows: list[dict]) -> tuple[list[tuple], dict[str, np.ndarray]]:
    """The exact cells (one tuple per row) and one float array per toleranced column."""
    columns = list(rows[0])
    exact = [tuple(row[c] for c in columns if c in _EXACT) for row in rows]
    floats = {c: np.array([_float(row[c]) for row in rows]) for c in columns if _metric(c)}
    return exact, floats


def _float(cell: str) -> float:
    """A cell as a float: empty -> NaN, a boolean -> 0/1."""
    return {"": np.nan, "false": 0.0, "true": 1.0}.get(cell) if cell in ("", "false", "true") else float(cell)


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    comparison, spec = load_sweep(NAME)
    return run_sweep(plan_sweep(comparison, spec), tmp_path_factory.mktemp("sweep"), jobs=1).folder


@pytest.mark.parametrize("table", ["samples", "summary", "pairs"])
def test_the_small_sweep_reproduces_its_committed_table(fresh, table, ndarrays_regression, tmp_path):
    golden, obtained = _rows(COMMITTED / f"{table}.csv"), _rows(fresh / f"{table}.csv")
    assert list(obtained[0]) == list(golden[0])  # the same columns in the same order
    (exact_golden, floats_golden), (exact_obtained, floats_obtained) = _split(golden), _split(obtained)
    assert exact_obtained == exact_golden
    expected = tmp_path / f"{table}.npz"
    np.savez(expected, **floats_golden)
    ndarrays_regression.check(floats_obtained, fullpath=expected,
                              tolerances={c: TOLERANCES[_metric(c)] for c in floats_obtained})


def test_the_committed_sweeps_state_their_samples_and_have_their_tables():
    """Every committed sweep folder holds the tables of a finished sweep and its report
    names N (the README quotes these reports)."""
    folders = sorted(p for p in COMMITTED.parent.iterdir() if p.is_dir())
    assert {p.name for p in folders} >= {"seed000_exp1", "seed000_exp2", "seed000_exp2_delay", "seed000_exp3",
                                          "seed003_case2", NAME}
    for folder in folders:
        for table in ("samples.csv", "summary.csv", "pairs.csv", "perturbations.csv", "report.md"):
            assert (folder / table).is_file(), f"{folder.name}/{table}"
        samples = {row["sample"] for row in _rows(folder / "samples.csv")}
        n = len(samples)
        assert samples == {str(i) for i in range(n)}
        assert f"samples N = {n}," in (folder / "report.md").read_text(encoding="utf-8")
