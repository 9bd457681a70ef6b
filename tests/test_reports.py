"""Regression tests on continuity, convergence and freedom metrics: every bundled comparison
is re-run and compared with the golden data committed in ``reports/<name>/metrics.json``.

Each quantity is compared within the tolerance its metric is registered with
(:func:`qpvfs.metrics.tolerances`), or, where the sensitivity probe measured rounding moving
it further (``reports/sensitivity.json``, :mod:`qpvfs.sensitivity`), within ten times the
spread it measured; a verdict that rounding flips is not compared. To accept a deliberate
change, regenerate the reports with ``qpvfs report`` and the probe with ``qpvfs sensitivity``,
and commit them.
"""

from pathlib import Path

import pytest

from qpvfs.comparison import bundled_comparisons, load_comparison, run_comparison, run_metrics
from qpvfs.sensitivity import committed_values, golden_mismatches, load_sensitivity, quantities

REPORTS = Path(__file__).resolve().parents[1] / "reports"
SENSITIVITY = load_sensitivity(REPORTS)


@pytest.mark.parametrize("name", [name for name, _ in bundled_comparisons()])
def test_metrics_match_the_committed_report(name):
    comparison = load_comparison(name)
    fresh = {r.label: quantities(run_metrics(comparison, r)) for r in run_comparison(comparison)}
    assert golden_mismatches(name, fresh, committed_values(REPORTS, name), SENSITIVITY) == []


def test_every_bundled_comparison_has_a_committed_report():
    names = {name for name, _ in bundled_comparisons()}
    assert names and all((REPORTS / name / "report.md").is_file() for name in names)
    index = (REPORTS / "README.md").read_text()
    assert all(f"({name}/report.md)" in index for name in names | {"summary", "table1", "stack_table1"})
