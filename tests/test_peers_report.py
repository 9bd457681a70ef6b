"""The peers report: its tables hold the peer comparisons' metrics, its cost ratios come from
the same timings, it is written only when the four peer comparisons ran, and a missing one
is named as skipped."""

import io
import json
from pathlib import Path

import pytest
from rich.console import Console

import qpvfs.report.index as index
from qpvfs.report import environment, report
from qpvfs.report.peers import PEER_COMPARISONS, cost_rows, reference, run_rows, write_peers_report
from qpvfs.report.tables import format_cell

REPORTS = Path(__file__).resolve().parents[1] / "reports"


def committed(name: str) -> dict:
    """A comparison's document as ``qpvfs report`` holds it: the committed metrics, with each
    run's cost from the committed timings."""
    document = json.loads((REPORTS / name / "metrics.json").read_text())
    timings = json.loads((REPORTS / name / "timings.json").read_text())["runs"]
    for label, m in document["runs"].items():
        m.update(timings[label])
    return document


@pytest.fixture(scope="module")
def documents():
    return [committed(name) for name in PEER_COMPARISONS]


def table_row(text: str, section: str, label: str) -> list[str]:
    """The cells of run ``label``'s row in the table of ``## section`` of a report's text."""
    body = text.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    line = next(line for line in body.splitlines() if line.startswith(f"| {label} |"))
    return [cell.strip() for cell in line.strip("|").split(" | ")]


def test_the_tables_hold_the_metrics_of_the_runs(documents, tmp_path):
    write_peers_report(documents, tmp_path, environment())
    text = (tmp_path / "peers" / "report.md").read_text()
    for document in documents:
        name = document["comparison"]
        for label, m in document["runs"].items():
            cells = table_row(text, f"[{name}]", label)
            c, f, v = m["continuity"], m["freedom"], m["convergence"]
            expected = [label, m["law"], m["formulation"], m["backend"], c["peak_acceleration"]]
            if name != "peers_case2":  # a comparison with events: the peak there too, – for a run without
                expected.append(c["event_peak_acceleration"] if c["events"] else None)
            expected += [c["chattering"], f["iterations_realised"], f["realised_ratio_max"], v["converged"],
                         v["iterations_to_tol"], v["final_error"]]
            assert cells == [format_cell(x) for x in expected]
    header = table_row(text, "[peers_case2_panda]", "run")
    assert header[4:6] == ["peak accel (rad/s²)", "peak accel at events (rad/s²)"]
    assert table_row(text, "[peers_case2_panda]", "classical")[5] == "–"  # no event in that run
    assert table_row(text, "[peers_case2]", "run")[4:6] == ["peak accel (twist/s)", "chattering (reversals)"]
    metrics = (tmp_path / "peers" / "metrics.json").read_text()
    assert "median_us" not in metrics and "µs" not in text  # costs only in the timings files
    assert sorted(p.name for p in (tmp_path / "peers").iterdir()) == [
        "cost.png", "metrics.json", "report.md", "timings.json", "timings.md"]
    assert "![cost](cost.png)" in (tmp_path / "peers" / "timings.md").read_text()


def test_the_cost_ratio_is_pinks_median_over_the_runs_from_the_same_timings(documents, tmp_path):
    document = write_peers_report(documents, tmp_path, environment())
    timings = json.loads((tmp_path / "peers" / "timings.json").read_text())["comparisons"]
    runs = documents[2]["runs"]  # peers_case2
    median = {label: m["cost"]["median_us"] for label, m in runs.items()}
    rows = {row[0]: row for row in timings["peers_case2"]["rows"]}
    assert rows["classical.wls.proxsuite"][5:] == [
        "classical.pink.qpsolvers-daqp", median["classical.pink.qpsolvers-daqp"] / median["classical.wls.proxsuite"],
        median["classical.wls.proxsuite"] / median["classical"]]
    # same law and parameters first: pink without its posture task is its own reference
    assert rows["classical.pink-no-posture.qpsolvers-daqp"][5:7] == ["classical.pink-no-posture.qpsolvers-daqp", 1.0]
    assert rows["norm"][5:7] == ["–", None]  # no pink run of that law
    assert reference(runs, "large_projection.hqp.proxsuite", "closed_form") == "large_projection"
    slower = [{**d, "runs": {label: {**m, "cost": {**m["cost"], "median_us": 2 * m["cost"]["median_us"]}}
                             for label, m in d["runs"].items()}} for d in documents]
    assert cost_rows(slower[2])[1] == [  # every cost twice: the ratios of one run unchanged
        [*row[:4], 2 * row[4], *row[5:]] for row in cost_rows(documents[2])[1]]
    assert "median_us" not in json.dumps(document)


