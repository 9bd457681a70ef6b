"""The benchmark's arithmetic: interleaved timing on fake clocks, the targets, ``--check``,
the fits and the report's writing (the timings themselves are a command, not a test)."""

import json
import os

import numpy as np
import pytest

import qpvfs.bench as bench
from qpvfs.bench import (BENCH_CASES, TARGETS, Target, check_targets, closed_loop, first_call, missed, one_core,
                         solvers, time_call)
from qpvfs.bench.closed_loop import buffer_case
from qpvfs.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE, main
from qpvfs.simulate import simulate


class FakeClock:
    """A clock that only the timed calls advance: a call of cost c (s) adds ``scale`` c."""

    def __init__(self):
        self.now, self.scale, self.log = 0.0, 1.0, []

    def __call__(self):
        return self.now

    def costing(self, cost: float, tag: str):
        def call():
            self.now += self.scale * cost
            self.log.append(tag)
        return call


def test_time_call_is_the_ratio_of_medians_to_the_interleaved_calibration():
    clock = FakeClock()
    timing = time_call(clock.costing(3e-6, "f"), reference=clock.costing(2e-6, "r"), rounds=5, batch_s=1e-3,
                       clock=clock)
    assert timing["median_us"] == pytest.approx(3.0) and timing["svd_us"] == pytest.approx(2.0)
    assert timing["ratio"] == pytest.approx(1.5) and timing["p95_us"] == pytest.approx(3.0)
    assert timing["n_calls"] == 5 * 333  # 1 ms batches of 3 µs calls


def test_slow_calls_get_fewer_rounds_within_the_budget():
    clock = FakeClock()
    timing = time_call(clock.costing(0.02, "f"), reference=clock.costing(2e-6, "r"), clock=clock)
    assert timing["n_calls"] == 12 and timing["ratio"] == pytest.approx(0.02 / 2e-6)  # rounds of 2 x 0.02 s in 0.5 s
    timing = time_call(clock.costing(1.0, "f"), reference=clock.costing(2e-6, "r"), clock=clock)
    assert timing["n_calls"] == 3  # at least 3 rounds


def test_time_call_alternates_short_batches_after_each_setup():
    clock = FakeClock()
    time_call(clock.costing(2.0**-12, "f"), reference=clock.costing(2.0**-11, "r"), setup=clock.costing(0.0, "s"),
              rounds=4, batch_s=2.0**-10, clock=clock)  # exact in binary: batches of 4 and 2 calls
    runs = "".join(clock.log)
    f, r = "f" + "ffff", "r" + "rr"  # each batch after one untimed call
    assert runs == "s" + "fff" + "rrr" + "s" + f + r + "s" + r + f + "s" + f + r + "s" + r + f
    # setup, 3 single calls each, then 4 rounds: setup, f then r, r then f...


def test_interleaving_cancels_a_machine_slowing_down_mid_run():
    clock = FakeClock()
    f, r = clock.costing(3e-6, "f"), clock.costing(2e-6, "r")

    def slow_down_after_half():  # the setup of round 8 of 15 makes every later call 2x slower
        clock.log.append("s")
        if clock.log.count("s") == 9:
            clock.scale = 2.0

    timing = time_call(f, reference=r, setup=slow_down_after_half, rounds=15, batch_s=1e-3, clock=clock)
    assert timing["median_us"] == pytest.approx(6.0)  # 8 of 15 batches at the slow speed
    assert timing["ratio"] == pytest.approx(1.5)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this OS")
def test_one_core_pins_then_restores_the_affinity():
    before = os.sched_getaffinity(0)
    with one_core() as cpu:
        assert os.sched_getaffinity(0) == {cpu} and cpu in before
    assert os.sched_getaffinity(0) == before


def _rows(**ratios):
    return [{"name": name, "ratio": ratio} for name, ratio in ratios.items()]


def test_targets_compare_ratios_and_speed_ups_with_their_bounds():
    targets = (Target("a", "x", 0.7), Target("b", "x", 0.35, stretch=True),
               Target("c", "slow", 2.0, over="fast", at_least=True), Target("d", "absent", 1.0),
               Target("e", "first", 2.0, key="total_s", unit="s"))
    rows = _rows(x=0.5, slow=3.0, fast=1.6) + [{"name": "first", "total_s": 2.5}]
    checks = check_targets(rows, targets)
    assert [(c["value"], c["met"]) for c in checks] == [(0.5, True), (0.5, False), (1.875, False), (None, False),
                                                        (2.5, False)]
    assert [c["target"] for c in missed(checks)] == ["c", "d", "e"]  # the stretch goal is not checked
    assert bench.format_check(checks[2]) == "c: 1.88 x svd (target >= 2x) missed"
    assert bench.format_check(checks[4]) == "e: 2.50 s (target <= 2 s) missed"


def _fake_run(value: float):
    """``bench.run`` returning every target's rows at ``value`` (ratios, speed-ups, s)."""
    def run():
        rows = [{"name": t.row, "ratio": value, t.key: value} for t in TARGETS]
        rows += [{"name": t.over, "ratio": 1.0} for t in TARGETS if t.over]
        return {"rows": rows, "targets": check_targets(rows)}
    return run


