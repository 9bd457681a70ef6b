"""Scenario files: loading, units, inheritance, and errors that name key, type and value."""

import copy
import re
from pathlib import Path

import numpy as np
import pytest

from qpvfs.errors import ScenarioError, UnknownNameError
from qpvfs.scenario import bundled_scenarios, find_scenario, load_scenario
from qpvfs.scenario.toml import read_extended

MINIMAL = {
    "description": "a test scenario",
    "robot": {"kind": "free_camera"},
    "target": {"points": [[-0.1, 0.0, 0.0], [0.1, 0.0, 0.0]]},
    "poses": {"rotation_unit": "deg", "initial": [0.0, 0.0, 1.0, 0.0, 0.0, 90.0], "desired": [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]},
    "control": {"interaction": "desired", "dt": 0.04, "iterations": 10},
    "runs": [{"label": "c", "law": "continuous", "params": {"gain": 0.5}}],
}


def _with(path, value):
    """MINIMAL with the dotted key ``path`` set to ``value`` (None deletes it)."""
    data = copy.deepcopy(MINIMAL)
    *parents, last = path.split(".")
    table = data
    for key in parents:
        table = table[int(key)] if key.isdigit() else table.setdefault(key, {})
    if value is None:
        del table[last]
    else:
        table[last] = value
    return data


def test_minimal_scenario_loads_with_documented_defaults():
    sc = load_scenario(MINIMAL)
    assert sc.tolerance == 1e-4 and sc.stop_at_tolerance and sc.secondary is None
    assert sc.camera.width == 640 and sc.runs[0].params == {"gain": 0.5}
    np.testing.assert_allclose(sc.initial.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)


def test_degrees_and_radians_give_the_same_pose():
    rad = _with("poses.rotation_unit", "rad")
    rad["poses"]["initial"] = [0.0, 0.0, 1.0, 0.0, 0.0, np.pi / 2]
    np.testing.assert_allclose(load_scenario(rad).initial.homogeneous, load_scenario(MINIMAL).initial.homogeneous, atol=1e-12)


def test_twist_secondary_task_converts_deg_per_second():
    data = _with("secondary", {"kind": "twist", "g": [0.1, 0, 0, 0, 0, 90], "angular_unit": "deg"})
    np.testing.assert_allclose(load_scenario(data).secondary.g, [0.1, 0, 0, 0, 0, np.pi / 2])


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        ("control.dt", None, r"key 'control\.dt': expected a number > 0\.0 and <= 10; found 'nothing \(missing key\)'"),
        ("control.dt", "fast", r"key 'control\.dt': expected a number > 0\.0 and <= 10; found 'fast'"),
        ("control.dt", -0.1, r"key 'control\.dt': expected a number > 0\.0 and <= 10; found -0\.1"),
        ("control.iterations", 2.5, r"key 'control\.iterations': expected an integer >= 1; found 2\.5"),
        ("control.interaction", "exact", r"key 'control\.interaction': expected one of \['current', 'desired', 'mean'\]"),
        ("control.gain", 1.0, r"key 'control\.gain': expected one of the keys"),
        ("poses.rotation_unit", "grad", r"key 'poses\.rotation_unit': expected one of \['deg', 'rad'\]; found 'grad'"),
        ("poses.initial", [0, 0, 1], r"key 'poses\.initial': expected a list of 6 numbers; found \[0, 0, 1\]"),
        ("target.points", [[0, 0]], r"key 'target\.points': expected a list of \[X, Y, Z\] points"),
        ("robot.kind", "drone", r"key 'robot\.kind': expected one of \['free_camera', 'arm6', 'arm7', 'urdf', 'model'\]; found 'drone'"),
        ("camera.px", True, r"key 'camera\.px': expected a number; found True"),
        ("camera.buffer_px", 400.0, r"table 'camera': buffer_px must be at most half the image size"),
        ("runs.0.law", "pid", r"key 'runs\[0\]\.law': expected one of \[.*'continuous'.*\]; found 'pid'"),
        ("runs.0.params", {"gain": -1.0}, r"key 'runs\[0\]\.params': expected parameters of law 'continuous' \(gain must be > 0"),
        ("runs.0.params", {"eta": 1.0}, r"law 'continuous' has no parameter 'eta'"),
        ("runs.0.backend", "osqp", r"key 'runs\[0\]\.backend': expected no backend with formulation 'closed_form'"),
        ("runs", [], r"key 'runs': expected a non-empty array of \[\[runs\]\] tables; found \[\]"),
        ("secondary", {"kind": "posture"}, r"key 'secondary\.kind': expected 'twist' on a free camera; found 'posture'"),
        ("secondary", {"kind": "twist", "g": [1, 2]}, r"key 'secondary\.g': expected a list of 6 numbers; found \[1, 2\]"),
        ("robot", {"kind": "urdf"}, r"key 'robot\.urdf': expected a URDF path"),
        ("secondary", {"kind": "twist", "g": [0] * 6, "angular_unit": "deg", "gain": 1.0}, r"key 'secondary\.gain': expected one of the keys"),
    ],
)
def test_invalid_values_name_the_key_the_type_and_the_value(path, value, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_with(path, value))


