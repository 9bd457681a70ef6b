"""Stack scenarios ([[levels]]): parsing, task kinds, schedules and the stack loop."""

import re
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import null_space
from test_formulations import HQP_TOL

from qpvfs.activation import transient
from qpvfs.errors import ScenarioError
from qpvfs.hierarchy import Level, get_stack
from qpvfs.scenario import bundled_scenarios, load_scenario
from qpvfs.scenario.levels import Schedule
from qpvfs.scenario.toml import read_extended
from qpvfs.scenario.files import find_scenario
from qpvfs.simulate import make_loop, simulate


def _data(name="stack_joint_limits_arm7"):
    return read_extended(find_scenario(name))


def test_schedules_give_their_documented_values():
    step = Schedule("step", (1.0, 2.0), 1.0)
    assert [step.value(t) for t in (0.0, 0.99, 1.0, 1.5, 2.0, 3.0)] == [1, 1, 0, 0, 1, 1]
    ramp = Schedule("ramp", (1.0, 3.0), 1.0, 1.0, "smooth")
    assert ramp.value(0.5) == 1.0 and ramp.value(2.0) == 0.0 and ramp.value(4.5) == 1.0
    assert ramp.value(1.25) == pytest.approx(transient(0.25, 1.0))  # the transient of (48), falling
    assert ramp.value(3.25) == pytest.approx(1.0 - transient(0.25, 1.0))
    linear = Schedule("ramp", (1.0,), 0.0, 2.0, "linear")
    assert linear.value(2.0) == pytest.approx(0.5)
    rule = Schedule("rule", (), 0.0, 0.5, "linear", "camera", 0.1, True)
    assert rule.follow(0.0, True, 0.1) == pytest.approx(0.2) and rule.follow(0.1, False, 0.1) == 0.0
    assert rule.follow(0.9, True, 0.2) == 1.0


def test_joint_limit_rows_activate_in_the_buffer_as_48_mirrored():
    scenario = load_scenario("stack_joint_limits_arm7")
    from qpvfs.scenario.levels import make_task

    robot, features = scenario.build_robot(), scenario.features()
    task = make_task(scenario.levels[0], robot, features)
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    width = 0.2 * (hi - lo)
    q = robot.q.copy()
    q[0] = hi[0] - 0.25 * width[0]  # 3/4 of the way into the buffer
    q[1] = lo[1] + 2 * width[1]  # well outside it
    robot.set_configuration(q)
    J, e, h = task.rows(None)
    np.testing.assert_array_equal(J, np.eye(7))
    assert e[0] == pytest.approx(0.75 * width[0]) and e[1] == 0.0 and h[1] == 0.0
    assert h[0] == pytest.approx(transient(0.25 * width[0], width[0]))


def test_the_stack_loop_logs_every_level_and_its_qdot_is_the_stack_s():
    scenario = load_scenario("stack_joint_limits_arm7")
    result = simulate(scenario, scenario.run("continuous"), 30)
    traj = result.trajectory
    assert list(traj["level_names"]) == ["joints", "camera", "posture"]
    assert traj["e_joints"].shape == (30, 7) and traj["activation_posture"].shape == (30,)
    np.testing.assert_array_equal(traj["weights"][:, :7], traj["h_joints"] * traj["activation_joints"][:, None])
    np.testing.assert_array_equal(traj["e"], traj["e_camera"])
    # iteration 5 replayed by hand: the logged rows through the stack give the logged qdot
    i, n = 5, 7
    levels = [Level(np.eye(n), traj["e_joints"][i], traj["h_joints"][i])]
    arm = scenario.build_robot()
    arm.set_configuration(traj["q"][i])
    features = scenario.features()
    features.observe(arm.cMo)
    levels += [Level(arm.task_jacobian(features.interaction()), traj["e_camera"][i], traj["h_camera"][i]),
               Level(np.eye(n), traj["e_posture"][i], gain=0.5)]
    np.testing.assert_allclose(get_stack("continuous")(levels), traj["qdot"][i], atol=1e-12)


def test_a_step_removal_jumps_for_every_method_and_a_ramp_only_for_classical():
    scenario = load_scenario("stack_centering_arm7")
    peak = {}
    for label in ("classical_ramp", "continuous_ramp", "classical_step", "continuous_step"):
        traj = simulate(scenario, scenario.run(label), 700).trajectory
        acc = np.linalg.norm(np.diff(traj["qdot"], axis=0), axis=1) / scenario.dt
        peak[label] = acc[395:600].max()  # the removal, from t = 8 s (iteration 400)
    assert peak["continuous_ramp"] < 0.2 * peak["classical_ramp"]
    assert peak["classical_step"] == pytest.approx(peak["continuous_step"], rel=1e-6)
    assert peak["classical_step"] > peak["classical_ramp"]


