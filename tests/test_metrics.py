"""Metrics on synthetic trajectories whose answers are known by construction."""

import numpy as np
import pytest

from qpvfs.errors import DomainError
from qpvfs.metrics import (
    activation_events,
    chattering,
    continuity,
    convergence,
    cost,
    load_trajectory,
    secondary_freedom,
    summarize,
)

DT = 0.01


def trajectory(N=50, n=6, k=4):
    t = np.arange(N) * DT
    return {"t": t, "qdot": np.zeros((N, n)), "h": np.ones((N, k)), "e": np.ones((N, k)), "secondary": np.zeros((N, n))}


def test_a_step_in_the_command_is_the_jump_and_the_acceleration_peak():
    traj = trajectory()
    traj["qdot"][20:, 2] = 2.0
    traj["qdot"][:, 0] = np.linspace(0.0, 0.049, 50)  # a smooth ramp: 0.001 per step
    traj["h"][:20, 2:] = 0.0  # a point (two rows) enters at iteration 20
    result = continuity(traj, window=3)
    assert result["max_jump"] == pytest.approx(np.hypot(2.0, 0.001))
    assert result["peak_acceleration"] == pytest.approx(np.hypot(2.0, 0.001) / DT)
    peak = pytest.approx(np.hypot(2.0, 0.001) / DT)
    assert result["events"] == [
        {"iteration": 20, "row": 2, "kind": "leaves 0", "transit": [20, 20], "peak_acceleration": peak},
        {"iteration": 20, "row": 2, "kind": "reaches 1", "transit": [20, 20], "peak_acceleration": peak},
    ]


def test_an_event_peak_covers_the_whole_buffer_transit():
    traj = trajectory(N=100)
    traj["h"][:10, 0] = 0.0
    traj["h"][10:60, 0] = np.linspace(1e-9, 0.99, 50)  # in the buffer over iterations 10..59
    traj["qdot"][35:, 1] = 1.0  # a rank-change jump mid-transit, 25 iterations from either end
    traj["qdot"][90:, 2] = 3.0  # a bigger jump outside any transit
    result = continuity(traj, window=3)
    assert [(ev["kind"], ev["transit"]) for ev in result["events"]] == [("leaves 0", [10, 60]), ("reaches 1", [10, 60])]
    assert all(ev["peak_acceleration"] == pytest.approx(1.0 / DT) for ev in result["events"])
    assert result["peak_acceleration"] == pytest.approx(3.0 / DT)


def test_the_noise_floor_is_the_median_acceleration_away_from_the_transits():
    """Noise of amplitude a flips q̇_0 every step (|Δq̇| = 2a), a jump J sits mid-transit;
    the floor is 2a/dt whatever J, and the event peak reads (J + 2a)/dt over it."""
    a, jump = 1e-3, 0.5
    traj = trajectory(N=200)
    traj["qdot"][:, 0] = a * (-1.0) ** np.arange(200)
    traj["qdot"][100:, 1] = jump
    traj["h"][:90, 0] = 0.0
    traj["h"][90:110, 0] = np.linspace(0.05, 0.95, 20)  # transit over 90..110
    result = continuity(traj, window=5)
    assert result["noise_floor"] == pytest.approx(2 * a / DT)
    summary = summarize(traj, tol=1e-3, window=5)["continuity"]
    assert summary["noise_floor"] == pytest.approx(2 * a / DT)
    assert summary["event_peak_over_floor"] == pytest.approx(np.hypot(jump, 2 * a) / (2 * a))
    traj["qdot"][:, 0] = 0.0  # no background at all: no floor, no ratio
    summary = summarize(traj, tol=1e-3, window=5)["continuity"]
    assert summary["noise_floor"] == 0.0 and summary["event_peak_over_floor"] is None


def test_a_transit_open_at_either_end_of_the_run():
    traj = trajectory(N=30)
    traj["h"][:, 0] = np.r_[np.full(10, 0.5), np.ones(10), np.linspace(0.9, 0.1, 10)]  # starts and ends in the buffer
    traj["qdot"][5:, 0] = 1.0
    traj["qdot"][25:, 1] = 2.0
    events = continuity(traj, window=0)["events"]
    assert [(ev["kind"], ev["transit"], ev["peak_acceleration"]) for ev in events] == [
        ("reaches 1", [0, 10], pytest.approx(1.0 / DT)),
        ("leaves 1", [20, 29], pytest.approx(2.0 / DT)),
    ]


