"""Free camera and Pinocchio arms: exact SE(3) integration, task Jacobian, limits."""

import numpy as np
import pinocchio as pin
import pytest

from qpvfs.camera import Camera, PointFeatures
from qpvfs.errors import DomainError, UnknownNameError
from qpvfs.robots import ARMS, TWIST_DAMPING, Arm, FreeCamera, pose_to_se3, se3_to_pose

TOL = {"exact": 1e-10, "finite_difference": 1e-6}
SQUARE = [[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]]
START = pose_to_se3([0.05, -0.02, 0.8, 0.1, -0.2, 0.3])


def _rz(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_pose_round_trip(rng):
    pose = np.concatenate([rng.normal(size=3), rng.uniform(-1.0, 1.0, size=3)])
    np.testing.assert_allclose(se3_to_pose(pose_to_se3(pose)), pose, atol=TOL["exact"])


def test_free_camera_pure_rotation_about_the_optical_axis_is_exact():
    omega, dt, steps = 0.7, 0.05, 40
    cam = FreeCamera(START)
    for _ in range(steps):
        cam.step(np.array([0.0, 0.0, 0.0, 0.0, 0.0, omega]), dt)
    # oMc(t) = oMc(0) Rz(omega t)  <=>  cMo(t) = Rz(-omega t) cMo(0)
    expected = pin.SE3(_rz(-omega * dt * steps), np.zeros(3)) * START
    np.testing.assert_allclose(cam.cMo.homogeneous, expected.homogeneous, atol=TOL["exact"])


def test_free_camera_screw_motion_follows_the_closed_form_helix():
    vz, omega, dt, steps = 0.1, -0.4, 0.02, 100
    cam = FreeCamera(START)
    for _ in range(steps):
        cam.step(np.array([0.0, 0.0, vz, 0.0, 0.0, omega]), dt)
    t = dt * steps
    oMc = START.inverse() * pin.SE3(_rz(omega * t), np.array([0.0, 0.0, vz * t]))
    np.testing.assert_allclose(cam.cMo.homogeneous, oMc.inverse().homogeneous, atol=TOL["exact"])
    cam.reset()
    np.testing.assert_allclose(cam.cMo.homogeneous, START.homogeneous, atol=TOL["exact"])


def test_free_camera_sideways_motion_while_turning_follows_the_closed_form_circle():
    """v orthogonal to omega couples rotation and translation: the camera, moving along its
    own x axis while turning about its z axis, runs on a circle of radius vx / omega
    (an integrator handling R and t apart replaces each step's arc by its chord, 3 mm off
    here)."""
    vx, omega, dt, steps = 0.2, 0.8, 0.02, 150
    cam = FreeCamera(START)
    for _ in range(steps):
        cam.step(np.array([vx, 0.0, 0.0, 0.0, 0.0, omega]), dt)
    a, r = omega * dt * steps, vx / omega
    c0Mc = pin.SE3(_rz(a), np.array([r * np.sin(a), r * (1.0 - np.cos(a)), 0.0]))
    oMc = START.inverse() * c0Mc
    np.testing.assert_allclose(cam.cMo.homogeneous, oMc.inverse().homogeneous, atol=TOL["exact"])


@pytest.fixture(params=sorted(ARMS))
def arm(request):
    model, home = ARMS[request.param]()
    return Arm(model, "camera", home, START)


def test_arm_places_the_target_at_the_initial_pose(arm):
    np.testing.assert_allclose(arm.cMo.homogeneous, START.homogeneous, atol=TOL["exact"])


def assert_task_jacobian_matches_finite_differences(arm, rng, atol):
    """The camera task's J at the arm's q against central differences of s along three
    random directions, stepped through ``pinocchio.integrate``."""
    features = PointFeatures(Camera(), SQUARE, START)
    model, q = arm.model, arm.q.copy()

    def s_at(qq):
        arm.set_configuration(qq)
        features.observe(arm.cMo)
        return features.s.copy()

    s_at(q)
    J = arm.task_jacobian(features.interaction().copy())
    step = 1e-6
    for _ in range(3):
        dq = rng.normal(size=model.nv)
        plus = s_at(pin.integrate(model, q, step * dq))
        minus = s_at(pin.integrate(model, q, -step * dq))
        np.testing.assert_allclose(J @ dq, (plus - minus) / (2 * step), atol=atol)


def test_arm_task_jacobian_matches_finite_differences(arm, rng):
    assert_task_jacobian_matches_finite_differences(arm, rng, TOL["finite_difference"])


def test_arm_camera_twist_is_consistent_with_the_free_camera(arm, rng):
    qdot = 0.1 * rng.normal(size=arm.dof)
    twist = arm.camera_twist(qdot)
    dt = 1e-6
    before = arm.cMo
    arm.step(qdot, dt)
    np.testing.assert_allclose(pin.log6(arm.cMo * before.inverse()).vector, -twist * dt, atol=1e-11)
    J = arm.cJc
    damped = J.T @ np.linalg.solve(J @ J.T + TWIST_DAMPING**2 * np.eye(6), twist)
    np.testing.assert_allclose(arm.twist_to_command(twist), damped, atol=1e-12)


def test_arm_respects_velocity_and_position_limits(arm):
    qdot = np.full(arm.dof, 100.0)
    q0 = arm.q.copy()
    arm.step(qdot, 0.01)
    np.testing.assert_allclose(arm.q - q0, arm.model.velocityLimit * 0.01, rtol=1e-12)  # direction kept
    for _ in range(200):
        arm.step(qdot, 0.1)
    np.testing.assert_allclose(arm.q, arm.model.upperPositionLimit)


def test_arm_refuses_bad_input():
    model, home = ARMS["arm6"]()
    with pytest.raises(UnknownNameError, match="camera_frame 'eye'"):
        Arm(model, "eye", home, START)
    with pytest.raises(DomainError, match=r"q0\[1\] must lie in"):
        Arm(model, "camera", [0.0, 5.0, 0.0, 0.0, 0.0, 0.0], START)


URDF = """<robot name="pan_tilt">
  <link name="base"/><link name="pan_link"/><link name="tool"/>
  <joint name="pan" type="revolute"><parent link="base"/><child link="pan_link"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="tilt" type="revolute"><parent link="pan_link"/><child link="tool"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" velocity="1" effort="1"/></joint>
</robot>
"""


def test_arm_from_urdf_with_a_camera_placement(tmp_path):
    path = tmp_path / "pan_tilt.urdf"
    path.write_text(URDF)
    arm = Arm.from_urdf(path, "tool", [0.3, -0.2], START, camera_placement=[0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
    assert arm.dof == 2 and arm.model.existFrame("camera")
    np.testing.assert_allclose(arm.cMo.homogeneous, START.homogeneous, atol=TOL["exact"])
    with pytest.raises(UnknownNameError, match="camera_frame 'flange'"):
        Arm.from_urdf(path, "flange", [0.0, 0.0], START, camera_placement=[0.0] * 6)


def test_a_pose_is_accepted_up_to_its_documented_range():
    from qpvfs.robots import POSE_MAX_ANGLE, POSE_MAX_TRANSLATION

    turn = pose_to_se3([0.0, 0.0, POSE_MAX_TRANSLATION, 0.0, 0.0, POSE_MAX_ANGLE])  # one full turn: R = I
    np.testing.assert_allclose(turn.rotation, np.eye(3), atol=1e-12)
    assert turn.translation[2] == POSE_MAX_TRANSLATION


@pytest.mark.parametrize(
    ("pose", "match"),
    [
        ([0, 0, 1, 1e160, 0, 0], r"^pose must have entries of magnitude at most 1e\+50 \(MAX_MAGNITUDE\); found 1e\+160"),
        ([0, 0, 1, 1e3, 0, 0], r"^pose rotation theta-u must have norm <= 2 pi rad \(one turn\); got 1000(\.0)?$"),
        ([0, 0, 1, 0, 0, 2 * np.pi + 1e-9], r"^pose rotation theta-u must have norm <= 2 pi rad"),
        ([0, 0, 1e300, 1e300, 0, 0], r"^pose must have entries of magnitude at most 1e\+50"),
        ([0, 0, 1e40, 1e40, 0, 0], r"^pose translation must have norm <= 1000 m; got 1e\+40$"),
        ([600.0, 0, 900.0, 0, 0, 0], r"^pose translation must have norm <= 1000 m; got 1081\.67"),
        ([0, 0, 1, np.nan, 0, 0], r"^pose must be finite; found nan at index \(3,\)$"),
    ],
)
def test_a_pose_out_of_range_is_refused_without_a_nan_rotation_or_a_warning(pose, match):
    """Issue 9: pose_to_se3([0, 0, 1, 1e160, 0, 0]) returned a NaN rotation."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # np.linalg.norm of 1e160 warned of an overflow
        with pytest.raises(DomainError, match=match):
            pose_to_se3(pose)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda model, home: FreeCamera(None), r"^cMo must be a pinocchio\.SE3; got None$"),
        (lambda model, home: FreeCamera(np.eye(4)), r"^cMo must be a pinocchio\.SE3; got array"),
        (lambda model, home: FreeCamera(pin.SE3(2 * np.eye(3), np.zeros(3))),
         r"^cMo rotation must be a rotation matrix \(R\^T R = I, det R = 1\); got \[\[2\.0"),
        (lambda model, home: FreeCamera(pin.SE3(np.diag([1.0, 1.0, -1.0]), np.zeros(3))), r"^cMo rotation must be"),
        (lambda model, home: FreeCamera(pin.SE3(np.eye(3), np.array([0, 0, np.nan]))),
         r"^cMo translation must be finite with norm <= 1000 m; got \[ 0\. +0\. nan\]$"),
        (lambda model, home: Arm(model, None, home, START), r"^camera_frame must be a frame name \(a string\); got None$"),
        (lambda model, home: Arm(model, "camera", home, None), r"^cMo must be a pinocchio\.SE3; got None$"),
        (lambda model, home: Arm(None, "camera", home, START), r"^model must be a pinocchio\.Model; got None$"),
    ],
)
def test_robots_refuse_a_wrong_type_naming_the_argument(make, match):
    with pytest.raises(DomainError, match=match):
        make(*ARMS["arm6"]())


def test_arm_from_urdf_refuses_a_bad_path_or_frame_and_keeps_urdfdom_quiet(tmp_path, capfd):
    good = tmp_path / "pan_tilt.urdf"
    good.write_text(URDF)
    with pytest.raises(DomainError, match=r"^camera_frame must be a frame name \(a string\); got None$"):
        Arm.from_urdf(good, None, [0.0, 0.0], START, camera_placement=[0.0] * 6)
    with pytest.raises(DomainError, match=r"^camera_frame must be a frame name \(a string\); got 3$"):
        Arm.from_urdf(good, 3, [0.0, 0.0], START)
    with pytest.raises(DomainError, match=r"^urdf must be the path of a URDF file; got None$"):
        Arm.from_urdf(None, "tool", [0.0, 0.0], START)
    (tmp_path / "bad.urdf").write_text("<robot><link>")
    with pytest.raises(DomainError, match=r"^urdf '.*bad\.urdf': not a valid URDF file \(urdfdom: Error=XML_ERROR"):
        Arm.from_urdf(tmp_path / "bad.urdf", "tool", None, START)
    with pytest.raises(DomainError, match=r"^urdf '.*none\.urdf': not a valid URDF file \(urdfdom: File .* does not exist"):
        Arm.from_urdf(tmp_path / "none.urdf", "tool", None, START)
    assert capfd.readouterr() == ("", "")  # urdfdom's C++ diagnostics did not reach the terminal


@pytest.mark.parametrize("kind", ["free_camera", *ARMS])
def test_every_robot_satisfies_the_robot_protocol(kind):
    """Issue 10: the loop tells robots apart by ``joint_space`` and ``q``, not by class."""
    from qpvfs.robots import Robot

    robot = FreeCamera(START) if kind == "free_camera" else Arm(ARMS[kind]()[0], "camera", ARMS[kind]()[1], START)
    assert isinstance(robot, Robot)
    assert robot.joint_space == (kind != "free_camera")
    assert (robot.q is None) == (not robot.joint_space)
    if robot.joint_space:
        assert robot.q.shape == (robot.model.nq,) and robot.dof == robot.model.nv


@pytest.mark.parametrize("kind", ["free_camera", *ARMS])
def test_a_pickled_robot_moves_on_as_the_original(kind):
    """Issue 10: robots go to worker processes; a copy taken mid-motion behaves the same."""
    import pickle

    robot = FreeCamera(START) if kind == "free_camera" else Arm(ARMS[kind]()[0], "camera", ARMS[kind]()[1], START)
    qdot = np.linspace(-0.3, 0.4, robot.dof)
    robot.step(qdot, 0.05)
    copy = pickle.loads(pickle.dumps(robot))
    for _ in range(3):
        np.testing.assert_array_equal(copy.step(qdot, 0.05), robot.step(qdot, 0.05))
        np.testing.assert_array_equal(copy.cMo.homogeneous, robot.cMo.homogeneous)
        np.testing.assert_array_equal(copy.task_jacobian(np.eye(6)), robot.task_jacobian(np.eye(6)))
    copy.reset()
    robot.reset()
    np.testing.assert_array_equal(copy.cMo.homogeneous, robot.cMo.homogeneous)


def test_the_documented_robot_kind_runs_in_the_closed_loop(monkeypatch):
    """docs/extending.md, "Adding a robot kind": its example satisfies Robot, and the loop logs the twist it
    applied (scaled down to vmax) apart from the command."""
    from pathlib import Path

    from qpvfs.robots import Robot
    from qpvfs.scenario import Scenario, load_scenario
    from qpvfs.simulate import simulate

    text = (Path(__file__).resolve().parent.parent / "docs" / "extending.md").read_text()
    doc = text.split("## Adding a robot kind", 1)[1].split("\n## ", 1)[0]
    namespace = {"__name__": "doc_example"}
    exec(doc.split("```python\n", 1)[1].split("```", 1)[0], namespace)
    SlowCamera = namespace["SlowCamera"]
    scenario = load_scenario("seed003_case1")
    assert isinstance(SlowCamera(scenario.initial), Robot)
    monkeypatch.setattr(Scenario, "build_robot", lambda self: SlowCamera(self.initial, vmax=0.05))
    traj = simulate(scenario, scenario.run("classical"), iterations=50).trajectory
    speed = np.hypot.reduce(traj["qdot_applied"][:, :3], axis=1)
    assert speed.max() <= 0.05 + 1e-12 and np.hypot.reduce(traj["qdot"][0, :3]) > 0.05
    np.testing.assert_array_equal(traj["v"], traj["qdot"])
    slow = [i for i in range(50) if np.hypot.reduce(traj["qdot"][i, :3]) <= 0.05]
    np.testing.assert_array_equal(traj["qdot_applied"][slow], traj["qdot"][slow])
