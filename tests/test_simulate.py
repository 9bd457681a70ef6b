"""The closed loop on the bundled scenarios: the papers' qualitative claims, the log."""

import argparse
import io

import numpy as np
import pinocchio as pin
import pytest
from rich.console import Console

from qpvfs.commands import add_run_parser, add_scenarios_parser
from qpvfs.errors import DomainError, QpvfsError, ScenarioError
from qpvfs.metrics import continuity
from qpvfs.scenario import RunSpec, load_scenario
from qpvfs.simulate import run_scenario, simulate
from qpvfs.trajectory import CONSTANT_KEYS

# Thresholds of the claims, in one place.
CLAIM = {
    "jump_ratio": 10.0,  # Exp. 1: acceleration peak of (17), (18) over (43)
    "border_switches": 10,  # Exp. 2: times (18) switches the point in or out of its inverse
    "event_peak_ratio": 5.0,  # Exp. 3: event acceleration peak of (19), eta = 1e-6, over (43), and over eta = 1e-2
    "arm_peak_ratio": 3.0,  # Exp. 3 on the arms: joint acceleration peak of (19), eta = 1e-6, over (43)
    "decay_band": (0.975, 0.985),  # Case 1: e_{k+1}/e_k of classical, 1 - gain dt = 0.98
    "realised": 0.5,  # Cases 2-3: ||P g|| / ||g|| counted as realised
    "realised_span": 30,  # ... over at least this many consecutive iterations
}


def _run(name, label, iterations=None):
    scenario = load_scenario(name)
    return scenario, simulate(scenario, scenario.run(label), iterations)


def _acceleration(scenario, result):
    """||dv/dt|| of the camera twist, iterations 1.. (the first step starts from rest)."""
    return np.linalg.norm(np.diff(result.trajectory["v"], axis=0), axis=1)[1:] / scenario.dt


def _longest_run(mask):
    best = current = 0
    for value in mask:
        current = current + 1 if value else 0
        best = max(best, current)
    return best


def test_exp1_discontinuous_laws_jump_when_the_point_enters_and_the_continuous_law_does_not():
    peaks = {}
    for label in ("full_approx", "no_approx", "continuous"):
        scenario, result = _run("seed000_exp1", label, 600)
        h = result.trajectory["h"][:, 2]
        assert h[0] == 0.0 and 50 < int(np.argmax(h > 0)) < 500  # enters during the servo
        acceleration = _acceleration(scenario, result)
        peaks[label] = acceleration.max()
        if label != "continuous":
            # the jump is where the law's inverse takes the row in: at h > 0 for (17), where
            # h ||J_i|| passes the pseudo-inverse's rank threshold for (18)
            entry = int(np.argmax(np.diff(result.trajectory["projector_rank"]) != 0)) + 1
            assert int(np.argmax(h > 0)) <= entry < int(np.argmax(h > 1e-12))
            assert abs(int(np.argmax(acceleration)) + 1 - entry) <= 3
    for label in ("full_approx", "no_approx"):
        assert peaks[label] >= CLAIM["jump_ratio"] * peaks["continuous"]


def test_exp2_no_approx_oscillates_at_the_border_and_continuous_converges():
    # (18) takes the point in and out of its inverse (the rank of HJ changes) near the
    # border, where h ||J_i|| is at the pseudo-inverse's rank threshold; (43) enters once
    _, no_approx = _run("seed000_exp2", "no_approx")
    assert np.count_nonzero(np.diff(no_approx.trajectory["projector_rank"])) >= CLAIM["border_switches"]
    _, continuous = _run("seed000_exp2", "continuous")
    assert np.count_nonzero(np.diff(continuous.trajectory["projector_rank"])) <= 2
    h = continuous.trajectory["h"][:, ::2].min(axis=1)
    assert continuous.converged and h.min() > 0.0 and h.min() < 0.5  # in the buffer, never out


