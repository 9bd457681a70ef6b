"""Events of stack runs (insertions and removals of levels and of rows, from ``weights``) and
their velocity peaks, on synthetic runs whose answers are known by construction."""

import numpy as np
import pytest
from stack_runs import DT, NOISE, stack_run

from qpvfs.errors import DomainError, ShapeError
from qpvfs.metrics import (METRICS, activation_events, chattering, continuity, event_peaks, run_events, stack_levels,
                           summarize)

FLOOR = 2 * NOISE / DT  # rad/s²: the background flip of q̇_0


def peak(size):
    """The acceleration of a step of ``size`` on a joint other than the flipping one."""
    return pytest.approx(np.hypot(size, 2 * NOISE) / DT)


#: (level, row, change, complete, first, last, the jump inside): every insertion and removal of
#: stack_run(); joint 3's row goes 0 -> 0.5 -> 0, a partial insertion.
EXPECTED = [("camera", 2, "removal", True, 51, 60, 0.25), ("limits", None, "insertion", True, 100, 100, 1.0),
            ("limits", 2, "insertion", False, 151, 180, 0.5), ("limits", None, "removal", True, 201, 220, 2.0),
            ("posture", None, "insertion", True, 241, 260, 3.0)]


def test_every_insertion_and_removal_of_a_level_or_a_row_is_one_record_with_its_jump():
    records = event_peaks(stack_run(), window=5)
    assert [(r["level"], r["row"], r["change"], r["complete"], r["first"], r["last"]) for r in records] == [
        e[:6] for e in EXPECTED]
    for record, (*_, size) in zip(records, EXPECTED):
        assert record["peak_acceleration"] == peak(size)
        assert record["peak_over_floor"] == pytest.approx(np.hypot(size, 2 * NOISE) / (2 * NOISE))
        assert (record["t_first"], record["t_last"]) == pytest.approx((record["first"] * DT, record["last"] * DT))


def test_a_whole_level_event_is_its_activation_s_and_a_row_s_its_weight_s():
    events = run_events(stack_run())
    by_level = {(ev["level"], ev["row"], ev["kind"]): ev["iteration"] for ev in events}
    assert by_level == {  # the step at 100 moves the active row only; centre's step at 120 moves no weight
        ("camera", 2, "leaves 1"): 51, ("camera", 2, "reaches 0"): 60,
        ("limits", None, "leaves 0"): 100, ("limits", None, "reaches 1"): 100,
        ("limits", 2, "leaves 0"): 151, ("limits", 2, "reaches 0"): 180,
        ("limits", None, "leaves 1"): 201, ("limits", None, "reaches 0"): 220,
        ("posture", None, "leaves 0"): 241, ("posture", None, "reaches 1"): 260}
    assert [ev["iteration"] for ev in events] == sorted(ev["iteration"] for ev in events)
    # h alone sees the camera's point only: the levels' own events come from the weights
    plain = {k: v for k, v in stack_run().items() if k != "weights"}
    assert [(ev["row"], ev["kind"]) for ev in run_events(plain)] == [(2, "leaves 1"), (2, "reaches 0")]


def test_a_row_entering_while_its_level_is_inserted_keeps_the_activation_s_transit():
    traj = stack_run()
    traj["h_limits"][:, 0] = 0.5  # row 0 sits mid-buffer: its weight leaves 0 at the step, never reaches 1
    traj["weights"][:, 0] = traj["activation_limits"] * 0.5
    records = [r for r in event_peaks(traj, window=5) if r["level"] == "limits"]
    assert [(r["row"], r["change"], r["first"], r["last"]) for r in records] == [
        (None, "insertion", 100, 100), (2, "insertion", 151, 180), (None, "removal", 201, 220)]


def test_a_row_inserted_with_its_level_and_removed_by_its_h_is_a_partial_insertion():
    """The row's weight leaves 0 with the level's step at 100 (the level's event) and reaches
    0 by its own h at 130: the row's record is its transit 100..130 from 0 back to 0."""
    traj = stack_run()
    traj["h_limits"][:, 0] = np.r_[np.zeros(100), np.full(30, 0.5), np.zeros(470)]
    traj["weights"][:, 0] = traj["activation_limits"] * traj["h_limits"][:, 0]
    record = next(r for r in event_peaks(traj, window=5) if r["row"] == 0)
    assert (record["change"], record["complete"], record["first"], record["last"]) == ("insertion", False, 100, 130)
    assert record["peak_acceleration"] == peak(1.0)  # the level's step at 100 lies in the row's transit


