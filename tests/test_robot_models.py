"""Real arms of example-robot-data (robot kind "model"): frames, limits, locked joints, home,
the camera task Jacobian, and their scenario keys."""

import numpy as np
import pinocchio as pin
import pytest

from qpvfs.errors import DomainError, ScenarioError, ShapeError, UnknownNameError
from qpvfs.robots import MODELS, Arm, model_arm, pose_to_se3, robot_model
from qpvfs.scenario import load_scenario
from test_robots import assert_task_jacobian_matches_finite_differences

START = pose_to_se3([0.05, -0.02, 0.8, 0.1, -0.2, 0.3])
# the manufacturers' joint ranges (rad) and speeds (rad/s), as example-robot-data's URDFs give them
PANDA_UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
PANDA_LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
PANDA_SPEED = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
UR5_SPEED = [3.15, 3.15, 3.15, 3.2, 3.2, 3.2]


@pytest.fixture(params=sorted(MODELS))
def arm(request):
    return model_arm(request.param, None, START)


def test_panda_is_its_seven_arm_joints_with_the_fingers_locked():
    model, home = robot_model("panda")
    names = [model.names[i] for i in range(1, model.njoints)]
    assert names == [f"panda_joint{i}" for i in range(1, 8)]
    assert (model.nq, model.nv) == (7, 7)
    assert not any(model.existJointName(f"panda_finger_joint{i}") for i in (1, 2))
    assert model.existFrame("panda_leftfinger") and model.existFrame("panda_hand_tcp")  # kept as fixed frames
    np.testing.assert_array_equal(model.upperPositionLimit, PANDA_UPPER)
    np.testing.assert_array_equal(model.lowerPositionLimit, PANDA_LOWER)
    np.testing.assert_array_equal(model.velocityLimit, PANDA_SPEED)
    # the SRDF's group state "default"
    np.testing.assert_array_equal(home, [0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])


def test_ur5_limits_and_home():
    model, home = robot_model("ur5")
    assert (model.nq, model.nv) == (6, 6)
    np.testing.assert_array_equal(model.velocityLimit, UR5_SPEED)
    np.testing.assert_allclose(model.upperPositionLimit, [2 * np.pi] * 2 + [np.pi] + [2 * np.pi] * 3)
    np.testing.assert_allclose(home, [0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])


def test_the_locked_fingers_do_not_move_the_hand():
    """The reduced model is the full one with the fingers held: the same flange and fingertip
    placements at any arm configuration."""
    import importlib.metadata

    from qpvfs.robots.model import _ROBOTS

    full = pin.buildModelFromUrdf(str(importlib.metadata.distribution("example-robot-data").locate_file(
        f"{_ROBOTS}/panda_description/urdf/panda.urdf")))
    reduced, home = robot_model("panda")
    q = home + 0.3
    q_full = np.concatenate([q, [0.001, 0.0]])  # the SRDF state of finger 1; finger 2 at its neutral 0

    def placements(model, config):
        data = model.createData()
        pin.framesForwardKinematics(model, data, config)
        return [data.oMf[model.getFrameId(name)].homogeneous
                for name in ("panda_link8", "panda_leftfinger", "panda_rightfinger")]

    np.testing.assert_allclose(placements(reduced, q), placements(full, q_full), atol=1e-12)


def test_the_default_camera_is_the_flange_frame(arm):
    spec = MODELS[arm.model.name]
    pin.framesForwardKinematics(arm.model, arm.data, arm.q)
    flange = arm.data.oMf[arm.model.getFrameId(spec.camera_frame)]
    np.testing.assert_allclose(arm.data.oMf[arm.frame].homogeneous, flange.homogeneous, atol=1e-14)
    # at the home the flange, so the optical axis, points down
    np.testing.assert_allclose(flange.rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-3)


def test_a_camera_placement_is_relative_to_the_camera_frame():
    placement = [0.05, 0.0, 0.02, 0.0, 0.0, np.pi / 4]
    arm = model_arm("panda", None, START, "panda_hand", placement)
    pin.framesForwardKinematics(arm.model, arm.data, arm.q)
    hand = arm.data.oMf[arm.model.getFrameId("panda_hand")]
    expected = hand * pose_to_se3(placement)
    np.testing.assert_allclose(arm.data.oMf[arm.frame].homogeneous, expected.homogeneous, atol=1e-14)


def test_the_target_is_placed_at_the_initial_pose(arm):
    np.testing.assert_allclose(arm.cMo.homogeneous, START.homogeneous, atol=1e-12)
    assert type(arm) is Arm and arm.euclidean_joints  # the compiled loop runs it


def test_the_camera_task_jacobian_matches_finite_differences(arm, rng):
    assert_task_jacobian_matches_finite_differences(arm, rng, atol=1e-6)