def test_exp3_small_eta_dls_peaks_at_the_rank_changes_and_the_continuous_law_does_not():
    peaks, events = {}, {}
    for label in ("dls_eta1e-6", "dls_eta1e-2", "continuous"):
        scenario, result = _run("seed000_exp3", label, 900)  # every point is back in by ~800
        traj = result.trajectory
        in_view = (traj["h"][:, ::2] > 0.0).sum(axis=1)
        assert in_view[0] == 8 and in_view[-1] == 8 and _longest_run(in_view == 2) >= 200  # the two-point span
        events[label] = continuity(traj)["events"]
        left = {e["row"] for e in events[label] if e["kind"] == "reaches 0"}
        back = {e["row"] for e in events[label] if e["kind"] == "leaves 0"}
        assert len(left) >= 6 and back == left  # six points leave and every one re-enters
        peaks[label] = max(e["peak_acceleration"] for e in events[label])
    top = max(events["dls_eta1e-6"], key=lambda e: e["peak_acceleration"])
    assert top["kind"] == "leaves 0"  # the largest jump is at a re-entry (two points -> three)
    assert peaks["dls_eta1e-6"] >= CLAIM["event_peak_ratio"] * peaks["continuous"]
    assert peaks["dls_eta1e-6"] >= CLAIM["event_peak_ratio"] * peaks["dls_eta1e-2"]  # the damping cuts the peak
    assert _run("seed000_exp3", "continuous")[1].converged


@pytest.mark.parametrize("name", ["seed000_exp3_arm6", "seed000_exp3_arm7"])
def test_exp3_on_the_arms_keeps_the_joints_off_their_limits_and_the_continuous_law_smoother(name):
    peaks = {}
    for label in ("dls_eta1e-6", "continuous"):
        scenario, result = _run(name, label)
        model, q = scenario.build_robot().model, result.trajectory["q"]
        assert np.all((q > model.lowerPositionLimit) & (q < model.upperPositionLimit))  # no clamp
        assert result.converged and _longest_run((result.trajectory["h"][:, ::2] > 0).sum(axis=1) == 2) >= 400
        dq = np.diff(q, axis=0) / scenario.dt  # the velocity the arm applied, from its joint positions
        np.testing.assert_allclose(result.trajectory["qdot_applied"][:-1], dq, atol=1e-9)
        peaks[label] = continuity(result.trajectory)["peak_acceleration"]
    assert peaks["dls_eta1e-6"] >= CLAIM["arm_peak_ratio"] * peaks["continuous"]


def test_case1_classical_decreases_every_error_component_exponentially():
    scenario, result = _run("seed003_case1", "classical", 600)
    e = result.trajectory["e"]
    moving = np.abs(e[0]) > 1e-9
    ratio = e[1:, moving] / e[:-1, moving]
    low, high = CLAIM["decay_band"]
    assert np.all((ratio > low) & (ratio < high))
    assert np.abs(e[:, ~moving]).max() < 1e-12  # the components at zero stay there


def test_case1_norm_alone_is_unstable_near_zero_and_switching_converges():
    _, norm = _run("seed003_case1", "norm")
    en, qdot = norm.trajectory["error_norm"], norm.trajectory["qdot"]
    assert en[200] < 0.1 * en[0]  # the norm first decreases fast
    assert not norm.converged and en[-500:].min() > 1e-4  # then stalls near zero
    flips = np.sum(np.diff(np.sign(np.diff(qdot[-500:], axis=0)), axis=0) != 0, axis=0)
    assert flips.min() > 100  # with a chattering command
    for label in ("norm_switched", "classical", "large_projection_adaptive"):
        assert _run("seed003_case1", label)[1].converged, label


def test_case1_gain_lambda0_norm_converges_extremely_slowly():
    _, slow = _run("seed003_case1", "classical_gain_norm")
    _, fast = _run("seed003_case1", "classical")
    assert slow.final_error > 1e-2 > 1e6 * fast.final_error


@pytest.mark.parametrize("name", ["seed003_case2", "seed003_case3"])
def test_large_projection_realises_the_secondary_task_and_the_classical_projector_none(name):
    scenario = load_scenario(name)
    g = np.linalg.norm(scenario.secondary.g)
    runs = {label: simulate(scenario, scenario.run(label), 400).trajectory for label in ("classical", "large_projection")}
    share = {label: np.linalg.norm(traj["secondary"], axis=1) / g for label, traj in runs.items()}
    assert runs["classical"]["projector_rank"].max() == 0 and runs["large_projection"]["projector_rank"][0] == 5
    assert share["classical"].max() < 1e-10  # eight features, rank 6: I - J^+ J = 0
    assert _longest_run(share["large_projection"] > CLAIM["realised"]) >= CLAIM["realised_span"]
    assert share["large_projection"][-100:].max() < 1e-6  # switched back to the classical one


