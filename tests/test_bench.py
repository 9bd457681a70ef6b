"""The benchmark's target arithmetic (the timings themselves are a command, not a test)."""

import os

import pytest

from qpvfs.bench import BENCH_CASES, closed_loop_bench, closed_loop_targets, one_core, targets, time_call


def test_targets_are_ratios_of_medians():
    rows = [
        {"name": "numpy.linalg.pinv", "median_us": 20.0},
        {"name": "continuous_inverse fast k=8 b=2", "median_us": 90.0},
        {"name": "continuous_inverse reference k=8 b=2", "median_us": 8100.0},
    ]
    first, second = targets(rows)
    assert first["ratio"] == 4.5 and first["met"]
    assert second["ratio"] == 90.0 and not second["met"]


def test_time_call_counts_calls():
    calls = []
    timing = time_call(lambda: calls.append(1), repeats=4)
    assert timing["n_calls"] == len(calls) - 3  # three calibration calls come first
    assert 0.0 < timing["median_us"] <= timing["p95_us"]


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this OS")
def test_one_core_pins_then_restores_the_affinity():
    before = os.sched_getaffinity(0)
    with one_core() as cpu:
        assert os.sched_getaffinity(0) == {cpu} and cpu in before
    assert os.sched_getaffinity(0) == before


def test_closed_loop_bench_rows_and_target():
    rows = closed_loop_bench()
    assert [row["name"].split(",")[0] for row in rows[::3]] == [f"closed loop {label}" for *_, label in BENCH_CASES]
    assert all(row["median_us"] > 0 and row["n_calls"] > 0 for row in rows)
    fake = [{**row, "median_us": 39.0 if row is rows[0] else 1e3} for row in rows]
    (check,) = closed_loop_targets(fake)
    assert check["median_us"] == 39.0 and check["met"]
    (check,) = closed_loop_targets([{**rows[0], "median_us": 40.0}])
    assert not check["met"]