def test_a_missing_peer_comparison_is_skipped_with_a_clear_line(documents, tmp_path):
    document = write_peers_report(documents[:3], tmp_path, environment())
    assert document["comparisons"] == list(PEER_COMPARISONS[:3]) and document["skipped"] == ["peers_case2_panda"]
    assert document["finding"].endswith("; skipped (not in this run): peers_case2_panda")
    text = (tmp_path / "peers" / "report.md").read_text()
    assert "- **peers_case2_panda: skipped**, not in this run" in text and "## [peers_case2_panda]" not in text
    assert "- **peers_case2_panda: skipped**" in (tmp_path / "peers" / "timings.md").read_text()


@pytest.mark.parametrize("names, written", [(PEER_COMPARISONS[:3], False), (PEER_COMPARISONS, True)])
def test_the_peers_report_is_written_only_when_the_four_comparisons_ran(names, written, tmp_path, monkeypatch):
    monkeypatch.setattr(index, "run_comparison", lambda comparison, on_run=None: comparison.name)
    monkeypatch.setattr(index, "write_comparison_report", lambda comparison, name, out, env: committed(name))
    console = Console(file=io.StringIO(), width=10_000)
    documents = report(list(names), tmp_path, console)
    assert (tmp_path / "peers").is_dir() is written
    assert console.file.getvalue().splitlines()[0].endswith(", then the peers report") is written
    assert [d["comparison"] for d in documents] == list(names) + ["peers"] * written
    index_text = (tmp_path / "README.md").read_text()
    assert ("| [peers](peers/report.md) |" in index_text) is written


def test_the_rows_of_a_comparison_without_events_have_no_event_column():
    document = committed("peers_case2")
    header, rows = run_rows(document, arm=False)
    assert "peak accel at events (twist/s)" not in header and len(rows[0]) == len(header)


def test_the_findings_compare_pink_with_its_counterpart_43_and_the_large_projection(documents, tmp_path):
    document = write_peers_report(documents, tmp_path, environment())
    exp1, case2 = documents[0]["runs"], documents[3]["runs"]
    peak = {label: m["continuity"]["peak_acceleration"] for label, m in exp1.items()}
    pink = min((label for label in exp1 if ".pink." in label), key=peak.get)
    ratio = peak[pink] / peak["continuous"]
    # (19) through pink adds its posture weight w² to eta² (docs/peers.md): not qpvfs's wls (19), 3 of 4 match
    assert document["finding"].startswith(f"peers_exp1: pink matches qpvfs's counterpart in 3/4 runs, (43) "
                                          f"{ratio:.3g}x smoother than pink's smoothest;")
    assert "dls_eta1e-3.pink.qpsolvers-daqp differs from dls_eta1e-3.wls.proxsuite (peak accel" in \
        document["findings"]["peers_exp1"]
    share = case2["classical.pink.qpsolvers-daqp"]["freedom"]["realised_ratio_max"]
    longest = case2["large_projection_adaptive"]["freedom"]["iterations_realised"]
    assert document["finding"].endswith(f"peers_case2_panda: pink matches qpvfs's counterpart in 2/2 runs, pink "
                                        f"realises at most {share:.2%} of g, large_projection_adaptive more than "
                                        f"half for {longest} iterations")


def test_a_run_of_none_of_the_peer_comparisons_writes_a_report_naming_them_all_skipped(tmp_path):
    document = write_peers_report([], tmp_path, environment())
    assert document["finding"] == "skipped (not in this run): " + ", ".join(PEER_COMPARISONS)
    assert sorted(p.name for p in (tmp_path / "peers").iterdir()) == [
        "metrics.json", "report.md", "timings.json", "timings.md"]