def test_run_scenario_writes_one_trajectory_per_label(tmp_path):
    scenario = load_scenario("seed000_exp1")
    results = run_scenario(scenario, tmp_path, labels=["dls"], iterations=50)
    assert [r.label for r in results] == ["dls_eta1e-9", "dls_eta1e-3", "dls_eta1"]
    data = np.load(tmp_path / "dls_eta1e-3.npz")
    assert str(data["law"]) == "dls" and '"eta": 0.001' in str(data["params"])
    assert data["t"].shape == (50,) and data["qdot"].shape == (50, 6) == data["secondary"].shape
    assert data["e"].shape == data["s"].shape == data["h"].shape == (50, 4)
    assert data["behind"].shape == (50, 2) and data["pose"].shape == (50, 6)
    assert data["g"].shape == (50, 6) and not data["g"].any() and data["law_us"].min() > 0
    assert np.all(data["projector_rank"] == 6)  # damping: I - A^dagger A is never singular
    assert np.all(np.load(tmp_path / "dls_eta1e-9.npz")["projector_rank"] == 4)  # one point: 6 - 2
    np.testing.assert_allclose(data["pose"][0], [0.0, 0.21, 1.0, 0.0, 0.0, np.deg2rad(39.0)], atol=1e-12)
    with pytest.raises(ScenarioError, match=r"has no run named \['pid'\]"):
        run_scenario(scenario, labels=["pid"])
    with pytest.raises(ScenarioError, match=r"has no run named \['pid'\] \(by label or law\)"):
        run_scenario(scenario, labels=["dls", "pid"])  # a typo is not hidden by a match
    assert scenario.select("dls") == scenario.select(["dls"])  # one name as a bare string


def test_a_point_behind_the_camera_is_flagged_and_the_command_stays_finite():
    scenario = load_scenario({
        "robot": {"kind": "free_camera"},
        "target": {"points": [[-0.1, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, -1.5]]},
        "poses": {"rotation_unit": "deg", "initial": [0.0, 0.0, 1.0, 0, 0, 0], "desired": [0.0, 0.0, 2.0, 0, 0, 0]},
        "control": {"interaction": "current", "dt": 0.04, "iterations": 200},
        "runs": [{"law": "no_approx"}],
    })
    traj = simulate(scenario, scenario.runs[0]).trajectory
    assert traj["behind"][0].tolist() == [False, False, True]
    assert np.all(traj["h"][traj["behind"].repeat(2, axis=1)] == 0.0)
    assert np.all(np.isfinite(traj["qdot"])) and not traj["behind"][-1].any()  # it came into view


@pytest.mark.parametrize("arm", ["arm6", "arm7"])
def test_the_claims_hold_with_the_camera_on_an_arm(arm):
    _, classical = _run(f"seed003_case1_{arm}", "classical")
    assert classical.converged
    scenario, jump = _run(f"seed000_exp1_{arm}", "no_approx", 400)
    _, smooth = _run(f"seed000_exp1_{arm}", "continuous", 400)
    assert _acceleration(scenario, jump).max() >= CLAIM["jump_ratio"] * _acceleration(scenario, smooth).max()


def test_on_the_redundant_arm_the_classical_projector_keeps_one_direction():
    scenario = load_scenario("seed003_case2_arm7_posture")
    realised = {
        label: np.linalg.norm(simulate(scenario, scenario.run(label), 300).trajectory["secondary"], axis=1)
        for label in ("classical", "large_projection")
    }
    assert realised["classical"].max() > 1e-3  # rank 6 task, 7 joints: a 1-D null space
    assert realised["large_projection"][:50].mean() > 2 * realised["classical"][:50].mean()


