"""The report of a sweep: report.md holds the numbers of summary.csv and pairs.csv, a
sentence per significant pair, the same text whatever the engine; its figures."""

import csv

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from qpvfs.report.figures import MIN_FONT
from qpvfs.sweep import parse_sweep, plan_sweep, run_sweep
from qpvfs.sweep.report import ecdf_figure, headline, pair_sentence, report_text, success_figure, write_index
from qpvfs.sweep.statistics import wilson_interval
from test_sweep_engine import SWEEP, comparison  # noqa: F401 (the fixture)

RUNS = ["no_approx", "continuous"]


@pytest.fixture(scope="module")
def plan(comparison):  # noqa: F811
    return plan_sweep(comparison, parse_sweep({**SWEEP, "samples": 4, "runs": RUNS}), batch_size=2)


@pytest.fixture(scope="module")
def serial(plan, tmp_path_factory):
    folder = tmp_path_factory.mktemp("serial")
    return run_sweep(plan, folder, jobs=1), folder


def _csv(path):
    with open(path, newline="", encoding="utf-8") as file:
        return list(csv.DictReader(file))


def _g(cell):
    return f"{float(cell):.3g}"


def _pct(cell):
    return f"{100 * float(cell):.3g} %"


def _section(text, run):
    """The text of report.md under ``### run``, to the next heading."""
    return text.split(f"### {run}\n", 1)[1].split("\n#", 1)[0]


def test_report_md_holds_the_numbers_of_summary_and_pairs_csv(serial):
    result, folder = serial
    text = (folder / "report.md").read_text(encoding="utf-8")
    assert text.startswith("# Sweep of short: 4 perturbed samples of seed000_exp1\n")
    assert "samples N = 4, seed S = 4" in text and "horizon: 30 iterations of dt = 0.01 s (0.3 s)" in text
    assert "(0.02, 0.02, 0.05) m" in text and "(2, 2, 8) deg" in text and "pixel noise: none" in text
    summary = _csv(folder / "summary.csv")
    assert [row["run"] for row in summary] == RUNS
    for row in summary:
        section = _section(text, row["run"])
        rate = f"{_pct(row['success_rate'])} [{_pct(row['success_low'])}, {_pct(row['success_high'])}]"
        assert f"{row['successes']} of {row['samples']} samples converged: {rate}" in section
        assert "| peak ‖Δq̇‖/dt (m/s² and rad/s² in one norm) |" in section  # the free camera's twist
        assert "0 % [0 %, 49 %]" in section  # Wilson 0/4: [0, z²/(4 + z²)] = [0, 0.4899]
        for column in ("max_jump", "peak_acceleration", "event_peak_acceleration", "chattering"):
            for q in ("median", "p95"):
                key = f"continuity.{column}.{q}"
                assert f"{_g(row[key])} [{_g(row[key + '_low'])}, {_g(row[key + '_high'])}]" in section, key
    pairs = _csv(folder / "pairs.csv")
    assert [p["metric"] for p in pairs] == ["continuity.peak_acceleration", "continuity.event_peak_acceleration",
                                            "continuity.event_peak_over_floor"]
    for p in pairs[:2]:
        line = (f"| {p['run_a']} | {p['run_b']} | {p['pairs']} | {_pct(p['a_smoother'])} [{_pct(p['a_smoother_low'])}, "
                f"{_pct(p['a_smoother_high'])}] | {_pct(p['b_smoother'])} [{_pct(p['b_smoother_low'])}, "
                f"{_pct(p['b_smoother_high'])}] | {p['ties']} | {_g(p['p_value'])} | {_g(p['p_holm'])} |")
        assert line in text
    # no event within 30 iterations: no ratio to the noise floor, no pair, an empty row
    assert "| no_approx | continuous | 0 | – | – | 0 | 1 | 1 |" in text
    assert "![peak_acceleration.png](peak_acceleration.png)" in text and "*Figure 2. Success rate" in text
    assert (folder / "peak_acceleration.png").stat().st_size > 0 and (folder / "success.png").stat().st_size > 0