def test_activation_events_of_a_point_leaving_through_the_buffer():
    h = np.ones((6, 2))
    h[:, 1] = [1.0, 0.7, 0.2, 0.0, 0.0, 0.4]
    assert [(ev["iteration"], ev["row"], ev["kind"]) for ev in activation_events(h)] == [
        (1, 1, "leaves 1"),
        (3, 1, "reaches 0"),
        (5, 1, "leaves 0"),
    ]


def test_chattering_counts_every_reversal_of_a_command_jumping_back_and_forth():
    traj = trajectory(N=40)
    traj["qdot"][:, 0] = np.linspace(0.0, 1.0, 40)  # a smooth ramp up to 1: no reversal
    traj["qdot"][10:20:2, 1] = 0.5  # spikes at 10, 12, ..., 18: reversals at 10, 11, ..., 18
    traj["qdot"][30:35, 2] = np.sin(np.linspace(0.0, np.pi, 5))  # one coarse turn at 32, steps of 0.29
    traj["h"][8:21, 0] = 0.5  # a row in the buffer over iterations 8..20, h exactly 0 elsewhere
    traj["h"][:8, 0] = traj["h"][21:, 0] = 0.0
    assert chattering(traj, window=0) == {"total": 9 + 1, "at_events": 9}
    assert chattering(traj, window=12) == {"total": 10, "at_events": 10}  # the turn at 32 joins the window
    traj["qdot"][10:20:2, 1] = 0.009  # spikes within 1 % of the largest |qdot|: not chattering
    traj["qdot"][30:35, 2] *= 0.03  # the turn's steps are now 0.0088
    assert chattering(traj, window=0) == {"total": 0, "at_events": 0}


def test_chattering_does_not_depend_on_h_flickering_at_zero():
    traj = trajectory(N=30)
    traj["qdot"][1::2, 3] = 1.0  # a reversal at every iteration 1..28
    traj["h"][:, 0] = 0.0
    traj["h"][5:25:2, 0] = 5.5e-17  # h flickers between 0 and 5.5e-17: one transit per flicker
    counted = chattering(traj, window=0)
    assert counted == {"total": 28, "at_events": 20}  # iterations 5..24, the flickers' transits
    traj["h"][5:25:2, 0] = 0.0  # no event left: the run chatters all the same
    assert chattering(traj, window=0) == {"total": 28, "at_events": 0}


@pytest.fixture(scope="module")
def exp2():
    from qpvfs.scenario import load_scenario
    from qpvfs.simulate import simulate

    scenario = load_scenario("seed000_exp2")
    return {label: simulate(scenario, scenario.run(label)).trajectory
            for label in ("full_approx", "no_approx", "continuous")}


def test_17_and_18_chatter_alike_at_the_border_and_43_does_not(exp2):
    counts = {label: chattering(traj)["at_events"] for label, traj in exp2.items()}
    assert counts["continuous"] == 0
    assert counts["full_approx"] > 100 and counts["no_approx"] > 100
    assert abs(counts["full_approx"] - counts["no_approx"]) <= 0.05 * counts["no_approx"]


def test_convergence_of_an_exponential_decrease():
    traj = trajectory(N=400)
    traj["e"] = np.outer(np.exp(-2.0 * traj["t"]), [0.5, -0.2, 0.1, 0.05])
    result = convergence(traj, tol=1e-2)
    norm0 = np.linalg.norm([0.5, -0.2, 0.1, 0.05])
    assert result["converged"]
    assert result["iterations_to_tol"] == int(np.ceil(np.log(norm0 / 1e-2) / (2.0 * DT)))
    assert result["components_decreasing"]
    traj["e"][100:, 3] *= 1.5  # one component grows once
    assert not convergence(traj, tol=1e-2)["components_decreasing"]
    assert not convergence(traj, tol=1e-9)["converged"]