@pytest.mark.parametrize(("value", "status"), [(0.3, EXIT_FAILED), (1.0, EXIT_FAILED)])
def test_check_fails_when_a_target_is_missed(capsys, tmp_path, monkeypatch, value, status):
    monkeypatch.setattr(bench, "run", _fake_run(value))
    assert main(["bench", "--check", "--out", str(tmp_path / "b.json")]) == status
    err = capsys.readouterr().err
    assert err.startswith("qpvfs bench --check: ") and err.count("\n") == 1
    expected = [c["target"] for c in missed(check_targets(_fake_run(value)()["rows"]))]
    assert f"{len(expected)} target(s) missed" in err and all(f"{name}:" in err for name in expected)
    assert json.loads((tmp_path / "b.json").read_text())["targets"]  # written before the verdict
    assert main(["bench", "--out", str(tmp_path / "b.json")]) == EXIT_OK  # without --check


def test_check_passes_when_every_target_is_met(capsys, tmp_path, monkeypatch):
    def run():
        rows = [{"name": t.row, "ratio": t.bound, t.key: t.bound} for t in TARGETS]
        rows += [{"name": t.over, "ratio": 1.0} for t in TARGETS if t.over]
        return {"rows": rows, "targets": check_targets(rows)}

    monkeypatch.setattr(bench, "run", run)
    assert main(["bench", "--check", "--out", str(tmp_path / "b.json")]) == EXIT_OK
    assert capsys.readouterr().err == ""


def _fake_time_call(fn, *, setup=None, **_):
    if setup is not None:
        setup()
    fn()
    return {"median_us": 1.0, "p95_us": 1.0, "n_calls": 1, "svd_us": 1.0, "ratio": 1.0}


def test_every_target_reads_a_row_the_sections_produce(monkeypatch):
    for module in (closed_loop, solvers):
        monkeypatch.setattr(module, "time_call", _fake_time_call)
    monkeypatch.setattr(solvers, "_raw_us", lambda command, backend: 0.0)
    monkeypatch.setattr(first_call, "_child", lambda env: {"import_s": 0.5, "first_calls_s": 0.1, "total_s": 0.6,
                                                           "process_s": 0.7})
    names = {row["name"] for row in closed_loop.closed_loop_bench() + first_call.first_call_bench()
             + solvers.solver_bench(backends=("proxsuite", "qpsolvers:proxqp"), laws=("classical",))}
    names |= {"continuous_inverse", "continuous_inverse_reference", "numpy.linalg.pinv"}  # operator_bench's
    assert {t.row for t in TARGETS} | {t.over for t in TARGETS if t.over} <= names
    assert len(BENCH_CASES) == 4


def test_the_buffer_case_keeps_two_rows_in_the_buffer():
    scenario = buffer_case()
    h = simulate(scenario, scenario.run("continuous"), iterations=3000).trajectory["h"]
    assert np.all(((h > 0) & (h < 1)).sum(axis=1) == 2)


def test_first_call_shares_one_fresh_cache_between_the_cold_and_the_warm_child(monkeypatch):
    seen = []

    class Done:
        returncode, stderr = 0, ""
        stdout = json.dumps({"import_s": 0.25, "first_calls_s": 0.5})

    monkeypatch.setenv("NUMBA_CACHE_DIR", "/users/own/cache")
    monkeypatch.setattr(first_call.subprocess, "run", lambda argv, env, **_: seen.append(env) or Done())
    rows = first_call.first_call_bench()
    assert [row["name"] for row in rows] == ["first call, cold cache", "first call, warm cache"]
    assert all(row["total_s"] == 0.75 for row in rows)
    assert seen[0]["NUMBA_CACHE_DIR"] == seen[1]["NUMBA_CACHE_DIR"] != "/users/own/cache"
    assert not os.path.exists(seen[0]["NUMBA_CACHE_DIR"])  # removed afterwards


def test_fit_exponent_recovers_a_known_slope():
    from qpvfs.bench.report import fit_exponent

    sizes = np.array([4.0, 8, 16, 32, 64])
    assert fit_exponent(sizes, 3.0 * sizes**1.5) == pytest.approx(1.5, abs=1e-12)
    noisy = 2.0 * sizes**0.5 * np.exp(0.1 * np.random.default_rng(0).standard_normal(sizes.size))
    lx, ly = np.log(sizes), np.log(noisy)
    least_squares = np.sum((lx - lx.mean()) * (ly - ly.mean())) / np.sum((lx - lx.mean()) ** 2)
    assert fit_exponent(sizes, noisy) == pytest.approx(least_squares, abs=1e-12)


@pytest.mark.parametrize(("sizes", "costs"), [([8.0], [1.0]), ([8.0, 8.0], [1.0, 2.0]), ([4.0, 8.0], [1.0, 0.0])])
def test_fit_exponent_refuses_what_has_no_slope(sizes, costs):
    from qpvfs.bench.report import fit_exponent
    from qpvfs.errors import DomainError

    with pytest.raises(DomainError, match=r"fit_exponent needs two or more distinct positive sizes"):
        fit_exponent(sizes, costs)


