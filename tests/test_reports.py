"""Regression tests on continuity, convergence and freedom metrics: every bundled comparison
is re-run and compared with the golden data committed in ``reports/<name>/metrics.json``.

The comparison itself is pytest-regressions' ``ndarrays_regression`` with the tolerances
the metrics are registered with (:func:`qpvfs.metrics.tolerances`): the committed JSON is
turned into its expected-arrays file, the fresh run into the obtained arrays. To accept a
deliberate change, regenerate the reports with ``qpvfs report`` and commit them.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from qpvfs.comparison import bundled_comparisons, load_comparison, run_comparison, run_metrics
from qpvfs.metrics import tolerances

REPORTS = Path(__file__).resolve().parents[1] / "reports"

#: (metric, key) -> {"rtol", "atol"}, from the metrics registry (qpvfs.metrics.METRICS).
TOLERANCES = {path: dataclasses.asdict(tol) for path, tol in tolerances().items()}


def metric_arrays(runs: dict) -> dict[str, np.ndarray]:
    """One float array per metric, over the runs in order (None -> NaN, booleans -> 0/1)."""
    arrays = {}
    for group, name in TOLERANCES:
        values = [runs[label][group][name] for label in runs]
        arrays[f"{group}.{name}"] = np.array([np.nan if v is None else float(v) for v in values])
    return arrays


@pytest.mark.parametrize("name", [name for name, _ in bundled_comparisons()])
def test_metrics_match_the_committed_report(name, ndarrays_regression, tmp_path):
    golden = json.loads((REPORTS / name / "metrics.json").read_text())["runs"]
    comparison = load_comparison(name)
    fresh = {r.label: run_metrics(comparison, r) for r in run_comparison(comparison)}
    assert list(fresh) == list(golden)
    assert [m["status"] for m in fresh.values()] == [m["status"] for m in golden.values()]
    expected = tmp_path / f"{name}.npz"
    np.savez(expected, **metric_arrays(golden))
    ndarrays_regression.check(
        metric_arrays(fresh),
        fullpath=expected,
        tolerances={f"{group}.{metric}": tol for (group, metric), tol in TOLERANCES.items()},
    )


def test_every_bundled_comparison_has_a_committed_report():
    names = {name for name, _ in bundled_comparisons()}
    assert names and all((REPORTS / name / "report.md").is_file() for name in names)
    index = (REPORTS / "README.md").read_text()
    assert all(f"({name}/report.md)" in index for name in names | {"summary", "table1", "stack_table1"})