def test_a_law_error_stops_the_run_as_diverged(monkeypatch):
    scenario = load_scenario("seed003_case1")
    real = RunSpec.build_law

    class Failing:
        needs_context = False

        def __init__(self, law):
            self.law, self.calls = law, 0

        def command_unchecked(self, *args):
            self.calls += 1
            if self.calls > 5:
                raise QpvfsError("non-finite command")
            return self.law.command_unchecked(*args)

    monkeypatch.setattr(RunSpec, "build_law", lambda run: Failing(real(run)))
    result = simulate(scenario, scenario.run("classical"))
    assert result.status == "diverged" and result.iterations == 5 and "iteration 5: non-finite" in result.message
    assert result.trajectory["qdot"].shape == (5, 6) and np.all(np.isfinite(result.trajectory["qdot"]))


def test_run_and_scenarios_commands(tmp_path):
    parser = argparse.ArgumentParser()
    commands = parser.add_subparsers(dest="command", required=True)
    add_run_parser(commands)
    add_scenarios_parser(commands)
    console = Console(file=io.StringIO(), width=120)
    args = parser.parse_args(["run", "seed003_case1", "--law", "classical", "--iterations", "30", "--out", str(tmp_path)])
    results = args.func(args, console)
    assert [r.label for r in results] == ["classical", "classical_gain_norm"]  # by label or law name
    assert (tmp_path / "classical_gain_norm.npz").is_file()
    assert "max_iterations" in console.file.getvalue()
    args = parser.parse_args(["run", "seed003_case1", "--law", "classical", "--out", str(tmp_path)])
    args.func(args, console)  # the full horizon: classical gets under tol and stays there
    norm = np.load(tmp_path / "classical.npz")["error_norm"]
    settled = np.flatnonzero(norm > 1e-5)[-1] + 1  # the scenario's tolerance
    row = next(line for line in console.file.getvalue().splitlines()[::-1] if line.startswith("│ classical "))
    assert settled < norm.size and row.split("│")[3:5] == [f" {norm.size:>10} ", f" {settled:>12} "]
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "seed003_case1", "--iterations", "0"])
    args = parser.parse_args(["scenarios"])
    names = [name for name, _ in args.func(args, console)]
    assert "seed000_exp1" in names and "seed003_case3_arm7" in names
    assert "Marey & Chaumette 2010, Case 1" in console.file.getvalue()


def test_a_horizon_below_one_iteration_is_refused():
    scenario = load_scenario("seed003_case1")
    for bad in (0, -3, 2.5, True):
        with pytest.raises(DomainError, match=r"iterations must be an integer >= 1; got"):
            simulate(scenario, scenario.run("classical"), bad)


def test_a_law_failing_mid_run_ends_it_as_diverged_with_the_last_error():
    scenario = load_scenario("seed000_exp1")  # a point enters through the buffer at ~125
    run = RunSpec(label="capped", law="continuous", params={"max_buffer": 0})
    result = simulate(scenario, run, 200)
    assert result.status == "diverged" and "max_buffer=0" in result.message
    assert 100 < result.iterations < 200 and result.message.startswith(f"iteration {result.iterations}:")
    assert result.final_error == pytest.approx(result.trajectory["error_norm"][-1], rel=1e-12)


def test_the_log_grows_with_the_run_and_holds_the_same_rows(monkeypatch):
    from qpvfs import simulate as module

    scenario = load_scenario("seed003_case2_arm7_posture")  # an arm: every log array
    run = scenario.run("classical")
    whole = simulate(scenario, run, 50).trajectory
    monkeypatch.setattr(module, "LOG_CHUNK", 8)  # 8 -> 16 -> 32 -> 50 rows
    grown = simulate(scenario, run, 50).trajectory
    assert grown.keys() == whole.keys()
    for name in whole:
        assert grown[name].shape[0] == (7 if name in CONSTANT_KEYS else 50)
        if name != "law_us":  # wall time
            np.testing.assert_array_equal(grown[name], whole[name], err_msg=name)
    loop = module.ClosedLoop(scenario, run, 10**11)  # a generous cap allocates one chunk
    assert loop.log["qdot"].shape[0] == 8 and loop._projectors.shape[0] == 8


def test_progress_is_reported_every_100_iterations_and_at_the_end():
    scenario = load_scenario("seed003_case1")
    calls = []
    simulate(scenario, scenario.run("classical"), 250, on_step=calls.append)
    assert calls == [100, 200, 250]