def test_the_arm_keeps_the_models_limits(arm):
    lo, hi = arm.model.lowerPositionLimit, arm.model.upperPositionLimit
    fast = 10.0 * arm.model.velocityLimit
    applied = arm.step(fast, 0.01)
    np.testing.assert_allclose(np.abs(applied).max() / arm.model.velocityLimit[np.argmax(np.abs(applied))], 1.0)
    for _ in range(200):
        arm.step(fast, 0.05)
    assert np.all(arm.q <= hi) and np.all(arm.q >= lo)
    np.testing.assert_allclose(arm.q, hi)  # every joint driven to its upper limit


def test_bad_names_frames_and_configurations_are_refused():
    with pytest.raises(UnknownNameError, match=r"unknown robot model 'kuka'; available: panda, ur5"):
        robot_model("kuka")
    with pytest.raises(UnknownNameError, match=r"camera_frame 'flange' is not a frame of model 'panda'"):
        model_arm("panda", None, START, "flange")
    with pytest.raises(DomainError, match=r"camera_frame must be a frame name \(a string\); got 3"):
        model_arm("panda", None, START, 3)
    with pytest.raises(ShapeError, match=r"q0 must have length 7; got length 6"):
        model_arm("panda", [0.0] * 6, START)
    with pytest.raises(DomainError, match=r"q0\[3\] must lie in \[-3.0718, -0.0698\]; got 0.0"):
        model_arm("panda", [0.0] * 7, START)
    with pytest.raises(DomainError, match=r"camera_placement rotation theta-u must have norm <= 2 pi"):
        model_arm("ur5", None, START, None, [0, 0, 0, 7.0, 0, 0])


def _scenario(**robot):
    data = load_scenario_data("seed000_exp1_panda")
    data["robot"] = {"kind": "model", **robot}
    return data


def load_scenario_data(name):
    from qpvfs.scenario import find_scenario
    from qpvfs.scenario.toml import read_extended

    return read_extended(find_scenario(name))


def test_a_scenario_loads_a_model_by_name():
    scenario = load_scenario(_scenario(name="ur5"))
    robot = scenario.build_robot()
    assert robot.model.name == "ur5" and robot.dof == 6
    np.testing.assert_allclose(robot.q, robot_model("ur5")[1])
    np.testing.assert_allclose(robot.cMo.homogeneous, scenario.initial.homogeneous, atol=1e-12)


@pytest.mark.parametrize("robot, match", [
    ({}, r"key 'robot.name': expected one of \['panda', 'ur5'\]; found 'nothing \(missing key\)'"),
    ({"name": "kuka"}, r"key 'robot.name': expected one of \['panda', 'ur5'\]; found 'kuka'"),
    ({"name": "panda", "urdf": "x.urdf"}, r"key 'robot.urdf': expected only keys that apply to robot.kind = 'model'"),
    ({"name": "panda", "camera_frame": "lens"}, r"key 'robot.camera_frame': camera_frame 'lens' is not a frame"),
    ({"name": "panda", "q0": [0.0]}, r"key 'robot.q0': q0 must have length 7; got length 1"),
])
def test_scenario_keys_of_a_model_are_checked(robot, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_scenario(**robot))


def test_name_applies_to_models_only():
    data = load_scenario_data("seed000_exp1_arm7")
    data["robot"]["name"] = "panda"
    with pytest.raises(ScenarioError, match=r"key 'robot.name': expected only keys that apply to robot.kind = 'arm7'"):
        load_scenario(data)


@pytest.mark.parametrize("name", [f"{seed}_{exp}_{robot}" for seed, exps in
                                  (("seed000", ("exp1", "exp2", "exp3")), ("seed003", ("case1", "case2", "case3")))
                                  for exp in exps for robot in ("panda", "ur5")])
def test_every_seed_experiment_has_a_scenario_on_each_model(name):
    scenario = load_scenario(name)
    assert scenario.robot.kind == "model" and scenario.robot.name == name.rsplit("_", 1)[1]
    np.testing.assert_allclose(scenario.build_robot().cMo.homogeneous, scenario.initial.homogeneous, atol=1e-12)


def test_the_documented_model_example_loads():
    from pathlib import Path

    import tomllib

    doc = (Path(__file__).resolve().parent.parent / "docs" / "scenarios.md").read_text()
    section = doc.split("## Real robot models\n", 1)[1].split("\n## ", 1)[0]
    data = load_scenario_data("seed000_exp1")
    data.update(tomllib.loads(section.split("```toml\n", 1)[1].split("```", 1)[0]))
    robot = load_scenario(data).build_robot()
    pin.framesForwardKinematics(robot.model, robot.data, robot.q)
    hand = robot.data.oMf[robot.model.getFrameId("panda_hand")]
    np.testing.assert_allclose(robot.data.oMf[robot.frame].translation, hand.act(np.array([0.05, 0.0, 0.02])))


def test_each_arm_gets_its_own_copy_of_the_model():
    """model_arm adds its camera frame to a copy: the parsed model stays as loaded."""
    frames = robot_model("panda")[0].nframes
    model_arm("panda", None, START, "panda_hand", [0.1, 0, 0, 0, 0, 0])
    assert robot_model("panda")[0].nframes == frames and not robot_model("panda")[0].existFrame("camera")