def test_duplicate_labels_are_refused():
    data = _with("runs", [{"law": "continuous"}, {"law": "continuous"}])
    with pytest.raises(ScenarioError, match=r"key 'runs\[1\]\.label': expected a label unique in the scenario; found 'continuous'"):
        load_scenario(data)


def test_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("control = [")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load_scenario(bad)
    loop = tmp_path / "loop.toml"
    loop.write_text('extends = "loop.toml"\n')
    with pytest.raises(ScenarioError, match="key 'extends': expected no cycle"):
        load_scenario(loop)
    with pytest.raises(UnknownNameError, match="no scenario file 'nope'; bundled scenarios: .*seed003_case1"):
        find_scenario("nope")


def test_extends_overrides_table_by_table(tmp_path):
    child = tmp_path / "child.toml"
    child.write_text(f'extends = "{find_scenario("seed003_case1")}"\n[control]\ndt = 0.01\n')
    parent, sc = load_scenario("seed003_case1"), load_scenario(child)
    assert sc.name == "child" and sc.dt == 0.01 and sc.iterations == parent.iterations
    np.testing.assert_array_equal(sc.points, parent.points)


@pytest.mark.parametrize(("name", "description"), bundled_scenarios())
def test_bundled_scenarios_load_and_describe_themselves(name, description):
    sc = load_scenario(name)
    assert description and sc.description.startswith(description)
    assert len({run.label for run in sc.runs}) == len(sc.runs)
    features = sc.features()
    robot = sc.build_robot()
    np.testing.assert_allclose(robot.cMo.homogeneous, sc.initial.homogeneous, atol=1e-12)
    assert features.h.size == 2 * len(sc.points)


def test_the_documented_example_loads(tmp_path):
    doc = (Path(__file__).resolve().parent.parent / "docs" / "scenarios.md").read_text()
    example = tmp_path / "example.toml"
    example.write_text(doc.split("```toml\n", 1)[1].split("```", 1)[0])
    sc = load_scenario(example)
    assert [r.label for r in sc.runs] == ["dls_eta1e-3", "continuous"] and sc.camera.buffer_px == 60.0


def test_urdf_robot_path_is_relative_to_the_scenario_file(tmp_path):
    from test_robots import URDF

    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "pan_tilt.urdf").write_text(URDF)
    scenario = tmp_path / "pan_tilt.toml"
    scenario.write_text(
        'extends = "{}"\n[robot]\nkind = "urdf"\nurdf = "robots/pan_tilt.urdf"\ncamera_frame = "tool"\n'
        "q0 = [0.1, 0.2]\ncamera_placement = [0.0, 0.0, 0.05, 0.0, 0.0, 0.0]\n".format(find_scenario("seed003_case1"))
    )
    sc = load_scenario(scenario)
    robot = sc.build_robot()
    assert sc.robot.urdf == tmp_path / "robots" / "pan_tilt.urdf" and robot.dof == 2
    np.testing.assert_allclose(robot.cMo.homogeneous, sc.initial.homogeneous, atol=1e-12)


