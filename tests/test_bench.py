"""The benchmark's target arithmetic (the timings themselves are a command, not a test)."""

from qpvfs.bench import targets, time_call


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
