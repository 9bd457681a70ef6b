"""Sweeps run: the same samples.csv serially, on joblib's worker processes and on a Dask
cluster; resumable from the batches on disk; a failing sample is a row, not a crash."""

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from qpvfs.comparison import load_comparison
from qpvfs.errors import DomainError, ScenarioError, WorkerError
from qpvfs.robots import pose_to_se3, se3_to_pose
from qpvfs.sweep import draw_sample, parse_sweep, plan_sweep, run_sweep
from qpvfs.sweep import engine
from qpvfs.sweep.statistics import holm, sign_test, wilson_interval

SWEEP = {"samples": 6, "seed": 4, "initial": {"translation": [0.02, 0.02, 0.05], "rotation": [2, 2, 8],
                                              "rotation_unit": "deg"}}
TABLES = ("samples.csv", "perturbations.csv", "summary.csv", "pairs.csv")


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    """Exp. 1 over 30 iterations: (18) and (43) in closed form and (43) as an hqp on proxsuite."""
    path = tmp_path_factory.mktemp("comparisons") / "short.toml"
    path.write_text('scenario = "seed000_exp1"\niterations = 30\n'
                    '[[variants]]\nformulation = "hqp"\nbackends = ["proxsuite"]\nruns = ["continuous"]\n')
    return load_comparison(path)


@pytest.fixture(scope="module")
def plan(comparison):
    spec = parse_sweep({**SWEEP, "runs": ["no_approx", "continuous", "continuous.hqp.proxsuite"]})
    return plan_sweep(comparison, spec, batch_size=2)


@pytest.fixture(scope="module")
def serial(plan, tmp_path_factory):
    folder = tmp_path_factory.mktemp("serial")
    return run_sweep(plan, folder, jobs=1), folder


def _read(folder, names=TABLES):
    return {name: (Path(folder) / name).read_bytes() for name in names}


def test_the_serial_sweep_writes_one_row_per_sample_and_run(serial, plan):
    result, folder = serial
    assert [(r["sample"], r["run"]) for r in result.rows] == [(i, run.label) for i in range(6) for run in plan.runs]
    header = (folder / "samples.csv").read_text().splitlines()[0].split(",")
    assert header[:8] == ["sample", "run", "law", "formulation", "backend", "status", "message", "iterations"]
    assert "continuity.peak_acceleration" in header and not any(h.startswith("cost.") or h.endswith("_us") for h in header)
    timing = (folder / "timings.csv").read_text().splitlines()[0]
    assert timing == "sample,run,cost.median_us,cost.p95_us,wall_s"
    assert sorted(p.name for p in (folder / "batches").iterdir()) == ["0.json", "2.json", "4.json"]
    assert {r["status"] for r in result.rows} == {"max_iterations"} and all(r["iterations"] == 30 for r in result.rows)
    # the samples differ: each has its own initial pose
    assert len({r["convergence.final_error"] for r in result.rows if r["run"] == "continuous"}) == 6
    assert [s["run"] for s in result.summary] == [run.label for run in plan.runs]
    pairs = [("no_approx", "continuous"), ("no_approx", "continuous.hqp.proxsuite"),
             ("continuous", "continuous.hqp.proxsuite")]
    assert [(p["metric"], p["run_a"], p["run_b"]) for p in result.pairs] == [
        (metric, a, b) for metric in ("continuity.peak_acceleration", "continuity.event_peak_acceleration",
                                      "continuity.event_peak_over_floor") for a, b in pairs]


def test_a_sample_runs_from_the_drawn_initial_pose(serial, plan, comparison):
    """Row 3 of (43) is the closed loop from the scenario's pose plus sample 3's offset."""
    from dataclasses import replace

    from qpvfs.comparison import run_metrics
    from qpvfs.simulate import simulate

    offset = draw_sample(plan.spec, plan.seed, 3, 2, 30).initial
    moved = replace(comparison.scenario, initial=pose_to_se3(se3_to_pose(comparison.scenario.initial) + offset))
    metrics = run_metrics(comparison, simulate(moved, comparison.scenario.run("continuous"), 30))
    row = next(r for r in serial[0].rows if (r["sample"], r["run"]) == (3, "continuous"))
    lines = (serial[1] / "perturbations.csv").read_text().splitlines()
    assert lines[0] == ("sample,initial.tx,initial.ty,initial.tz,initial.rx,initial.ry,initial.rz,depth_scale.0,"
                        "depth_scale.1,intrinsics_scale.px,intrinsics_scale.py,intrinsics_scale.u0,"
                        "intrinsics_scale.v0,delay")
    assert lines[4] == ",".join(["3", *map(repr, offset.tolist()), *["1.0"] * 6, "0"])
    assert row["convergence.final_error"] == metrics["convergence"]["final_error"]
    assert row["continuity.peak_acceleration"] == metrics["continuity"]["peak_acceleration"]