def test_report_md_is_the_same_on_joblib_and_rewritten_on_resume(serial, plan, tmp_path):
    text = (serial[1] / "report.md").read_bytes()
    run_sweep(plan, tmp_path, jobs=2)
    assert (tmp_path / "report.md").read_bytes() == text
    for name in ("report.md", "success.png"):  # a resumed sweep with every batch on disk writes them again
        (tmp_path / name).unlink()
    run_sweep(plan, tmp_path, jobs=1)
    assert (tmp_path / "report.md").read_bytes() == text and (tmp_path / "success.png").exists()
    assert not any(word in text.decode() for word in ("joblib", "wall", "jobs", "2026", "UTC"))


def _pair(a_smoother, b_smoother, p_holm, pairs=100, low=0.93, high=0.99, metric="continuity.peak_acceleration"):
    b_low, b_high = wilson_interval(round(b_smoother * pairs), pairs) if pairs else (None, None)
    return {"run_a": "continuous", "run_b": "no_approx", "metric": metric, "pairs": pairs, "a_smoother": a_smoother,
            "a_smoother_low": low, "a_smoother_high": high, "b_smoother": b_smoother, "b_smoother_low": b_low,
            "b_smoother_high": b_high, "ties": round(pairs * (1 - a_smoother - b_smoother)), "p_value": p_holm / 2,
            "p_holm": p_holm}


def test_a_significant_pair_has_its_sentence_and_a_non_significant_one_none():
    assert pair_sentence(_pair(0.97, 0.03, 1e-20)) == (
        "continuous is smoother than no_approx (peak acceleration) in 97 % [93 %, 99 %] of 100 paired samples "
        "(Holm p = 1e-20).")
    assert pair_sentence(_pair(0.97, 0.03, 0.05)) is not None  # Holm rejects at adjusted p <= 5 %
    assert pair_sentence(_pair(0.6, 0.4, 0.0501)) is None
    assert pair_sentence(_pair(0.0, 0.0, 1.0, pairs=0, low=None, high=None)) is None
    low, high = wilson_interval(95, 100)  # b smoother: b's own Wilson interval, b named first
    assert pair_sentence(_pair(0.02, 0.95, 1e-3, metric="continuity.event_peak_acceleration")) == (
        f"no_approx is smoother than continuous (peak acceleration at the activation events) in 95 % "
        f"[{100 * low:.3g} %, {100 * high:.3g} %] of 100 paired samples (Holm p = 0.001).")


def test_report_text_states_only_the_significant_pairs(plan, serial):
    summary = serial[0].summary
    significant, other = _pair(0.97, 0.03, 1e-20), _pair(0.55, 0.45, 0.7, metric="continuity.event_peak_acceleration")
    text = report_text(plan, summary, [significant, other], {})
    assert pair_sentence(significant) in text
    assert "(peak acceleration at the activation events) in" not in text
    assert text.count("No pair differs at 5 % after Holm's adjustment.") == 1


def _texts(fig):
    return [t for t in fig.findobj(lambda a: hasattr(a, "get_fontsize") and hasattr(a, "get_text")) if t.get_text()]


def test_the_ecdf_figure_steps_to_one_per_run_on_a_log_axis_when_values_span_decades():
    fig = ecdf_figure({"a": np.array([1.0, 10.0, 1000.0]), "b": np.array([3.0, 2.0]), "c": np.zeros(0)},
                      "peak ‖Δq̇‖/dt (rad/s²)")
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_xlabel() == "peak ‖Δq̇‖/dt (rad/s²)"
    assert ax.get_ylabel() == "fraction of samples (0 to 1)"
    a, b, c = ax.get_lines()
    np.testing.assert_array_equal(a.get_xdata(), [1.0, 10.0, 1000.0])
    np.testing.assert_array_equal(a.get_ydata(), [1 / 3, 2 / 3, 1.0])
    np.testing.assert_array_equal(b.get_xdata(), [2.0, 3.0])
    assert c.get_xdata().size == 0
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a (n = 3)", "b (n = 2)", "c (n = 0)"]
    assert len({(to_rgba(line.get_color()), line.get_linestyle()) for line in (a, b, c)}) == 3
    assert min(t.get_fontsize() for t in _texts(fig)) >= MIN_FONT
    assert ecdf_figure({"a": np.array([1.0, 50.0])}, "x (m)").axes[0].get_xscale() == "linear"
    assert ecdf_figure({"a": np.array([0.0, 1e3])}, "x (m)").axes[0].get_xscale() == "linear"  # a 0: no log