@pytest.mark.parametrize("change, key, expected", [
    (lambda d: d["levels"][0].update(kind="gripper"), "levels[0].kind", "one of"),
    (lambda d: d["levels"][1].update(name="joints"), "levels[1].name", "unique"),
    (lambda d: d["levels"][0].update(buffer=0.7), "levels[0].buffer", "<= 0.5"),
    (lambda d: d["levels"][0].update(points=[0]), "levels[0].points", "one of the keys"),
    (lambda d: d["levels"][1].update(points=[0, 9]), "levels.camera.points", "below 4"),
    (lambda d: d["levels"][2].update(schedule={"kind": "ramp", "at": [2.0, 1.0], "duration": 1.0}),
     "levels[2].schedule.at", "increasing"),
    (lambda d: d["levels"][2].update(schedule={"kind": "ramp", "at": [1.0, 1.5], "duration": 1.0}),
     "levels[2].schedule.at", "apart"),
    (lambda d: d["levels"][2].update(schedule={"kind": "rule", "level": "nowhere", "below": 0.1}),
     "levels[2].schedule.level", "the name of a level"),
    (lambda d: d["levels"][2].update(schedule={"kind": "rule", "level": "camera"}),
     "levels[2].schedule.below", "exactly one of"),
    (lambda d: d["runs"][0].update(method="lqr"), "runs[0].method", "one of"),
    (lambda d: d["runs"][0].update(levels=["camera", "arm"]), "runs[0].levels", "level names"),
    (lambda d: d["runs"][0].update(constraints=[{"kind": "joint_limits"}]), "runs[0].constraints",
     "no constraints with formulation 'closed_form'"),
    (lambda d: d["runs"][0].update(formulation="wls"), "runs[0].formulation", "one of"),
    (lambda d: d["runs"][4].update(params={"ridge": -1.0}), "runs[4].params", "ridge"),
    (lambda d: d["runs"][4].update(backend="daqp"), "runs[4].backend",
     "backend 'daqp' (daqp's native hierarchical QP) solves the 'classical' method"),
    (lambda d: d["runs"][4].update(backend="cplex"), "runs[4].backend", "one of"),
    (lambda d: d["levels"][0].update(schedule="always"), "levels[0].schedule", "a table"),
    (lambda d: d["levels"][2].update(schedule={"kind": "step", "at": [1.0], "initial": 0.5}),
     "levels[2].schedule.initial", "0 or 1"),
    (lambda d: d["levels"][2].update(gain=0.0), "levels[2].gain", "> 0"),
    (lambda d: d["levels"][2].update(q_ref=[0.0] * 6), "levels.posture.q_ref", "7 joint positions"),
])
def test_bad_stack_entries_name_their_key(change, key, expected):
    data = _data()
    change(data)
    with pytest.raises(ScenarioError, match=rf"key '{re.escape(key)}'.*{re.escape(expected)}"):
        load_scenario(data)


def test_joint_space_levels_need_an_arm():
    data = _data("stack_centering_arm7")
    data["robot"] = {"kind": "free_camera"}
    data["levels"].append({"kind": "posture"})
    with pytest.raises(ScenarioError, match=r"levels.posture.kind.*needs a joint-space robot"):
        load_scenario(data)


def _conditions(levels):
    """The condition number of each level's active rows projected on what the levels above
    leave (sigma_max / the smallest singular value above 1e-12 sigma_max)."""
    n = levels[0].J.shape[1]
    held, out = np.zeros((0, n)), []
    for level in levels:
        rows = level.J[level.weights > 0.0]
        basis = null_space(held) if held.shape[0] else np.eye(n)
        sigma = np.linalg.svd(rows @ basis, compute_uv=False) if rows.size and basis.size else np.zeros(0)
        kept = sigma[sigma > 1e-12 * sigma.max(initial=0.0)]
        out.append(kept[0] / kept[-1] if kept.size else 1.0)
        held = np.vstack([held, rows])
    return out


STACK_SCENARIOS = [name for name, _ in bundled_scenarios() if load_scenario(name).levels]


@pytest.mark.parametrize("name", STACK_SCENARIOS)
def test_every_closed_form_stack_run_equals_its_hqp_cascade(name):
    """Every closed-form run of every bundled stack, its levels recorded over its first 10
    iterations, re-solved by the hqp cascade on proxsuite: the same command to the
    backend's accuracy times the condition number of the rows the stack holds (a QP's
    residual tolerance moves the solution by up to that factor; the arm's camera task has
    singular values down to 0.005), from the same inputs (a closed loop would amplify the
    difference)."""
    scenario = load_scenario(name)
    runs = [run for run in scenario.runs if run.formulation == "closed_form" and run.law != "weighted"]
    assert runs
    for run in runs:
        loop, calls = make_loop(scenario, run, 10), []
        inner = loop.law.command_unchecked

        def spy(levels, g, context, calls=calls, inner=inner):
            calls.append((levels, g, context))
            return inner(levels, g, context)

        loop.law.command_unchecked = spy
        for i in range(10):
            loop.step(i)
        cascade = replace(run, formulation="hqp", backend="proxsuite").build_law()
        for i, (levels, g, context) in enumerate(calls):
            ref = loop.log["qdot"][i]
            condition = max(_conditions(levels))
            np.testing.assert_allclose(cascade.command(levels, g, context=context).qdot, ref,
                                       atol=HQP_TOL["proxsuite"] * condition * (1.0 + np.abs(ref).max()),
                                       err_msg=f"{name}: {run.label}, iteration {i}")


def test_a_free_camera_runs_a_stack_of_camera_tasks():
    """image_points and point_centering need no joints: the centring stack on a free camera
    converges, and its command is the camera twist (v = qdot)."""
    data = _data("stack_centering_arm7")
    data["robot"] = {"kind": "free_camera"}
    scenario = load_scenario(data)
    result = simulate(scenario, scenario.run("continuous_ramp"))
    assert result.converged and result.final_error < 1e-7
    np.testing.assert_array_equal(result.trajectory["v"], result.trajectory["qdot"])


def test_a_run_without_the_level_a_rule_reads_is_refused():
    data = _data("stack_centering_arm7")
    run = next(r for r in data["runs"] if r["label"] == "continuous_rule")
    run["levels"] = ["centre_rule"]  # its rule reads "camera"
    with pytest.raises(ScenarioError, match=r"key 'runs\[\d+\]\.levels': run 'continuous_rule' stacks level "
                                            r"'centre_rule', whose rule reads level 'camera', which the run does "
                                            r"not stack"):
        load_scenario(data)