def test_the_summary_counts_and_intervals(serial):
    result, _ = serial
    for entry in result.summary:
        assert (entry["samples"], entry["errors"], entry["successes"], entry["success_rate"]) == (6, 0, 0, 0.0)
        assert entry["success_low"] == 0.0 and entry["success_high"] == pytest.approx(0.3903, abs=1e-4)  # Wilson 0/6
        x = [r["continuity.peak_acceleration"] for r in result.rows if r["run"] == entry["run"]]
        assert entry["continuity.peak_acceleration.median"] == np.median(x)
        assert min(x) <= entry["continuity.peak_acceleration.median_low"] <= np.median(x)
        assert np.median(x) <= entry["continuity.peak_acceleration.median_high"] <= max(x)
    by_sample = {(r["sample"], r["run"]): r for r in result.rows}
    for pair in result.pairs:
        if pair["metric"] == "continuity.event_peak_over_floor":  # no event within 30 iterations: no value
            assert {r[pair["metric"]] for r in result.rows} == {None}
            assert (pair["pairs"], pair["a_smoother"], pair["b_smoother_high"], pair["p_value"]) == (0, None, None, 1.0)
            continue
        a = [by_sample[i, pair["run_a"]][pair["metric"]] for i in range(6)]
        b = [by_sample[i, pair["run_b"]][pair["metric"]] for i in range(6)]
        tie = [abs(x - y) <= 1e-9 + 1e-3 * max(abs(x), abs(y)) for x, y in zip(a, b)]  # the metric's tolerance
        wins = sum(x < y and not t for x, y, t in zip(a, b, tie))
        losses = sum(x > y and not t for x, y, t in zip(a, b, tie))
        assert (pair["pairs"], pair["a_smoother"], pair["b_smoother"]) == (6, wins / 6, losses / 6)
        assert (pair["b_smoother_low"], pair["b_smoother_high"]) == wilson_interval(losses, 6)
        assert pair["p_value"] == sign_test(wins, losses)
    for metric in ("continuity.peak_acceleration", "continuity.event_peak_acceleration"):  # one family each
        family = [p for p in result.pairs if p["metric"] == metric]
        assert [p["p_holm"] for p in family] == holm([p["p_value"] for p in family]).tolist()


def test_joblib_and_a_dask_cluster_write_the_serial_tables(serial, plan, tmp_path):
    distributed = pytest.importorskip("distributed")
    run_sweep(plan, tmp_path / "joblib", jobs=2)
    assert _read(tmp_path / "joblib") == _read(serial[1])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        seen = []
        run_sweep(plan, tmp_path / "dask", scheduler=cluster.scheduler_address,
                  on_batch=lambda done, total: seen.append((done, total)))
    assert _read(tmp_path / "dask") == _read(serial[1])
    assert seen == [(0, 6), (2, 6), (4, 6), (6, 6)]


class _Stop(Exception):
    pass


@pytest.mark.parametrize("jobs", [1, 2])
def test_an_interrupted_sweep_resumes_to_the_same_files(serial, plan, tmp_path, jobs):
    """Interrupted after its first batch (serially, or on joblib), resumed serially."""
    def stop_after_one_batch(done, total):
        if done:
            raise _Stop

    with pytest.raises(_Stop):
        run_sweep(plan, tmp_path, jobs=jobs, on_batch=stop_after_one_batch)
    written = sorted(p.name for p in (tmp_path / "batches").iterdir())
    assert len(written) == 1 and not (tmp_path / "samples.csv").exists()
    seen = []
    run_sweep(plan, tmp_path, jobs=1, on_batch=lambda done, total: seen.append(done))
    assert seen == [2, 4, 6]  # only the two missing batches ran
    assert _read(tmp_path) == _read(serial[1])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in serial[1].iterdir())