def test_secondary_freedom_counts_the_realised_iterations():
    traj = trajectory(N=20)
    traj["g"] = np.tile([0.1, 0, 0, 0, 0, 0], (20, 1))
    traj["secondary"] = 0.2 * traj["g"]
    traj["secondary"][:5] = 0.6 * traj["g"][:5]
    traj["projector_rank"] = np.r_[np.full(5, 5), np.zeros(15, dtype=int)]
    result = secondary_freedom(traj)
    assert result["iterations_realised"] == 5
    assert result["realised_ratio_max"] == pytest.approx(0.6)
    assert (result["projector_rank_min"], result["projector_rank_max"]) == (0, 5)


def test_no_secondary_task_realises_nothing():
    assert secondary_freedom(trajectory())["iterations_realised"] == 0


def test_summary_round_trips_through_a_file(tmp_path):
    traj = trajectory()
    traj["qdot"][25:, 0] = 1.0
    np.savez(tmp_path / "run.npz", **traj)
    summary = summarize(load_trajectory(tmp_path / "run.npz"), tol=1e-3)
    assert summary["continuity"]["max_jump"] == 1.0
    assert summary["convergence"]["converged"] is False


def test_an_empty_run_has_metrics_and_no_convergence():
    traj = {**trajectory(N=0), "g": np.zeros((0, 6)), "projector_rank": np.zeros(0, int), "law_us": np.zeros(0)}
    summary = summarize(traj, tol=1e-3)
    assert summary["convergence"] == {"converged": False, "iterations_to_tol": None, "final_error": None,
                                      "components_decreasing": True}
    assert summary["continuity"]["events"] == 0 and "projector_rank_min" not in summary["freedom"]
    assert cost(traj) is None


def test_a_run_that_dips_below_the_tolerance_and_leaves_again_has_not_converged():
    traj = trajectory(N=10)
    traj["e"] = np.outer([1.0, 0.1, 1e-6, 0.5, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6], [1.0, 0, 0, 0])
    assert convergence(traj, tol=1e-3)["iterations_to_tol"] == 4  # from iteration 4 on, not 2
    traj["e"][-1, 0] = 0.5
    assert not convergence(traj, tol=1e-3)["converged"]
    traj["e"][-1, 0] = np.nan  # a run ending in NaN is not within any tolerance
    assert not convergence(traj, tol=1e-3)["converged"]


def test_saturation_counts_the_iterations_where_the_robot_did_not_apply_the_command():
    traj = trajectory(N=6)
    traj["qdot"][:, 0] = [0.5, 3.0, 3.0, 1.0, 1.0, 1.0]
    traj["qdot_applied"] = traj["qdot"].copy()
    traj["qdot_applied"][1:3, 0] = 2.0  # scaled down to a 2 rad/s limit
    traj["qdot_applied"][4, 0] = 1.0 + 1e-12  # rounding is not a limit
    assert summarize(traj, tol=1e-3)["limits"] == {"iterations_saturated": 2}
    del traj["qdot_applied"]
    assert summarize(traj, tol=1e-3)["limits"] == {"iterations_saturated": 0}


def test_load_trajectory_names_a_missing_or_garbage_file(tmp_path):
    np.save(tmp_path / "one.npy", np.ones(3))
    np.savez(tmp_path / "objects.npz", a=np.array([{}], dtype=object))
    (tmp_path / "garbage.npz").write_bytes(b"garbage")
    cases = {
        "none.npz": r"no such file \(missing, or a folder\)",
        ".": r"no such file \(missing, or a folder\)",
        "garbage.npz": r"not an \.npz \(zip\) archive",
        "one.npy": r"not an \.npz \(zip\) archive",
        "objects.npz": r"Object arrays cannot be loaded when allow_pickle=False",
    }
    for name, reason in cases.items():
        path = tmp_path / name
        with pytest.raises(DomainError, match=rf"^'{path}': not a readable trajectory \(\.npz\) file \({reason}\)$"):
            load_trajectory(path)
    with pytest.raises(DomainError, match=r"^path must be the path of a trajectory \(\.npz\) file; got 3$"):
        load_trajectory(3)


