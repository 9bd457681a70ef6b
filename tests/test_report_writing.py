"""Report writing: the files a report holds, and an interrupted run leaving the old one intact."""

import json

import pytest

import qpvfs.figures
from qpvfs.comparison import load_comparison, run_comparison
from qpvfs.report import environment, finding, write_comparison_report


@pytest.fixture(scope="module")
def case1():
    comparison = load_comparison("seed003_case1")
    return comparison, run_comparison(comparison)


def test_a_report_holds_its_tables_figures_and_metrics(case1, tmp_path):
    comparison, results = case1
    document = write_comparison_report(comparison, results, tmp_path, environment())
    folder = tmp_path / "seed003_case1"
    files = sorted(p.name for p in folder.iterdir())
    assert files == sorted(["report.md", "metrics.json", "metrics.csv"] + [f"{f}.png" for f in comparison.figures])
    text = (folder / "report.md").read_text()
    assert "Versions: qpvfs" in text and "| norm_switched | norm_switched | closed_form |" in text
    assert json.loads((folder / "metrics.json").read_text())["runs"].keys() == document["runs"].keys()
    csv_lines = (folder / "metrics.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(results) and csv_lines[0].startswith("run,law,formulation")


def test_an_interrupted_report_leaves_the_previous_one_intact(case1, tmp_path, monkeypatch):
    comparison, results = case1
    write_comparison_report(comparison, results, tmp_path, environment())
    before = (tmp_path / "seed003_case1" / "report.md").read_text()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setitem(qpvfs.figures.FIGURES, "error", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_comparison_report(comparison, results, tmp_path, {**environment(), "date": "later"})
    assert (tmp_path / "seed003_case1" / "report.md").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed003_case1"]  # no staging left


def test_finding_names_the_smoothest_converged_run():
    def run(peak, converged, realised=0):
        return {"continuity": {"peak_acceleration": peak}, "convergence": {"converged": converged},
                "freedom": {"iterations_realised": realised}}

    runs = {"a": run(0.01, False), "b": run(0.5, True, 30), "c": run(5.0, True)}
    assert finding(runs) == ("2/3 runs converge; of those, smoothest b (peak accel 0.5), roughest c (5, 10x); "
                             "g realised longest by b (30 iterations)")
