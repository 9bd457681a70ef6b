"""Report writing: the files a report holds, and an interrupted run leaving the old one intact."""

import dataclasses
import json

import numpy as np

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
    assert files == sorted(["report.md", "metrics.json", "metrics.csv", "timings.json", "timings.md"]
                           + [f"{f}.png" for f in comparison.figures])
    text = (folder / "report.md").read_text()
    assert "Versions: qpvfs" in text and "| norm_switched | norm_switched | closed_form |" in text
    assert json.loads((folder / "metrics.json").read_text())["runs"].keys() == document["runs"].keys()
    csv_lines = (folder / "metrics.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(results) and csv_lines[0].startswith("run,law,formulation")
    header = next(line for line in text.splitlines() if line.startswith("| run |"))
    assert " every \\|e_i\\| decreasing |" in header  # a | in a header does not split the column
    assert len(header.replace("\\|", "").split("|")) - 2 == len(csv_lines[0].split(","))
    for number, name in enumerate(comparison.figures, 1):  # each figure followed by its caption
        assert f"![{name}]({name}.png)\n\n*Figure {number}. " in text


def test_regenerating_a_report_changes_only_its_timings(case1, tmp_path):
    comparison, results = case1
    env = environment()
    write_comparison_report(comparison, results, tmp_path / "one", env)
    slower = [dataclasses.replace(r, trajectory={**r.trajectory, "law_us": 2.0 * r.trajectory["law_us"]})
              for r in results]
    write_comparison_report(comparison, slower, tmp_path / "two", {**env, "date": "later", "cpu": "other"})
    one, two = tmp_path / "one" / "seed003_case1", tmp_path / "two" / "seed003_case1"
    changed = sorted(p.name for p in one.iterdir() if p.read_bytes() != (two / p.name).read_bytes())
    assert changed == ["timings.json", "timings.md"]
    timings = json.loads((two / "timings.json").read_text())
    assert timings["environment"]["cpu"] == "other" and "later" in (two / "timings.md").read_text()
    label = results[0].label
    assert timings["runs"][label]["cost"]["median_us"] == pytest.approx(2.0 * float(np.median(results[0].trajectory["law_us"])))
    metrics = (one / "metrics.json").read_text()
    assert "median_us" not in metrics and env["date"] not in metrics and env["cpu"] not in metrics


def test_an_interrupted_report_leaves_the_previous_one_intact(case1, tmp_path, monkeypatch):
    comparison, results = case1
    write_comparison_report(comparison, results, tmp_path, environment())
    before = (tmp_path / "seed003_case1" / "report.md").read_text()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setitem(qpvfs.report.figures.FIGURES, "error", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_comparison_report(comparison, results, tmp_path, {**environment(), "versions": {"qpvfs": "later"}})
    assert (tmp_path / "seed003_case1" / "report.md").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed003_case1"]  # no staging left


def test_finding_names_the_smoothest_converged_run():
    def run(peak, converged, realised=0, chatter=0):
        return {"continuity": {"peak_acceleration": peak, "chattering_at_events": chatter},
                "convergence": {"converged": converged}, "freedom": {"iterations_realised": realised}}

    runs = {"a": run(0.01, False, chatter=900), "b": run(0.5, True, 30), "c": run(5.0, True, chatter=157),
            "d": run(4.0, True, chatter=156)}
    assert finding(runs) == ("3/4 runs converge; of those, smoothest b (peak accel 0.5), roughest c (5, 10x); "
                             "2 chatter at events, most c (tied within 1% with d) (157 reversals); "
                             "g realised longest by b (30 iterations)")


def test_finding_names_values_within_one_percent_of_the_best_as_a_tie():
    def run(peak, realised=0):
        return {"continuity": {"peak_acceleration": peak, "chattering_at_events": 0}, "convergence": {"converged": True},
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


def test_the_index_links_the_sweeps_only_when_their_index_is_there(tmp_path):
    from qpvfs.report.index import _index

    link = "[sweeps/README.md](sweeps/README.md)"
    _index(tmp_path, [("a", "d", "f")], {"versions": {"qpvfs": "0"}})
    assert link not in (tmp_path / "README.md").read_text()
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "README.md").write_text("# qpvfs sweeps\n")
    _index(tmp_path, [("a", "d", "f")], {"versions": {"qpvfs": "0"}})
    assert (tmp_path / "README.md").read_text().rstrip().endswith(f"`qpvfs sweep`): {link}.")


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
    assert header.endswith(",iters saturated,effort") and first.endswith(f",{total!r}")
    table = (folder / "report.md").read_text().split("## Metrics")[1]
    assert " | iters saturated | effort |" in table and f" | {total:.4f} |\n" in table
    assert "| p95 µs |" in (folder / "timings.md").read_text() and "p95 µs" not in table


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


def _doc(name, **runs):
    """A comparison's document: label -> (peak accel, chattering, iterations realised, converged)."""
    def metrics(law, peak, chatter, realised, converged):
        return {"law": law, "params": {"gain": 0.5}, "formulation": "closed_form", "backend": "",
                "convergence": {"converged": converged, "iterations_to_tol": 100 if converged else None},
                "continuity": {"peak_acceleration": peak, "event_peak_acceleration": peak, "chattering": chatter},
                "freedom": {"iterations_realised": realised}}
    return {"comparison": name, "runs": {label: metrics(label, *values) for label, values in runs.items()}}


def test_the_summary_normalises_each_comparison_by_its_best_converging_run():
    from qpvfs.report.summary import SUMMARY_METRICS, normalised

    metric = {m.key: m for m in SUMMARY_METRICS}
    docs = [_doc("c1", a=(2.0, 0, 0, True), b=(8.0, 40, 0, True), slow=(0.5, 0, 0, False)),
            _doc("c2", a=(3.0, 0, 30, True), b=(1.0, 0, 60, True))]
    peak = normalised(docs, metric["peak_acceleration"])
    key = "{} (gain=0.5) closed_form".format
    assert peak[key("a")] == {"c1": 1.0, "c2": 3.0}
    assert peak[key("b")] == {"c1": 4.0, "c2": 1.0}
    assert peak[key("slow")] == {"c1": 0.25}  # not converging: no reference, below 1
    chatter = normalised(docs, metric["chattering"])
    assert chatter[key("a")] == {"c1": 1.0, "c2": 1.0}  # 0 / 0 reads 1 (floored at 1 count)
    assert chatter[key("b")]["c1"] == 40.0
    realised = normalised(docs, metric["iterations_realised"])  # higher is better: best / value
    assert realised[key("a")] == {"c1": 1.0, "c2": 2.0} and realised[key("b")]["c2"] == 1.0
    assert normalised(docs, metric["iterations_to_tol"])[key("slow")] == {"c1": None}


def test_summary_headlines_rank_only_runs_present_in_every_comparison_they_name(tmp_path):
    from qpvfs.report import environment, write_summary_report
    from qpvfs.report.summary import headline_groups

    docs = [_doc("c1", a=(2.0, 0, 0, True), b=(8.0, 0, 0, True), lucky=(0.1, 0, 0, True)),
            _doc("c2", a=(3.0, 0, 0, True), b=(1.0, 0, 0, True)),
            _doc("c3", a=(1.0, 0, 0, True), b=(1.01, 0, 0, True)),
            _doc("c4", solo=(1.0, 0, 0, True))]
    key = "{} (gain=0.5) closed_form".format
    assert headline_groups(docs) == [(["c1", "c2", "c3"], [key("a"), key("b")])]
    document = write_summary_report(docs, tmp_path, environment())
    (headline,) = document["headlines"]
    # worst ratios over c1..c3 (c1 against lucky's 0.1): a 20, b 80; lucky and solo are not ranked
    assert headline.startswith("over c1, c2, c3 (2 runs present in all, 2 converging in all); smoothest: "
                               f"{key('a')}, worst ratio 20 to each comparison's best")
    assert "lucky" not in headline and "solo" not in headline
    text = (tmp_path / "summary" / "report.md").read_text()
    assert f"| {key('lucky')} | 1 | – | – | – |" in text
    assert (tmp_path / "summary" / "timings.md").is_file()


def test_the_documented_comparison_example_loads_as_documented(tmp_path):
    import re
    from pathlib import Path

    docs = (Path(__file__).resolve().parents[1] / "docs" / "comparisons.md").read_text()
    block, sweep_block = re.findall(r"```toml\n(.*?)```", docs, flags=re.S)
    (tmp_path / "example.toml").write_text(block)
    comparison = load_comparison(tmp_path / "example.toml")
    labels = [run.label for run in comparison.runs]
    scenario = [run.label for run in comparison.scenario.runs]
    assert labels == scenario + ["clf", "no_approx.hqp.proxsuite", "no_approx.hqp.osqp",
                                 "continuous.hqp.proxsuite", "continuous.hqp.osqp"]
    assert (comparison.iterations, comparison.window, comparison.figures[-1]) == (800, 5, "activation")
    # the [sweep] section's example, appended to it, is a valid sweep of that comparison
    from math import radians

    from qpvfs.sweep.command import load_sweep

    (tmp_path / "example.toml").write_text(block + sweep_block)
    _, spec = load_sweep(tmp_path / "example.toml")
    assert (spec.samples, spec.seed, spec.iterations, spec.tolerance) == (100, 0, 400, 1e-3)
    assert spec.runs == ("no_approx", "continuous") and set(spec.runs) <= set(scenario)
    assert spec.initial == pytest.approx((0.02, 0.02, 0.05, radians(2), radians(2), radians(5)))


def test_headline_groups_keep_every_set_of_comparisons_that_adding_one_would_shrink():
    from qpvfs.report.summary import headline_groups

    row = (1.0, 0, 0, True)
    docs = [_doc("c1", a=row, b=row, c=row), _doc("c2", a=row, b=row, c=row), _doc("c3", a=row, b=row, c=row),
            _doc("c4", a=row, b=row), _doc("c5", c=row, d=row), _doc("c6", c=row, d=row)]
    key = "{} (gain=0.5) closed_form".format
    assert headline_groups(docs, least=3) == [(["c1", "c2", "c3", "c4"], [key("a"), key("b")]),
                                              (["c1", "c2", "c3"], [key("a"), key("b"), key("c")])]
    assert headline_groups(docs, least=4) == [(["c1", "c2", "c3", "c4"], [key("a"), key("b")])]
    assert headline_groups(docs, least=2)[-1] == (["c5", "c6"], [key("c"), key("d")])
    assert headline_groups([_doc("c1", a=row), _doc("c2", b=row)]) == []