def test_a_sweep_of_other_arguments_does_not_resume_in_its_folder(serial, plan):
    other = plan_sweep(plan.comparison, plan.spec, seed=5, batch_size=2)
    with pytest.raises(DomainError, match=r"expected the sweep begun there .*'seed' was 4, now 5"):
        run_sweep(other, serial[1], jobs=1)
    batch = serial[1] / "batches" / "2.json"
    saved = batch.read_text()
    try:
        batch.write_text(json.dumps({"samples": [0, 2]}))
        with pytest.raises(DomainError, match=r"2.json: expected the batch file of samples 2 to 3; found another"):
            run_sweep(plan, serial[1], jobs=1)
    finally:
        batch.write_text(saved)


def test_a_failing_sample_is_an_error_row_and_the_sweep_goes_on(comparison, tmp_path):
    """Offsets of up to 1000 m per axis take about half the initial poses beyond POSE_MAX_TRANSLATION."""
    spec = parse_sweep({"samples": 8, "seed": 1, "runs": ["continuous"], "initial": {"translation": [1000, 1000, 1000]}})
    plan = plan_sweep(comparison, spec, batch_size=4)
    result = run_sweep(plan, tmp_path, jobs=1)
    x0 = se3_to_pose(comparison.scenario.initial)
    expected = [bool(np.hypot.reduce((x0 + draw_sample(spec, 1, i, 2, 30).initial)[:3]) > 1e3) for i in range(8)]
    assert 0 < sum(expected) < 8
    assert [r["status"] == "error" for r in result.rows] == expected
    for row in result.rows:
        if row["status"] == "error":
            assert row["message"].startswith(f"DomainError: sample {row['sample']}'s initial pose translation must have norm")
    assert result.summary[0]["errors"] == sum(expected) and result.summary[0]["samples"] == 8


def test_a_run_raising_is_an_error_row_of_that_run_only(comparison, tmp_path, monkeypatch):
    real = engine.simulate

    def flaky(scenario, run, iterations, **options):
        if run.label == "no_approx":
            raise RuntimeError("solver exploded\non two lines")
        return real(scenario, run, iterations, **options)

    monkeypatch.setattr(engine, "simulate", flaky)
    plan = plan_sweep(comparison, parse_sweep({**SWEEP, "samples": 2, "runs": ["no_approx", "continuous"]}))
    result = run_sweep(plan, tmp_path, jobs=1)
    assert [r["status"] for r in result.rows] == ["error", "max_iterations"] * 2
    assert result.rows[0]["message"] == "RuntimeError: solver exploded on two lines"
    assert result.pairs[0]["pairs"] == 0 and result.pairs[0]["p_value"] == 1.0
    assert result.summary[0]["continuity.peak_acceleration.median"] is None
    alone = run_sweep(plan_sweep(comparison, parse_sweep({**SWEEP, "samples": 2, "runs": ["continuous"]})),
                      tmp_path / "alone", jobs=1)
    assert alone.pairs == [] and (tmp_path / "alone" / "pairs.csv").read_text() == (
        "run_a,run_b,metric,pairs,a_smoother,a_smoother_low,a_smoother_high,b_smoother,b_smoother_low,"
        "b_smoother_high,ties,p_value,p_holm\n")
    line = (tmp_path / "samples.csv").read_text().splitlines()[1]
    assert line.startswith("0,no_approx,no_approx,closed_form,,error,RuntimeError: solver exploded on two lines")


def test_the_sweep_tolerance_decides_convergence(comparison, tmp_path):
    """Over 400 iterations (43) brings ||e|| of these samples from 0.35 to 0.32: below 0.33, not 1e-5."""
    spec = parse_sweep({**SWEEP, "samples": 2, "iterations": 400, "tolerance": 0.33, "runs": ["continuous"]})
    plan = plan_sweep(comparison, spec)
    assert plan.comparison.scenario.tolerance == 0.33 and comparison.scenario.tolerance == 1e-5
    rows = run_sweep(plan, tmp_path / "loose", jobs=1).rows
    assert [(r["status"], r["convergence.converged"]) for r in rows] == [("converged", True)] * 2
    assert all(1e-5 < r["convergence.final_error"] <= 0.33 for r in rows)
    strict = plan_sweep(comparison, parse_sweep({**SWEEP, "samples": 2, "iterations": 400, "runs": ["continuous"]}))
    assert {r["status"] for r in run_sweep(strict, tmp_path / "strict", jobs=1).rows} == {"max_iterations"}