ARM6 = {"kind": "arm6"}


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        ("robot", {"kind": "arm6", "q0": [0.0, 0.1]}, r"key 'robot\.q0': q0 must have length 6; got length 2"),
        ("robot", {"kind": "arm7", "q0": [9.0] * 7}, r"key 'robot\.q0': q0\[0\] must lie in \[-2\.9, 2\.9\]; got 9\.0"),
        ("poses.desired", [0.0, 0.0, -1.0, 0.0, 0.0, 0.0],
         r"key 'poses\.desired': every target point must be in front of the camera at the desired pose"),
        ("robot", {"kind": "urdf", "urdf": "no/such/robot.urdf"},
         r"key 'robot\.urdf': expected an existing URDF file; found 'no/such/robot\.urdf'"),
        ("robot", {"kind": "arm6", "camera_frame": "tool"},
         r"key 'robot\.camera_frame': expected only keys that apply to robot\.kind = 'arm6', \['kind', 'q0'\]; "
         r"found \['camera_frame'\]"),
        ("robot", {"kind": "arm7", "urdf": "a.urdf", "camera_placement": [0.0] * 6},
         r"key 'robot\.camera_placement': expected only keys that apply to robot\.kind = 'arm7', .*"
         r"found \['camera_placement', 'urdf'\]"),
        ("robot", {"kind": "free_camera", "q0": [0.0] * 6},
         r"key 'robot\.q0': expected only keys that apply to robot\.kind = 'free_camera', \['kind'\]"),
    ],
)
def test_values_valid_alone_but_not_together_fail_at_load_time(path, value, match):
    with pytest.raises(ScenarioError, match=r"^<dict>: " + match):
        load_scenario(_with(path, value))


@pytest.mark.parametrize(
    ("secondary", "match"),
    [
        ({"kind": "joint", "g": [0.1]}, r"<dict>: key 'secondary\.g': expected 6 joint velocities; found \(0\.1,\)"),
        ({"kind": "posture", "q_ref": [0.1]}, r"<dict>: key 'secondary\.q_ref': expected 6 joint positions"),
    ],
)
def test_a_secondary_motion_of_the_wrong_size_fails_at_load_time(secondary, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_with("robot", ARM6) | {"secondary": secondary})


def test_urdf_errors_name_the_file_and_the_key(tmp_path):
    from test_robots import URDF

    (tmp_path / "bad.urdf").write_text("not xml")
    (tmp_path / "pan_tilt.urdf").write_text(URDF)
    scenario = tmp_path / "urdf.toml"
    base = f'extends = "{find_scenario("seed003_case1")}"\n[robot]\nkind = "urdf"\n'
    scenario.write_text(base + 'urdf = "bad.urdf"\n')
    with pytest.raises(ScenarioError, match=r"^urdf\.toml: key 'robot\.urdf': urdf '.*bad\.urdf': not a valid URDF file "
                       r"\(urdfdom: Error=XML_ERROR_PARSING_TEXT"):
        load_scenario(scenario)
    scenario.write_text(base + 'urdf = "pan_tilt.urdf"\ncamera_frame = "lens"\n')
    with pytest.raises(ScenarioError, match=r"^urdf\.toml: key 'robot\.camera_frame': camera_frame 'lens' is not a frame"):
        load_scenario(scenario)
    scenario.write_text(base + 'urdf = "pan_tilt.urdf"\ncamera_frame = "tool"\nq0 = [0.0, 0.0, 0.0]\n')
    with pytest.raises(ScenarioError, match=r"^urdf\.toml: key 'robot\.q0': q0 must have length 2; got length 3"):
        load_scenario(scenario)


def test_posture_on_a_continuous_joint_takes_the_angle_difference(tmp_path):
    """A continuous joint has nq = 2 (cos, sin) for nv = 1: q - q_ref is pinocchio.difference
    (an angle), and q_ref has no default (such a joint has no middle)."""
    from test_robots import URDF

    pan = '<joint name="pan" type="continuous">'
    urdf = URDF.replace('<joint name="pan" type="revolute">', pan).replace('lower="-3" upper="3" ', "")
    (tmp_path / "pan_tilt.urdf").write_text(urdf)
    scenario = tmp_path / "pan_tilt.toml"
    base = (f'extends = "{find_scenario("seed003_case1")}"\n[robot]\nkind = "urdf"\nurdf = "pan_tilt.urdf"\n'
            'camera_frame = "tool"\nq0 = [0.0, 1.0, 0.2]\n[secondary]\nkind = "posture"\ngain = 2.0\n')
    scenario.write_text(base)
    with pytest.raises(ScenarioError, match=r"key 'secondary\.q_ref': expected 3 joint positions .*; found None"):
        load_scenario(scenario)
    a = 0.3  # q_ref: pan at angle a, tilt at 0.5; q0: pan at pi/2, tilt at 0.2
    scenario.write_text(base + f"q_ref = [{np.cos(a)}, {np.sin(a)}, 0.5]\n")
    sc = load_scenario(scenario)
    g = sc.secondary_motion(sc.build_robot())()
    np.testing.assert_allclose(g, -2.0 * np.array([np.pi / 2 - a, 0.2 - 0.5]), atol=1e-12)


