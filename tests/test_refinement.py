"""dt refinement (issue 24): a jump's peak grows as 1/dt, a continuous command's converges."""

from dataclasses import replace

import pytest

from qpvfs.cli import main
from qpvfs.comparison import load_comparison
from qpvfs.errors import DomainError
from qpvfs.refinement import Refined, refine, refined_comparison, slope, verdict
from qpvfs.report.refinement import read_refinement, write_refinement_report


def _rows(peaks, events=1):
    return [Refined("run", f, 0.01 / f, "converged", events, p, p * 0.01 / f) for f, p in zip((1, 2, 4), peaks)]


@pytest.mark.parametrize("peaks, expected", [
    ((10.0, 20.0, 40.0), ("jump", 1.0)),          # the peak doubles with each halving: a jump
    ((5.0, 5.0, 5.0), ("continuous", 0.0)),       # converged
    ((3.0, 3.3, 3.35), ("continuous", None)),     # converging
    ((10.0, 10.0 * 2**0.5, 20.0), ("undecided", 0.5)),
])
def test_the_verdict_reads_the_slope_of_the_peak_against_the_refinement(peaks, expected):
    got, fitted = verdict(_rows(peaks))
    assert got == expected[0]
    if expected[1] is not None:
        assert fitted == pytest.approx(expected[1], abs=1e-12)


def test_a_run_without_an_event_has_no_verdict():
    assert verdict(_rows((1.0, 2.0, 4.0), events=0)) == ("no event", None)
    assert verdict(_rows((0.0, 0.0, 0.0))) == ("no event", None)
    assert slope((1, 2), (0.0, 1.0)) is None


def test_a_refined_comparison_keeps_the_physical_horizon_and_window():
    comparison = load_comparison("seed000_exp1")
    fine = refined_comparison(comparison, 4)
    assert fine.scenario.dt == comparison.scenario.dt / 4
    assert fine.scenario.dt * fine.scenario.iterations == pytest.approx(comparison.scenario.dt * comparison.scenario.iterations)
    assert fine.window == 4 * comparison.window and fine.runs == comparison.runs
    short = refined_comparison(replace(comparison, iterations=100), 2)
    assert short.iterations == 200


@pytest.mark.parametrize("factors", [(1,), (1, 1), (0, 2), (1, 2.0), "1,2", (True, 2)])
def test_bad_factors_are_named(factors):
    with pytest.raises(DomainError, match=r"factors must be at least two distinct integers >= 1"):
        refine(load_comparison("seed000_exp1"), factors)


@pytest.fixture(scope="module")
def exp1():
    """Exp. 1's (17), (18), (19) at eta = 1e-3 and (43) over the first 6 s (the point enters at ~1.3 s)."""
    comparison = load_comparison("seed000_exp1")
    runs = tuple(run for run in comparison.runs if run.label in ("full_approx", "no_approx", "dls_eta1e-3",
                                                                  "continuous"))
    comparison = replace(comparison, runs=runs, iterations=600)
    return comparison, refine(comparison, (1, 2, 4))


def test_exp1_laws_17_and_18_jump_and_43_is_continuous(exp1):
    """The issue's requirement: seed 000 Exp. 1 at dt = 0.01, 0.005, 0.0025 s."""
    _, rows = exp1
    verdicts = {label: verdict([r for r in rows if r.run == label]) for label in
                ("full_approx", "no_approx", "dls_eta1e-3", "continuous")}
    assert verdicts["full_approx"][0] == verdicts["no_approx"][0] == "jump"
    assert verdicts["continuous"][0] == "continuous"
    for label in ("full_approx", "no_approx"):  # a jump: its size converges while its peak doubles
        jumps = [r.event_max_jump for r in rows if r.run == label]
        assert max(jumps) / min(jumps) < 1.2 and verdicts[label][1] > 0.9
    peaks = [r.event_peak_acceleration for r in rows if r.run == "continuous"]
    assert max(peaks) / min(peaks) < 1.2


def test_the_refinement_files_are_written_kept_by_the_report_and_summarised(exp1, tmp_path):
    from qpvfs.comparison import run_comparison
    from qpvfs.report.comparison import write_comparison_report
    from qpvfs.report.io import environment

    comparison, rows = exp1
    env = environment()
    folder = write_refinement_report(comparison, rows, tmp_path, env)
    read = read_refinement(folder)
    assert [(r["run"], r["factor"], r["event_peak_acceleration"]) for r in read] == [
        (r.run, float(r.factor), pytest.approx(r.event_peak_acceleration, rel=1e-12)) for r in rows]
    assert {r["run"]: r["verdict"] for r in read}["no_approx"] == "jump"
    text = (folder / "refinement.md").read_text()
    assert "| no_approx | jump |" in text and "the jumps peak above it by" in text
    short = replace(comparison, runs=comparison.runs[:1], iterations=50)
    write_comparison_report(short, run_comparison(short), tmp_path, env)  # replaces the folder
    assert read_refinement(folder) == read
    assert "## dt refinement" in (folder / "report.md").read_text()


def test_the_command_refuses_bad_factors_before_running(capsys):
    assert main(["refine", "seed000_exp1", "--factors", "1,x"]) == 2
    assert "--factors must be comma-separated integers" in capsys.readouterr().err
    assert main(["refine", "seed000_exp1", "--factors", "1"]) == 2
    assert "factors must be at least two distinct integers" in capsys.readouterr().err
