"""Metrics on synthetic trajectories whose answers are known by construction."""

import numpy as np
import pytest

from qpvfs.metrics import (
    activation_events,
    continuity,
    convergence,
    load_trajectory,
    oscillation_count,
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
    assert result["events"] == [
        {"iteration": 20, "row": 2, "kind": "leaves 0", "peak_acceleration": pytest.approx(np.hypot(2.0, 0.001) / DT)},
        {"iteration": 20, "row": 2, "kind": "reaches 1", "peak_acceleration": pytest.approx(np.hypot(2.0, 0.001) / DT)},
    ]


def test_activation_events_of_a_point_leaving_through_the_buffer():
    h = np.ones((6, 2))
    h[:, 1] = [1.0, 0.7, 0.2, 0.0, 0.0, 0.4]
    assert [(ev["iteration"], ev["row"], ev["kind"]) for ev in activation_events(h)] == [
        (1, 1, "leaves 1"),
        (3, 1, "reaches 0"),
        (5, 1, "leaves 0"),
    ]


def test_oscillations_count_only_inside_the_buffer():
    traj = trajectory(N=10)
    traj["qdot"][:, 1] = [1, -1, 1, -1, 1, -1, 1, -1, 1, -1]
    traj["h"][3:7, 0] = 0.5  # in the buffer at iterations 3..6: flips 3->4, 4->5, 5->6
    assert oscillation_count(traj) == 3
    traj["qdot"][:, 1] *= 1e-9  # a motionless robot has no sign
    traj["qdot"][0, 0] = 1.0
    assert oscillation_count(traj) == 0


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
