"""Report writing: the files a report holds, and an interrupted run leaving the old one intact."""

import dataclasses
import json

import pytest

import qpvfs.report.figures
from qpvfs.comparison import load_comparison, run_comparison
from qpvfs.errors import DomainError, ScenarioError
from qpvfs.report import environment, finding, report, write_comparison_report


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

    monkeypatch.setitem(qpvfs.report.figures.FIGURES, "error", interrupted)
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


def test_finding_names_values_within_one_percent_of_the_best_as_a_tie():
    def run(peak, realised=0):
        return {"continuity": {"peak_acceleration": peak}, "convergence": {"converged": True},
                "freedom": {"iterations_realised": realised}}

    runs = {"wls": run(0.87599), "closed": run(0.876), "far": run(0.8853), "rough": run(33.9), "rough2": run(33.6)}
    assert finding(runs) == ("5/5 runs converge; of those, smoothest wls (tied within 1% with closed) "
                             "(peak accel 0.876), roughest rough (tied within 1% with rough2) (33.9, 38.7x)")
    assert finding({"a": run(0.0), "b": run(0.0)}) == "2/2 runs converge; of those, smoothest a (tied within 1% with b) (peak accel 0)"


def test_a_failed_run_is_reported_with_its_message(case1, tmp_path):
    comparison, results = case1
    failed = dataclasses.replace(results[0], status="diverged", message="iteration 3: SolverError [status 2]")
    document = write_comparison_report(comparison, [failed, *results[1:]], tmp_path, environment())
    label = results[0].label
    assert document["runs"][label]["message"] == "iteration 3: SolverError [status 2]"
    assert all("message" not in m for other, m in document["runs"].items() if other != label)
    text = (tmp_path / "seed003_case1" / "report.md").read_text()
    assert f"## Failed runs\n\n- {label}: iteration 3: SolverError [status 2]\n" in text


def test_report_checks_its_folder_and_names_before_running(tmp_path, monkeypatch):
    import qpvfs.report.index as module

    monkeypatch.setattr(module, "run_comparison", lambda *args: pytest.fail("ran before the checks"))
    (tmp_path / "file").write_text("keep")
    with pytest.raises(DomainError, match=r"^out '.*file': expected a folder; found a file$"):
        report(["seed003_case1"], tmp_path / "file")
    dots = tmp_path / "...toml"  # a comparison named ".."
    dots.write_text('scenario = "seed003_case1"\n')
    with pytest.raises(DomainError, match=r"^file name '\.\.' in .*out: expected one file name"):
        report([str(dots)], tmp_path / "out")
    assert (tmp_path / "file").read_text() == "keep" and list((tmp_path / "out").iterdir()) == []


def test_the_index_skips_what_is_not_a_report(tmp_path):
    from qpvfs.report.index import _merge_index

    for name, text in (("garbage", "{not json"), ("list", "[1, 2]"), ("ok", '{"comparison": "ok", "finding": "f"}')):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(text)
    (tmp_path / "latin1").mkdir()
    (tmp_path / "latin1" / "metrics.json").write_bytes(b'{"comparison": "\xe9"}')
    assert _merge_index(tmp_path, []) == [("ok", "", "f")]


def test_a_comparison_file_that_is_not_utf8_is_named(tmp_path):
    path = tmp_path / "c.toml"
    path.write_bytes(b'description = "\xe9"\nscenario = "seed003_case1"\n')
    with pytest.raises(ScenarioError, match=r"^c\.toml: not a UTF-8 text file \(byte 15: invalid continuation byte\)$"):
        load_comparison(path)


def test_a_registered_metric_is_computed_reported_and_checked(case1, tmp_path, monkeypatch):
    import numpy as np

    import qpvfs.metrics
    from qpvfs.metrics import Metric, Tolerance, Value, register_metric, summarize, tolerances
    from qpvfs.report import COLUMNS

    monkeypatch.setattr(qpvfs.metrics, "METRICS", dict(qpvfs.metrics.METRICS))  # restored after the test

    def effort(traj, tol, window):
        return {"total": float(np.abs(traj["qdot"]).sum()), "unreported": 1}

    register_metric(Metric("effort", effort, (Value("total", "effort", Tolerance(1e-6, 0.0), "{:.4f}".format),)))
    with pytest.raises(DomainError, match=r"^metric 'effort': already registered$"):
        register_metric(Metric("effort", effort, ()))
    from qpvfs.report import COLUMNS as after

    assert after[:-1] == COLUMNS and after[-1] == ("effort", ("effort", "total"), after[-1].format)
    assert tolerances()["effort", "total"] == Tolerance(1e-6, 0.0)
    comparison, results = case1
    traj = results[0].trajectory
    total = float(np.abs(traj["qdot"]).sum())
    assert summarize(traj, comparison.scenario.tolerance)["effort"] == {"total": total, "unreported": 1}
    write_comparison_report(comparison, results, tmp_path, environment())
    folder = tmp_path / "seed003_case1"
    document = json.loads((folder / "metrics.json").read_text())
    assert document["runs"][results[0].label]["effort"]["total"] == pytest.approx(total, rel=1e-15)
    header, first = (folder / "metrics.csv").read_text().splitlines()[:2]
    assert header.endswith(",p95 µs,effort") and first.endswith(f",{total!r}")
    table = (folder / "report.md").read_text().split("## Metrics")[1]
    assert " | p95 µs | effort |" in table and f" | {total:.4f} |\n" in table


def test_a_run_with_constraints_records_them_and_keeps_them(tmp_path):
    """A run's constraints are part of what it is: metrics.json names them (absent when none)."""
    from qpvfs.comparison import run_metrics

    (tmp_path / "c.toml").write_text(
        'description = "visibility as a constraint"\nscenario = "seed003_case1"\niterations = 5\n'
        'figures = []\n\n[[runs]]\nlabel = "classical_in_view"\nlaw = "classical"\n'
        'formulation = "wls"\nbackend = "proxsuite"\n'
        'constraints = [{ kind = "visibility", bounds = [-0.3, 0.3, -0.3, 0.3] }]\n')
    comparison = load_comparison(tmp_path / "c.toml")
    results = {r.label: r for r in run_comparison(comparison)}
    constrained = run_metrics(comparison, results["classical_in_view"])
    assert constrained["constraints"] == [{"kind": "visibility", "bounds": [-0.3, 0.3, -0.3, 0.3]}]
    assert "constraints" not in run_metrics(comparison, results["classical"])
    s = results["classical_in_view"].trajectory["s"]
    assert results["classical_in_view"].status != "diverged" and s.shape[0] == 5