def test_the_documented_metric_example_registers_its_column_and_tolerance(monkeypatch):
    import re
    from pathlib import Path

    import qpvfs.metrics
    from qpvfs.metrics import Tolerance, metric_columns, tolerances

    monkeypatch.setattr(qpvfs.metrics, "METRICS", dict(qpvfs.metrics.METRICS))  # restored after the test
    before = metric_columns()
    docs = Path(__file__).resolve().parents[1] / "docs" / "extending.md"
    section = docs.read_text().split("## Adding a metric", 1)[1].split("\n## ", 1)[0]
    (block,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    exec(block, {})
    assert metric_columns()[:-1] == before and metric_columns()[-1][:2] == ("travel", ("travel", "total"))
    assert metric_columns()[-1].format(0.12345) == "0.123"
    assert tolerances()["travel", "total"] == Tolerance(1e-3, 1e-9)
    traj = trajectory(N=11)
    traj["qdot"][:, 0] = 3.0  # 11 iterations at 3 rad/s, dt = DT
    assert summarize(traj, tol=1e-3)["travel"] == {"total": pytest.approx(11 * 3.0 * DT, rel=1e-12)}


def test_peak_acceleration_is_in_joint_space_on_an_arm():
    traj = trajectory(N=20, n=7)
    traj["t"] = np.arange(20) * 0.04  # dt from t: 0.04 s
    traj["qdot"][10:, :] = 0.5  # every joint steps by 0.5 rad/s at iteration 10
    traj["v"] = np.zeros((20, 6))
    traj["v"][5:, 0] = 9.0  # the camera twist is not what is measured
    result = continuity(traj, window=0)
    assert result["peak_acceleration"] == pytest.approx(0.5 * np.sqrt(7) / 0.04)  # rad/s²
    assert result["max_jump"] == pytest.approx(0.5 * np.sqrt(7))


def test_iterations_g_realised_follow_the_ratio_of_a_known_projection():
    traj = trajectory(N=10)
    g = np.array([0.3, 0.4, 0.0, 0.0, 0.0, 0.0])  # ||g|| = 0.5
    traj["g"] = np.tile(g, (10, 1))
    kept = np.linspace(0.0, 0.9, 10)  # the projector keeps this share of g at each iteration
    traj["secondary"] = kept[:, None] * g
    result = secondary_freedom(traj)
    assert result["iterations_realised"] == int((kept > 0.5).sum()) == 4  # 0.6, 0.7, 0.8, 0.9
    assert result["realised_ratio_mean"] == pytest.approx(kept.mean())
    assert secondary_freedom(traj, threshold=0.05)["iterations_realised"] == 9


def test_the_projector_rank_counts_the_damped_directions_of_19():
    from qpvfs.laws import get_law
    from qpvfs.simulate import PROJECTOR_RANK_TOL

    rng = np.random.default_rng(3)
    J, e = rng.standard_normal((4, 6)), rng.standard_normal(4)
    g = np.linalg.pinv(J) @ rng.standard_normal(4)  # g in the task's row space
    cmd = get_law("dls", eta=1e-3).command(J, e, np.ones(4), g)
    assert np.linalg.matrix_rank(cmd.projector, tol=PROJECTOR_RANK_TOL) == 6  # every direction counts
    assert np.linalg.norm(cmd.secondary) < 1e-5 * np.linalg.norm(g)  # while almost nothing of g passes


def test_chattering_and_event_peaks_use_the_same_widened_transit():
    traj = trajectory(N=60)
    traj["h"][:, 0] = 0.0
    traj["h"][20:30, 0] = 0.5  # the transit: iterations 20..30 (h leaves 0 at 20, reaches 0 at 30)
    # window 3: iterations 17..33; the peak takes the steps arriving there, chattering the turns there
    for spike, peak_in, turn_in in ((15, False, False), (16, True, False), (17, True, True), (33, True, True),
                                    (34, False, False)):
        traj["qdot"][:] = 0.0
        traj["qdot"][:, 5] = 1.0  # the largest |qdot| sets the 1 % floor
        traj["qdot"][spike, 0] = 1.0  # a turn at the spike (steps of +1 then -1)
        events = continuity(traj, window=3)["events"]
        assert [ev["peak_acceleration"] for ev in events] == [pytest.approx(peak_in / DT)] * 2, spike
        assert chattering(traj, window=3) == {"total": 1, "at_events": int(turn_in)}, spike