def test_a_solver_failure_at_the_first_iteration_is_a_diverged_run(monkeypatch):
    """Issue 9: any QpvfsError of the law or its solver ends the run as diverged, never a traceback."""
    from qpvfs.errors import SolverError

    scenario = load_scenario("seed003_case1")

    class Infeasible:
        needs_context = False

        def command_unchecked(self, *args):
            raise SolverError("proxsuite: primal infeasible", status="PRIMAL_INFEASIBLE")

    monkeypatch.setattr(RunSpec, "build_law", lambda run: Infeasible())
    result = simulate(scenario, scenario.run("classical"), 10)
    assert (result.status, result.iterations, result.message) == ("diverged", 0, "iteration 0: proxsuite: primal infeasible")
    features = scenario.features()
    features.observe(scenario.initial)
    assert result.final_error == pytest.approx(np.linalg.norm(features.s - features.s_star), rel=1e-12)
    assert result.trajectory["qdot"].shape == (0, 6)


@pytest.mark.parametrize("kernels", ["numba", "numpy"])
def test_a_non_finite_state_ends_the_run_as_diverged_with_no_nan_logged(monkeypatch, kernels):
    """A pose turned NaN (here by the law's third call, before the loop integrates) ends the
    run at the next iteration, on the compiled path and on the numpy reference."""
    from qpvfs.compiled import compiled, numpy_reference
    from qpvfs.simulate import ClosedLoop

    if kernels == "numba" and not compiled():
        pytest.skip("QPVFS_KERNELS=numpy")

    scenario = load_scenario("seed003_case1")
    run = scenario.run("classical")
    real, robots = run.build_law(), []

    class Breaking:
        needs_context = False

        def command_unchecked(self, J, e, h, g, context=None):
            if len(robots) == 3:
                robots[0].cMo = pin.SE3(robots[0].cMo.rotation, np.array([np.nan, 0.0, 1.0]))
            robots.append(None)
            return real.command_unchecked(J, e, h, g)

    build = ClosedLoop.__init__

    def init(loop, *args):
        build(loop, *args)
        assert (loop._fast is None) == (kernels == "numpy")
        robots.append(loop.robot)

    monkeypatch.setattr(RunSpec, "build_law", lambda self: Breaking())
    monkeypatch.setattr(ClosedLoop, "__init__", init)
    if kernels == "numpy":
        with numpy_reference():
            result = simulate(scenario, run, 10)
    else:
        result = simulate(scenario, run, 10)
    assert result.status == "diverged" and result.message.startswith("iteration 3: ")
    assert result.iterations in (3, 4) and np.isfinite(result.trajectory["qdot"][:3]).all()