def test_extending_with_another_robot_kind_replaces_the_robot_table(tmp_path):
    arm = tmp_path / "arm.toml"
    arm.write_text(f'extends = "{find_scenario("seed003_case1")}"\n[robot]\nkind = "arm6"\n'
                   "q0 = [0.0, -0.5, 1.0, 0.0, 0.6, 0.0]\n")
    free = tmp_path / "free.toml"
    free.write_text('extends = "arm.toml"\n[robot]\nkind = "free_camera"\n')
    assert load_scenario(free).robot.kind == "free_camera" and load_scenario(free).robot.q0 is None
    same = tmp_path / "same.toml"
    same.write_text('extends = "arm.toml"\n[robot]\nkind = "arm6"\n')  # same kind: merged
    assert load_scenario(same).robot.q0 == (0.0, -0.5, 1.0, 0.0, 0.6, 0.0)


@pytest.mark.parametrize("label", ["/abs/x", "../x", "a/b", "a\0b", "..", ".hidden", "", "x" * 101, 3, None])
def test_a_label_is_a_safe_file_name_checked_at_load_time(label):
    """Issue 9: a label is the trajectory's file name; "/abs/x" or "../x" wrote outside --out."""
    data = _with("runs", [{"law": "continuous", "label": label}])
    with pytest.raises(ScenarioError, match=r"^<dict>: key 'runs\[0\]\.label': expected a run label of 1 to 100 "
                                            r"characters among letters, digits and _ \. \+ = - .*; found "):
        load_scenario(data)


def test_a_run_spec_refuses_a_label_that_is_not_a_file_name():
    from qpvfs.errors import DomainError
    from qpvfs.scenario import RunSpec

    with pytest.raises(DomainError, match=r"^label must be a run label .*; got '\.\./x'$"):
        RunSpec(label="../x", law="continuous", params={})


def test_extends_to_a_missing_file_a_folder_or_a_non_string_names_the_key(tmp_path):
    scenario = tmp_path / "s.toml"
    (tmp_path / "folder.toml").mkdir()
    for base in ('"missing.toml"', '"folder.toml"', "3", '"bad\\u0000name"'):
        scenario.write_text(f"extends = {base}\n")
        with pytest.raises(ScenarioError, match=r"^s\.toml: key 'extends': expected the path of a scenario file "
                                                r"\(relative to .*\); found "):
            load_scenario(scenario)


def test_unreadable_scenario_files_and_sources_are_named_errors(tmp_path):
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes('description = "caméra"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"^latin1\.toml: not a UTF-8 text file \(byte 18: invalid continuation byte\)$"):
        load_scenario(latin1)
    base = tmp_path / "base.toml"
    base.write_bytes(b"\xff\xfe")
    (tmp_path / "child.toml").write_text('extends = "base.toml"\n')
    with pytest.raises(ScenarioError, match=r"^base\.toml: not a UTF-8 text file"):
        load_scenario(tmp_path / "child.toml")
    for source in (123, None, 1.5, ["seed003_case1"]):
        with pytest.raises(ScenarioError, match=r"^scenario must be a bundled name, a \.toml path or a dict; got "):
            load_scenario(source)
    for name in ("a\0b", "x" * 5000, str(tmp_path)):  # a NUL byte, a name too long, a folder
        with pytest.raises(UnknownNameError, match=r"^no scenario file .*; bundled scenarios: seed000_exp1"):
            load_scenario(name)


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        ("poses.initial", [0.0, 0.0, 1.0, 1e160, 0.0, 0.0],
         r"key 'poses\.initial': expected numbers of magnitude at most 1e\+50 \(MAX_MAGNITUDE\)"),
        ("poses.initial", [0.0, 0.0, 1.0, 1e4, 0.0, 0.0],
         r"key 'poses\.initial': expected a pose in range \(pose rotation theta-u must have norm <= 2 pi rad"),
        ("poses.initial", [0.0, 0.0, 1.0, 0.0, 0.0, 361.0], r"key 'poses\.initial': expected a pose in range"),
        ("poses.desired", [0.0, 0.0, 1001.0, 0.0, 0.0, 0.0],
         r"key 'poses\.desired': expected a pose in range \(pose translation must have norm <= 1000 m; got 1001\)"),
        ("robot", {"kind": "urdf", "urdf": "x.urdf", "camera_placement": [0, 0, 0, 7.0, 0, 0]},
         r"key 'robot\.camera_placement': expected a pose in range \(pose rotation"),
    ],
)
def test_poses_out_of_range_fail_at_load_time(path, value, match):
    """Issue 9: [0, 0, 1, 1e160, 0, 0] loaded as a NaN rotation and the run diverged."""
    with pytest.raises(ScenarioError, match=r"^<dict>: " + match):
        load_scenario(_with(path, value))