def test_a_plan_refuses_unknown_runs_and_bad_arguments(comparison):
    with pytest.raises(ScenarioError, match=r"short: key 'sweep.runs': expected labels of the comparison's runs .*; found \['nope'\]"):
        plan_sweep(comparison, parse_sweep({**SWEEP, "runs": ["continuous", "nope"]}))
    with pytest.raises(DomainError, match=r"samples must be an integer >= 1; got 0"):
        plan_sweep(comparison, parse_sweep(SWEEP), samples=0)
    with pytest.raises(DomainError, match=r"samples must be an integer in \[1, 1000000\]; got 1000001"):
        plan_sweep(comparison, parse_sweep(SWEEP), samples=1_000_001)
    with pytest.raises(DomainError, match=r"comparison must be a qpvfs.comparison.Comparison .*; got 'short'"):
        plan_sweep("short", parse_sweep(SWEEP))
    with pytest.raises(DomainError, match=r"spec must be a qpvfs.sweep.SweepSpec .*; got \{'samples': 6"):
        plan_sweep(comparison, SWEEP)
    with pytest.raises(DomainError, match=r"plan must be a qpvfs.sweep.Plan .*; got None"):
        run_sweep(None, "out")


def test_an_unreachable_scheduler_is_an_input_error(plan, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT", 0.5)
    with pytest.raises(DomainError, match=r"^scheduler 'tcp://127.0.0.1:9': no Dask scheduler answered at "
                                          r"tcp://127.0.0.1:9 within 0.5 s \("):
        run_sweep(plan, tmp_path, scheduler="tcp://127.0.0.1:9")


def _server(answer: bytes | None):
    """A TCP server on a free port of 127.0.0.1 that accepts connections and sends ``answer``
    to each (None: never a byte); its address."""
    import socket

    server = socket.create_server(("127.0.0.1", 0))
    kept = []

    def serve():
        while True:
            connection, _ = server.accept()
            kept.append(connection)
            if answer is not None:
                connection.sendall(answer)

    threading.Thread(target=serve, daemon=True).start()
    return f"tcp://127.0.0.1:{server.getsockname()[1]}"


@pytest.mark.parametrize("answer", [None, b"\xff" * 64 + b"garbage" * 100, b"\x01" + b"\x7f" * 4096],
                         ids=["silent", "garbage", "a huge frame"])
def test_a_server_that_is_no_scheduler_is_an_input_error_within_the_timeout(plan, tmp_path, monkeypatch, answer):
    pytest.importorskip("distributed")
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT", 1.0)
    address, start = _server(answer), time.perf_counter()
    with pytest.raises(DomainError, match=rf"^scheduler '{address}': no Dask scheduler answered at {address} "
                                          r"within 1 s"):
        run_sweep(plan, tmp_path, scheduler=address)
    assert time.perf_counter() - start < 1.0 + 5.0 + 2.0  # the timeout, the 5 s grace, slack


_run_batch = engine.run_batch


def _die(plan, first, stop):
    """A batch whose worker process is killed (as by the OOM killer) unless it is the first."""
    import os
    import signal

    if first > 0:
        os.kill(os.getpid(), signal.SIGKILL)
    return _run_batch(plan, first, stop)


def test_a_killed_worker_stops_the_sweep_with_what_is_kept_and_a_rerun_resumes(serial, plan, tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "run_batch", _die)
    with pytest.raises(WorkerError, match=r"a joblib worker process died .*SIGKILL.*; the [02] of 6 samples done are "
                                          r"kept in .*: rerun the same command to resume"):
        run_sweep(plan, tmp_path, jobs=2)
    monkeypatch.undo()
    run_sweep(plan, tmp_path, jobs=1)
    assert _read(tmp_path) == _read(serial[1])
