"""Stack events on random schedules: they reduce to the per-row events of h when every level
is always on, to the levels' own activation events when every row is, and each lies inside
the transit it bounds."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fuzz_settings

from qpvfs.metrics import activation_events, event_peaks, run_events

VALUES = (0.0, 0.0, 0.3, 0.7, 1.0, 1.0)  # held at 0 and 1 often enough for events of every kind


@st.composite
def stacks(draw, always_on=False, rows_on=False):
    """A stack run of 1 to 3 levels of 1 to 3 rows over N iterations, activations and h
    piecewise from VALUES; the command a seeded random walk."""
    N = draw(st.integers(2, 40))
    signal = st.lists(st.sampled_from(VALUES), min_size=N, max_size=N).map(np.array)
    sizes = draw(st.lists(st.integers(1, 3), min_size=1, max_size=3))
    traj = {"t": 0.01 * np.arange(N), "level_names": np.array([f"L{i}" for i in range(len(sizes))]),
            "level_kinds": np.array(["posture"] * len(sizes))}
    for i, k in enumerate(sizes):
        traj[f"h_L{i}"] = np.ones((N, k)) if rows_on else np.column_stack([draw(signal) for _ in range(k)])
        traj[f"activation_L{i}"] = np.ones(N) if always_on else draw(signal)
        traj[f"e_L{i}"] = np.ones((N, k))
    traj["weights"] = np.hstack([traj[f"activation_L{i}"][:, None] * traj[f"h_L{i}"] for i in range(len(sizes))])
    traj["qdot"] = np.cumsum(np.random.default_rng(draw(st.integers(0, 2**16))).standard_normal((N, 2)), axis=0)
    return traj, sizes


@pytest.mark.fuzz
@fuzz_settings
@given(stacks(always_on=True))
def test_with_every_level_always_on_the_events_are_those_of_each_level_s_h(stack):
    traj, sizes = stack
    expected = sorted(({**ev, "level": f"L{i}"} for i in range(len(sizes))
                       for ev in activation_events(traj[f"h_L{i}"])), key=lambda ev: ev["iteration"])
    assert [{k: v for k, v in ev.items() if k != "transit"} for ev in run_events(traj)] == expected


@pytest.mark.fuzz
@fuzz_settings
@given(stacks(rows_on=True))
def test_with_every_row_on_the_events_are_the_levels_own(stack):
    traj, sizes = stack
    expected = sorted(({**ev, "row": None, "level": f"L{i}"} for i in range(len(sizes))
                       for ev in activation_events(traj[f"activation_L{i}"][:, None])), key=lambda ev: ev["iteration"])
    assert [{k: v for k, v in ev.items() if k != "transit"} for ev in run_events(traj)] == expected


@pytest.mark.fuzz
@fuzz_settings
@given(stacks())
def test_each_event_lies_in_its_transit_and_each_record_reads_its_peak(stack):
    traj, _ = stack
    events, last = run_events(traj), len(traj["t"]) - 1
    assert all(0 <= ev["transit"][0] <= ev["iteration"] <= ev["transit"][1] <= last for ev in events)
    accel = np.linalg.norm(np.diff(traj["qdot"], axis=0), axis=1) / 0.01
    for record in event_peaks(traj, window=2):
        lo, hi = max(0, record["first"] - 3), min(accel.size, record["last"] + 2)
        assert record["peak_acceleration"] == pytest.approx(accel[lo:hi].max())
        assert record["change"] in ("insertion", "removal")