def test_save_trajectory_writes_only_inside_its_folder_and_atomically(tmp_path, monkeypatch):
    from qpvfs import simulate as module
    from qpvfs.simulate import RunResult, save_trajectory

    scenario = load_scenario("seed003_case1")
    run = scenario.run("classical")
    result = simulate(scenario, run, 3)
    out = tmp_path / "out"
    for label in ("../x", "/abs/x", "a/b", "a\0b"):  # ".." is "...npz", a file inside
        bad = RunResult(label, "classical", "max_iterations", 3, 0.0, trajectory=result.trajectory)
        with pytest.raises(DomainError, match=r"^file name .* expected one file name"):
            save_trajectory(bad, run, scenario.dt, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and list(out.iterdir()) == []
    path = save_trajectory(result, run, scenario.dt, out)
    before = path.read_bytes()

    def interrupted(file, **arrays):
        file.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(module.np, "savez", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_trajectory(result, run, scenario.dt, out)
    assert path.read_bytes() == before and [p.name for p in out.iterdir()] == ["classical.npz"]


def test_save_trajectory_to_a_file_or_below_one_names_its_folder(tmp_path):
    """A file where the folder should be, or above it, was a raw FileExistsError or
    NotADirectoryError (issue 23)."""
    from qpvfs.simulate import save_trajectory

    scenario = load_scenario("seed003_case1")
    run = scenario.run("classical")
    result = simulate(scenario, run, 2)
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(DomainError, match=r"^out_dir '.*file': expected a folder; found a file$"):
        save_trajectory(result, run, scenario.dt, tmp_path / "file")
    with pytest.raises(DomainError, match=r"^out_dir '.*file/below': cannot create or write to this folder"):
        save_trajectory(result, run, scenario.dt, tmp_path / "file" / "below")
    assert (tmp_path / "file").read_text() == "not a folder"


def test_run_scenario_checks_its_folder_before_the_first_run(tmp_path, monkeypatch):
    from qpvfs import simulate as module

    monkeypatch.setattr(module, "simulate", lambda *args: pytest.fail("ran before checking the folder"))
    (tmp_path / "file").write_text("")
    with pytest.raises(DomainError, match=r"^out '.*file': expected a folder; found a file$"):
        run_scenario(load_scenario("seed003_case1"), tmp_path / "file")


@pytest.mark.parametrize(("name", "label"), [("seed003_case2", "large_projection"),
                                             ("seed003_case2_arm7_posture", "large_projection")])
def test_a_pickled_scenario_of_a_built_loop_runs_the_same(name, label):
    """Issue 10: scenarios go to worker processes; the copy of one whose loop was built (its
    robot and secondary motion made) gives the same trajectory, array for array."""
    import pickle

    from qpvfs.simulate import ClosedLoop

    scenario = load_scenario(name)
    loop = ClosedLoop(scenario, scenario.run(label), iterations=5)
    for i in range(5):
        loop.step(i)
    copy = pickle.loads(pickle.dumps(loop.scenario))
    a, b = simulate(scenario, scenario.run(label), 60), simulate(copy, copy.run(label), 60)
    assert (a.status, a.iterations) == (b.status, b.iterations) == ("max_iterations", 60)
    for key in a.trajectory.keys() - {"law_us"}:
        np.testing.assert_array_equal(b.trajectory[key], a.trajectory[key], err_msg=key)
    robot = pickle.loads(pickle.dumps(loop.robot))
    np.testing.assert_array_equal(robot.cMo.homogeneous, loop.robot.cMo.homogeneous)


def test_a_saved_trajectory_loads_back_array_for_array(tmp_path):
    """qpvfs.trajectory: what save_trajectory writes, load_trajectory reads back (with the
    run's metadata); a file that is not an archive is a DomainError naming it."""
    from qpvfs.trajectory import load_trajectory, save_trajectory

    scenario = load_scenario("seed003_case1_arm7")
    run = scenario.run("classical")
    result = simulate(scenario, run, iterations=20)
    loaded = load_trajectory(save_trajectory(result, run, scenario.dt, tmp_path))
    assert result.path == tmp_path / "classical.npz"
    assert loaded.keys() == {*result.trajectory, "label", "law", "params", "status", "dt"}
    for key, array in result.trajectory.items():
        np.testing.assert_array_equal(loaded[key], array, err_msg=key)
    assert (str(loaded["law"]), str(loaded["status"]), float(loaded["dt"])) == ("classical", result.status, scenario.dt)
    (tmp_path / "bad.npz").write_text("not a zip")
    with pytest.raises(DomainError, match=r"bad\.npz': not a readable trajectory \(\.npz\) file \(not an \.npz"):
        load_trajectory(tmp_path / "bad.npz")


@pytest.mark.parametrize("needs_context", [False, True])
def test_the_loop_calls_command_unchecked_with_a_context_only_for_a_law_reading_it(monkeypatch, needs_context):
    """Issue 10: one law interface in the loop; the context holds the iteration's s and q."""
    from qpvfs.simulate import ClosedLoop

    scenario = load_scenario("seed003_case1_arm7")
    run = scenario.run("classical")
    real, seen = run.build_law(), []

    class Law:
        def command_unchecked(self, J, e, h, g, context=None):
            seen.append(None if context is None else (context.s.copy(), context.q.copy()))
            return real.command_unchecked(J, e, h, g)

    Law.needs_context = needs_context
    monkeypatch.setattr(RunSpec, "build_law", lambda self: Law())
    loop = ClosedLoop(scenario, run, iterations=2)
    for i in range(2):
        loop.step(i)
    if not needs_context:
        assert seen == [None, None]
    for i, (s, q) in enumerate([] if not needs_context else seen):
        np.testing.assert_array_equal(s, loop.log["s"][i])
        np.testing.assert_array_equal(q, loop.log["q"][i])
    assert not np.array_equal(loop.log["q"][0], loop.log["q"][1])