def test_report_on_a_tiny_configuration(tmp_path):
    from matplotlib.image import imread

    from qpvfs.bench.report import FIGURE_DPI, ReportConfig, fit_exponent, write_report

    out = tmp_path / "performance"
    out.mkdir()
    (out / "stale.png").write_text("from an older run")
    config = ReportConfig(points=(4, 8), dofs=(6, 7, 12), buffer=(0, 1, 2), memory=(20, 40),
                          timing={"rounds": 1, "batch_s": 1e-4},
                          sections=(("solvers", lambda: solvers.solver_bench(backends=("proxsuite",),
                                                                             laws=("classical",))),))
    result = write_report(out, config)
    figures = ["cost_vs_buffer.png", "cost_vs_dof.png", "cost_vs_features.png", "formulations.png"]
    assert sorted(p.name for p in out.iterdir()) == sorted(["report.md", "results.json", *figures])
    report = (out / "report.md").read_text()
    assert all(f"]({png})" in report for png in figures)
    height, width = imread(out / "cost_vs_features.png").shape[:2]
    assert (width, height) == (6 * FIGURE_DPI, 4 * FIGURE_DPI)
    saved = json.loads((out / "results.json").read_text())
    sweeps = saved["sweeps"]
    assert len(sweeps) == 2 * 4 + 3 * 4 + 3 * 3  # (loop + 3 laws) per k and n; 3 laws per b
    assert {row["size"] for row in sweeps if row["sweep"] == "k"} == {8, 16}  # k = 2 per point
    law = [row for row in sweeps if row["sweep"] == "n" and row["series"] == "law classical"]
    assert saved["exponents"]["n"]["law classical"] == pytest.approx(
        fit_exponent([row["size"] for row in law], [row["ratio"] for row in law]))
    assert f"| law classical | {saved['exponents']['n']['law classical']:.2f} |" in report
    assert [m["iterations"] for m in saved["memory"]] == [20, 40] and all(m["peak_bytes"] > 0 for m in saved["memory"])
    assert result["targets"] == saved["targets"]


def test_report_option_defaults_to_reports_performance(tmp_path, monkeypatch):
    from qpvfs.bench import report

    seen = []
    monkeypatch.setattr(report, "write_report", lambda out: seen.append(out) or {"targets": []})
    for argv, expected in ((["--report"], "reports/performance"), (["--report", str(tmp_path / "p")],
                                                                     str(tmp_path / "p"))):
        assert main(["bench", *argv, "--out", str(tmp_path / "b.json")]) == EXIT_OK
        assert str(seen.pop()) == expected


def test_report_into_a_file_is_refused_before_any_timing(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "run", lambda *args: pytest.fail("timed before checking the folder"))
    (tmp_path / "file").write_text("keep")
    assert main(["bench", "--report", str(tmp_path / "file"), "--out", str(tmp_path / "b.json")]) == EXIT_USAGE
    assert capsys.readouterr().err == f"qpvfs: error: out '{tmp_path / 'file'}': expected a folder; found a file\n"
    assert (tmp_path / "file").read_text() == "keep"


def test_calibration_summary_of_no_timed_row():
    summary = bench.calibration_summary([{"name": "first call, warm cache", "total_s": 0.5}])
    assert (summary["median_us"], summary["min_us"], summary["max_us"]) == (None, None, None)
    assert summary["environment"]["numpy"] == np.__version__


@pytest.mark.parametrize(("kwargs", "match"), [({"rounds": 0}, r"rounds must be an integer >= 1; got 0"),
                                               ({"batch_s": 0.0}, r"batch_s must be .*0")])
def test_time_call_refuses_what_would_time_nothing(kwargs, match):
    from qpvfs.errors import DomainError

    with pytest.raises(DomainError, match=match):
        time_call(lambda: None, **kwargs)


@pytest.mark.parametrize(("kwargs", "match"), [({"points": (4, 0)}, r"points must be an integer >= 1; got 0"),
                                               ({"buffer": (0, 16)}, r"buffer rows must lie in \[0, 16\)"),
                                               ({"dofs": (6.0,)}, r"dofs must be an integer >= 1; got 6.0")])
def test_report_config_refuses_sizes_it_cannot_sweep(kwargs, match):
    from qpvfs.bench.report import ReportConfig
    from qpvfs.errors import DomainError

    with pytest.raises(DomainError, match=match):
        ReportConfig(**kwargs)


def test_the_raw_solver_time_is_a_median_over_commands():
    """One preempted command (5 ms) does not move the raw time (a mean of 64 calls moved
    by 78 µs, above the commands' own median)."""
    from qpvfs.backends import Solution
    from qpvfs.bench.solvers import _raw_us

    class Recorded:
        def _solve(self, qp):
            return Solution(np.zeros(1), solve_time_us=next(times))

    times = iter([1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 5000.0, 5000.0])  # two QPs a command
    backend = Recorded()
    assert _raw_us(lambda: (backend._solve(None), backend._solve(None)), backend, calls=4) == 3.0