def test_the_noise_floor_and_the_scalars_read_the_stack_s_events():
    traj = stack_run()
    cont = continuity(traj, window=5)
    assert cont["noise_floor"] == pytest.approx(FLOOR)
    summary = summarize(traj, tol=1e-3, window=5)["continuity"]
    assert summary["events"] == 10 and summary["event_peak_acceleration"] == peak(3.0)
    assert summary["stack_events"] == event_peaks(traj, window=5)
    without = summarize({k: v for k, v in traj.items() if k != "weights"}, tol=1e-3, window=5)["continuity"]
    assert "stack_events" not in without and without["events"] == 2  # only a stack run gains the key
    assert set(without) == {v.key for v in METRICS["continuity"].values}


def test_chattering_at_events_counts_inside_a_level_s_insertion():
    traj = stack_run(jumps=())
    traj["qdot"][:, 0] = 0.0
    traj["qdot"][244:256:2, 1] = 1.0  # spikes inside posture's ramp (241..260): reversals at 244..255
    assert chattering(traj, window=0) == {"total": 11, "at_events": 11}
    traj["weights"] = traj["weights"].copy()
    traj["weights"][:, -3:] = 0.0  # posture never inserted: the spikes are no longer at an event
    traj["activation_posture"] = np.zeros(len(traj["t"]))
    assert chattering(traj, window=0) == {"total": 11, "at_events": 0}


def test_stack_levels_reads_the_levels_in_priority_order():
    levels = stack_levels(stack_run())
    assert [(lv.name, lv.kind, lv.columns) for lv in levels] == [
        ("limits", "joint_limits", slice(0, 3)), ("camera", "image_points", slice(3, 7)),
        ("centre", "point_centering", slice(7, 9)), ("posture", "posture", slice(9, 12))]
    assert stack_levels({"t": np.zeros(3)}) == []


@pytest.mark.parametrize("change, match", [
    (lambda tr: tr.pop("h_centre"), r"level 'centre' of level_names: the trajectory must hold h_centre"),
    (lambda tr: tr.update(activation_posture=np.ones(3)), r"activation_posture of shape \(N,\) with N = 600"),
    (lambda tr: tr.update(weights=tr["weights"][:, :-1]), r"weights must have shape \(N, 12\).*got \(600, 11\)"),
    (lambda tr: tr.pop("level_kinds"), r"level_names and level_kinds of one equal, non-zero length.*0 kinds"),
    (lambda tr: tr.pop("weights"), r"weights \(N, K\); got 4 names, 4 kinds, weights of shape \(missing\)"),
    (lambda tr: tr.update(weights=np.float64(1.0)), r"weights of shape \(\)"),
])
def test_a_malformed_stack_trajectory_is_a_shape_error_naming_the_array(change, match):
    traj = stack_run()
    change(traj)
    with pytest.raises(ShapeError, match=match):
        stack_levels(traj)


def test_a_level_named_twice_is_a_domain_error():
    traj = stack_run()
    traj["level_names"] = np.array(["limits", "camera", "limits", "posture"])
    with pytest.raises(DomainError, match=r"level_names must be unique; got \['limits', 'camera', 'limits'"):
        stack_levels(traj)


def test_identical_activation_columns_give_one_event_and_minus_zero_is_zero():
    h = np.zeros((5, 3))
    h[2:, :] = 1.0
    h[:2, 1] = -0.0  # the same column as 0's for np.unique's comparison, not byte for byte
    h[4, 2] = 0.5
    assert [(ev["iteration"], ev["row"], ev["kind"]) for ev in activation_events(h)] == [
        (2, 0, "leaves 0"), (2, 0, "reaches 1"), (2, 2, "leaves 0"), (2, 2, "reaches 1"), (4, 2, "leaves 1")]