def test_the_success_figure_draws_each_wilson_interval():
    rows = [{"run": "a", "success_rate": 0.5, "success_low": 0.2, "success_high": 0.8},
            {"run": "b", "success_rate": 1.0, "success_low": 0.7, "success_high": 1.0}]
    fig = success_figure(rows)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "run" and ax.get_ylabel() == "success rate (%, 95 % Wilson interval)"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b"]
    bars = [c for c in ax.containers]
    assert [bar.lines[0].get_ydata().tolist() for bar in bars] == [[50.0], [100.0]]
    segments = [bar.lines[2][0].get_segments()[0][:, 1].tolist() for bar in bars]
    np.testing.assert_allclose(segments, [[20.0, 80.0], [70.0, 100.0]])
    assert bars[0].lines[2][0].get_linestyle() != bars[1].lines[2][0].get_linestyle()
    assert min(t.get_fontsize() for t in _texts(fig)) >= MIN_FONT


def _summary_row(run, successes, realised=None):
    low, high = wilson_interval(successes, 100)
    return {"run": run, "samples": 100, "success_rate": successes / 100, "success_low": low, "success_high": high,
            "freedom.iterations_realised.median": realised, "freedom.iterations_realised.median_low": realised,
            "freedom.iterations_realised.median_high": realised}


def test_the_headline_names_the_run_smoother_than_every_other_with_its_smallest_share():
    summary = [_summary_row("continuous", 95), _summary_row("no_approx", 100), _summary_row("full_approx", 100)]
    events = "continuity.event_peak_acceleration"
    pairs = [{**_pair(0.97, 0.03, 1e-20, metric=events)},  # continuous vs no_approx
             {**_pair(0.90, 0.10, 1e-10, low=0.82, high=0.95, metric=events), "run_b": "full_approx"},
             {**_pair(0.5, 0.5, 1.0, metric=events), "run_a": "no_approx", "run_b": "full_approx"}]
    line = headline(summary, pairs)
    assert line == ("converged: continuous 95 % [88.8 %, 97.8 %], no_approx 100 % [96.3 %, 100 %], full_approx 100 % "
                    "[96.3 %, 100 %]; smoothest (peak acceleration at the activation events): continuous, smoother than "
                    "each other run in at least 90 % [82 %, 95 %] of the paired samples (Holm p <= 1e-10)")
    twin = {**_pair(0.0, 0.02, 1.0, metric=events), "run_b": "continuous.hqp.proxsuite", "ties": 98}
    assert headline(summary, [*pairs, twin]) == line.replace(
        "at the activation events): continuous, ",
        "at the activation events): continuous (tied with continuous.hqp.proxsuite in 98 % of the samples), ")
    pairs[1]["p_holm"] = 0.2  # no longer significant against full_approx: no run dominates at the events,
    assert "no run is smoother than all others" in headline(summary, pairs)  # nor overall (no such pairs)
    summary[1] = _summary_row("no_approx", 100, realised=38.0)
    assert headline(summary, pairs).endswith("g realised longest by no_approx (median 38 [38, 38] iterations)")


def test_the_index_has_one_line_per_finished_sweep(serial, tmp_path):
    import shutil

    shutil.copytree(serial[1], tmp_path / "a")
    shutil.copytree(serial[1], tmp_path / "b")
    (tmp_path / "b" / "pairs.csv").unlink()  # unfinished: left out
    text = write_index(tmp_path).read_text(encoding="utf-8")
    rows = [line for line in text.splitlines() if line.startswith("| [")]
    assert rows == [f"| [a](a/report.md) | 4 | {headline(serial[0].summary, serial[0].pairs)} |"]