def test_a_pose_at_the_range_limits_loads():
    sc = load_scenario(_with("poses.initial", [0.0, 0.0, 1.0, 0.0, 0.0, 360.0]))
    np.testing.assert_allclose(sc.initial.rotation, np.eye(3), atol=1e-12)


def test_a_garbage_urdf_says_nothing_on_the_terminal(tmp_path, capfd):
    (tmp_path / "bad.urdf").write_text("<robot")
    scenario = tmp_path / "urdf.toml"
    scenario.write_text(f'extends = "{find_scenario("seed003_case1")}"\n[robot]\nkind = "urdf"\nurdf = "bad.urdf"\n')
    with pytest.raises(ScenarioError, match=r"key 'robot\.urdf': .* \(urdfdom: Error=XML_ERROR"):
        load_scenario(scenario)
    assert capfd.readouterr() == ("", "")


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        ("control.dt", 10**400, r"key 'control\.dt': expected a number > 0\.0 and <= 10; found 1000000"),
        ("control.dt", 10.5, r"key 'control\.dt': expected a number > 0\.0 and <= 10; found 10\.5$"),
        ("camera.px", -(10**400), r"key 'camera\.px': expected a number; found -1000000"),
        ("target.points", [[1e300, 0.0, 0.0]],
         r"key 'target\.points': expected a list of \[X, Y, Z\] points \(m\), each within 1000 m of the origin"),
        ("target.points", [[0.0, 0.0, 2**70]], r"key 'target\.points': expected a list of \[X, Y, Z\] points"),
    ],
)
def test_huge_numbers_are_refused_at_load_time_naming_the_key(path, value, match):
    """An int beyond a float's range raised TypeError from np.isfinite; dt = 1e300 and target
    points at 1e300 m loaded, then produced NaN."""
    with pytest.raises(ScenarioError, match=r"^<dict>: " + match):
        load_scenario(_with(path, value))


def test_bundled_folders_hold_comparisons_on_top_and_scenarios_below():
    """Issue 10: comparison files in comparisons/, scenario files in comparisons/scenarios/;
    both are still found by their bundled names."""
    from qpvfs.comparison import bundled_comparisons, find_comparison
    from qpvfs.scenario import COMPARISONS_DIR, SCENARIOS_DIR

    assert SCENARIOS_DIR == COMPARISONS_DIR / "scenarios"
    assert [name for name, _ in bundled_scenarios()] == sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml"))
    assert [name for name, _ in bundled_comparisons()] == sorted(p.stem for p in COMPARISONS_DIR.glob("*.toml"))
    assert find_scenario("seed000_exp1") == SCENARIOS_DIR / "seed000_exp1.toml"
    assert find_comparison("seed000_exp1") == COMPARISONS_DIR / "seed000_exp1.toml"


VISIBILITY = {"kind": "visibility", "bounds": [-0.4, 0.4, -0.3, 0.3], "dt_s": 0.04}


def test_run_constraints_are_parsed_and_passed_to_get_law(monkeypatch):
    """Issue 10: ``constraints = [{ kind = ..., ... }]`` of a run reaches get_law as
    ``constraints=``; a run without constraints calls get_law as before (no keyword)."""
    import qpvfs.scenario.specs as specs

    calls, real = [], specs.get_law

    def recording(name, formulation="closed_form", backend=None, **kwargs):
        calls.append(kwargs.pop("constraints", None))
        return real(name, formulation, backend, **kwargs)

    monkeypatch.setattr(specs, "get_law", recording)
    joint = {"kind": "error_decrease"}
    runs = [{"label": "c", "law": "classical", "formulation": "hqp", "constraints": [VISIBILITY, joint]},
            {"label": "d", "law": "classical", "formulation": "wls", "constraints": [{"kind": "error_decrease"}]},
            {"label": "plain", "law": "classical", "formulation": "hqp"}]
    scenario = load_scenario(_with("runs", runs))
    assert [r.constraints for r in scenario.runs] == [(VISIBILITY, joint), ({"kind": "error_decrease"},), ()]
    assert calls == [(VISIBILITY, joint), ({"kind": "error_decrease"},), None]
    calls.clear()
    scenario.run("c").build_law()
    assert calls == [(VISIBILITY, joint)]


@pytest.mark.parametrize("base, constraint, match", [
    ("seed003_case1", {"kind": "joint_limits", "q_min": [-1.0] * 6, "q_max": [1.0] * 6, "qdot_max": [2.0] * 6},
     r"constraint 'joint_limits' needs context\.q"),  # a free camera has no joints
    ("seed003_case1_arm7", {"kind": "joint_limits", "q_min": [-1.0] * 6, "q_max": [1.0] * 6, "qdot_max": [2.0] * 6},
     r"joint limits have 6 joints; J has n=7"),
])
def test_constraints_that_do_not_fit_the_robot_fail_at_load_time(base, constraint, match):
    """They loaded, then every run diverged at iteration 0 (issue 23): each run's constraint
    rows are read once at load time, on the robot's dof and the camera task's rows."""
    data = read_extended(find_scenario(base))
    data["runs"] = [{"label": "c", "law": "classical", "formulation": "hqp", "constraints": [constraint]}]
    with pytest.raises(ScenarioError, match=r"^<dict>: key 'runs\[0\]\.constraints': expected constraints valid on "
                                            r"this robot \(" + match):
        load_scenario(data)


@pytest.mark.parametrize("path, value", [
    ("levels[1].gain", 1e300), ("levels[1].centre", [1e300, 0.0]), ("secondary.gain", 1e60),
    ("secondary.g", [1e300] * 7), ("control.tolerance", 1e51),
])
def test_numbers_beyond_max_magnitude_fail_at_load_time(path, value):
    """A level's gain or centre of 1e300 loaded, then every run diverged at iteration 0
    (issue 23): every number of a scenario file is within MAX_MAGNITUDE, named by its key."""
    data = read_extended(find_scenario("stack_centering_arm7"))
    data["secondary"] = {"kind": "joint", "g": [0.0] * 7} if path == "secondary.g" else (
        {"kind": "posture", "gain": 1.0})
    table, key = path.rsplit(".", 1)
    where = data["levels"][1] if table == "levels[1]" else data[table]
    where[key] = value
    with pytest.raises(ScenarioError, match=rf"^<dict>: key '{re.escape(path)}': expected (a number|numbers) of "
                                            r"magnitude at most 1e\+50 \(MAX_MAGNITUDE\); found"):
        load_scenario(data)


@pytest.mark.parametrize(
    ("constraints", "formulation", "match"),
    [
        ({"kind": "visibility"}, "hqp", r"key 'runs\[0\]\.constraints': expected an array of inline tables"),
        ([{"kind": "distance"}], "hqp", r"key 'runs\[0\]\.constraints\[0\]\.kind': expected one of "
                                        r"\['error_decrease', 'visibility', 'joint_limits'\]; found 'distance'"),
        ([VISIBILITY, {"bounds": [0, 1]}], "wls", r"key 'runs\[0\]\.constraints\[1\]\.kind': expected one of .*; "
                                                  r"found 'nothing \(missing key\)'"),
        ([VISIBILITY], "closed_form", r"key 'runs\[0\]\.constraints': expected no constraints with formulation "
                                      r"'closed_form' \(a QP formulation takes them\); found \[\{'kind': 'visibility'"),
    ],
)
def test_bad_run_constraints_name_the_key(constraints, formulation, match):
    runs = [{"label": "c", "law": "classical", "formulation": formulation, "constraints": constraints}]
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_with("runs", runs))


def test_a_law_that_builds_only_without_its_constraints_blames_them(monkeypatch):
    """The key named is ``constraints`` when the law builds without them, else ``params``."""
    import qpvfs.scenario.specs as specs
    from qpvfs.errors import DomainError

    real = specs.get_law

    def refusing(name, formulation="closed_form", backend=None, constraints=(), **params):
        if constraints:
            raise DomainError("visibility bounds must be (x_min, x_max, y_min, y_max) with min < max")
        return real(name, formulation, backend, **params)

    monkeypatch.setattr(specs, "get_law", refusing)
    run = {"label": "c", "law": "classical", "formulation": "hqp", "constraints": [VISIBILITY]}
    with pytest.raises(ScenarioError, match=r"key 'runs\[0\]\.constraints': expected constraints valid for law "
                                            r"'classical' \(visibility bounds must be"):
        load_scenario(_with("runs", [run]))
    with pytest.raises(ScenarioError, match=r"key 'runs\[0\]\.params': expected parameters of law 'classical' "
                                            r"\(gain must be > 0"):
        load_scenario(_with("runs", [{**run, "params": {"gain": -1.0}}]))
