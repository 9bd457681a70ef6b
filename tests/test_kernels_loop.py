"""The closed loop's numba kernels (qpvfs.kernels.loop) against the numpy reference they replace.

Stage by stage on seeded random inputs (projection, activation (48), L of every interaction
mode, J = L cJc, the SE(3) exponential against pinocchio.exp6, the arm's limited
integration), then iteration by iteration on every run of every bundled scenario: from the
same state, both paths log the same row to 1e-12 or, where the one-step map is
ill-conditioned, no farther than the reference moves at that state when only its rounding
changes; and the free-running trajectories agree to 1e-12 or, where the servo itself
amplifies rounding (the norm laws near convergence, (19) at eta = 1e-9), no worse than the
reference does from a start moved by one ulp. Every OpenBLAS kernel (OPENBLAS_CORETYPE)
rounds differently: the bounds are the reference's own sensitivity, not a tolerance.
"""

import dataclasses
import itertools

import numpy as np
import pinocchio as pin
import pytest

from qpvfs.camera import Camera, PointFeatures
from qpvfs.compiled import compiled, numpy_reference
from qpvfs.kernels import loop as kernels
from qpvfs.robots import ARMS, Arm, FreeCamera, pose_to_se3
from qpvfs.scenario import bundled_scenarios, load_scenario
from qpvfs.simulate import ClosedLoop, log_columns, simulate

pytestmark = pytest.mark.skipif(not compiled(), reason="QPVFS_KERNELS=numpy")

RTOL = 1e-12
ITERATIONS = 300
CAMERA = Camera(px=800.0, py=780.0, u0=330.0, v0=235.0, width=640.0, height=480.0, buffer_px=40.0)
DESIRED = pose_to_se3([0.0, 0.0, 0.6, 0.0, 0.0, 0.0])


def _close(actual, expected, rtol=RTOL, err_msg=""):
    """|actual - expected| <= rtol max(1, |expected|_inf), entrywise."""
    expected = np.asarray(expected, dtype=float)
    scale = max(1.0, float(np.abs(expected).max(initial=0.0)))
    np.testing.assert_allclose(np.asarray(actual, dtype=float), expected, rtol=0.0, atol=rtol * scale, err_msg=err_msg)


def _buffers(p, n, nq, iterations=1):
    columns = log_columns(n, 2 * p, nq)
    rows = np.zeros((iterations, columns.pop("width").stop))
    return columns, rows, np.zeros((iterations, p), dtype=bool), np.zeros((iterations, n * n + 16))


@pytest.mark.parametrize("n", [6, 7])
def test_the_kernels_log_at_the_columns_of_log_columns(n):
    columns = log_columns(n, 10, 0 if n == 6 else n)
    starts = kernels._columns(n, 10)
    names = ["qdot", "secondary", "g", "qdot_applied", "e", "s", "h", "error_norm", "law_us", "v", "q"]
    assert [columns[name].start for name in names if name in columns] == list(starts[:len(columns) - 1])


def test_exp6_is_pinocchios_on_both_sides_of_its_taylor_threshold(rng):
    threshold = np.finfo(float).eps ** 0.25
    for scale in (3.0, 0.5, 1e-2, 2 * threshold, 0.5 * threshold, 1e-9, 0.0):
        for _ in range(50):
            nu = rng.normal(size=6)
            nu[3:] *= scale / max(np.linalg.norm(nu[3:]), 1e-300)
            _close(kernels.exp6(nu), pin.exp6(nu).homogeneous, 1e-15, err_msg=f"|omega| = {scale}")


def _random_targets(rng, count):
    """Poses and points putting some points in the buffer, some out of view, some behind."""
    for _ in range(count):
        p = int(rng.integers(1, 9))
        points = rng.uniform(-0.35, 0.35, size=(p, 3)) * [1.0, 1.0, 0.3]
        pose = pose_to_se3([*rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.1, 0.9), *rng.uniform(-0.6, 0.6, 3)])
        yield points, pose


@pytest.mark.parametrize("mode", ["current", "desired", "mean"])
def test_observe_is_the_reference_projection_activation_and_interaction_matrix(rng, mode):
    seen = {"behind": 0, "buffer": 0, "outside": 0}
    for points, cMo in _random_targets(rng, 300):
        features = PointFeatures(CAMERA, points, DESIRED, mode)
        p = points.shape[0]
        with numpy_reference():
            features.observe(cMo)
        expected = {"s": features.s.copy(), "h": features.h.copy(), "L": features.interaction().copy()}
        columns, rows, behind, derived = _buffers(p, 6, 0)
        buffers = kernels.buffers(features, 6)
        s, h, e, J = kernels.work_views(buffers, p, 6, False)
        norm = kernels.observe(0, rows, behind, derived, buffers, cMo.homogeneous.copy())
        _close(s, expected["s"])
        _close(h, expected["h"])
        _close(J, expected["L"])
        _close(e, expected["s"] - features.s_star)
        np.testing.assert_array_equal(behind[0], features.behind)
        for name, value in (("s", s), ("h", h), ("e", e), ("error_norm", [np.linalg.norm(e)])):
            _close(rows[0, columns[name]], value, err_msg=name)
        assert norm == rows[0, columns["error_norm"]][0]
        _close(derived[0, 36:].reshape(4, 4), cMo.homogeneous)
        seen["behind"] += features.behind.any()
        seen["buffer"] += ((features.h > 0) & (features.h < 1)).any()
        seen["outside"] += ((features.h == 0) & ~np.repeat(features.behind, 2)).any()
    assert min(seen.values()) >= 10, seen  # every branch of (48) was exercised


def _arm(rng, kind="arm7"):
    model, home = ARMS[kind]()
    q0 = np.clip(home + rng.uniform(-0.3, 0.3, model.nq), model.lowerPositionLimit, model.upperPositionLimit)
    return Arm(model, "camera", q0, pose_to_se3([0.02, -0.03, 0.6, 0.1, 0.05, -0.2]))


@pytest.mark.parametrize("kind", ["arm6", "arm7"])
def test_observe_arm_is_the_reference_object_pose_and_task_jacobian(rng, kind):
    for _ in range(50):
        arm = _arm(rng, kind)
        p, n = 4, arm.dof
        features = PointFeatures(CAMERA, rng.uniform(-0.15, 0.15, size=(p, 3)) * [1, 1, 0], DESIRED, "mean")
        with numpy_reference():
            cMo = arm.cMo
            features.observe(cMo)
            J_ref = arm.task_jacobian(features.interaction())
        _, rows, behind, derived = _buffers(p, n, n)
        buffers = kernels.buffers(features, n, arm.wMo.homogeneous)
        s, h, e, J = kernels.work_views(buffers, p, n, True)
        placement = arm.data.oMf[arm.frame]
        kernels.observe_arm(0, rows, behind, derived, buffers, placement.rotation, placement.translation, arm.cJc)
        _close(derived[0, n * n:].reshape(4, 4), cMo.homogeneous)
        _close(s, features.s)
        _close(J, J_ref)


def test_advance_moves_the_free_camera_as_its_reference_step(rng):
    camera, copy = FreeCamera(DESIRED), FreeCamera(DESIRED)
    columns, rows, _, derived = _buffers(4, 6, 0, 40)
    for i in range(40):
        qdot, g = rng.normal(size=6) * rng.choice([1e-7, 0.1, 2.0]), rng.normal(size=6)
        P, secondary = rng.normal(size=(6, 6)), rng.normal(size=6)
        applied = camera.step(qdot, 0.04)
        kernels.advance(i, rows, derived, qdot, P, g if i % 2 else None, secondary if i % 2 else None, 12.5, 0.04,
                        copy.pose)
        _close(copy.pose, camera.cMo.homogeneous)
        _close(rows[i, columns["qdot_applied"]], applied)
        _close(derived[i, :36], P.ravel())
        _close(rows[i, columns["g"]], g if i % 2 else 0.0)
        _close(rows[i, columns["secondary"]], secondary if i % 2 else 0.0)
        assert rows[i, columns["law_us"]][0] == 12.5


def test_advance_arm_scales_and_clamps_as_the_reference_step(rng):
    arm = _arm(rng)
    copy = _arm(np.random.default_rng(0))
    n = arm.dof
    columns, rows, _, derived = _buffers(4, n, n, 60)
    limits = arm.limits
    scaled = clamped = 0
    for i in range(60):
        copy.set_configuration(arm.q)
        qdot = (rng.normal(size=n) + 1.0) * rng.choice([0.1, 1.0, 40.0])  # beyond vmax at times, drifting to limits
        v = arm.camera_twist(qdot)
        q_before = arm.q.copy()
        applied = arm.step(qdot, 0.25)
        cJc, q = copy.cJc, copy.q
        kernels.advance_arm(i, rows, derived, qdot, np.eye(n), None, None, 1.0, 0.25, cJc, q, limits)
        copy.update_kinematics()
        _close(copy.q, arm.q)
        _close(rows[i, columns["qdot_applied"]], applied)
        _close(rows[i, columns["v"]], v)
        _close(rows[i, columns["q"]], q_before)
        _close(copy.cJc, arm.cJc)
        scaled += np.abs(qdot * arm._inv_vmax).max() > 1
        clamped += np.any((arm.q == arm._lower) | (arm.q == arm._upper))
    assert scaled and clamped


def test_the_arm_fast_path_is_refused_for_joints_that_do_not_integrate_as_q_plus_dq():
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "wheel")  # nq = 2, nv = 1
    joint = model.addJoint(joint, pin.JointModelRX(), pin.SE3(np.eye(3), np.array([0, 0, 0.3])), "j2")
    model.addFrame(pin.Frame("camera", joint, pin.SE3(np.eye(3), np.array([0, 0, 0.1])), pin.FrameType.OP_FRAME))
    arm = Arm(model, "camera", None, DESIRED)
    assert not arm.euclidean_joints
    assert _arm(np.random.default_rng(1)).euclidean_joints


RUNS = [(name, run.label) for name, _ in bundled_scenarios() for run in load_scenario(name).runs
        if not load_scenario(name).levels]  # a stack has no compiled iteration


def _loops(name, label):
    scenario = dataclasses.replace(load_scenario(name), stop_at_tolerance=False)
    fast = ClosedLoop(scenario, scenario.run(label), ITERATIONS)
    with numpy_reference():
        reference = ClosedLoop(scenario, scenario.run(label), ITERATIONS)
    assert fast._fast is not None and reference._fast is None
    return scenario, fast, reference


def _state(loop):
    return loop.robot.q.copy() if loop.robot.joint_space else loop.robot.cMo


def _set_state(loop, state):
    if loop.robot.joint_space:
        loop.robot.set_configuration(state)
    else:
        loop.robot.cMo = state


def _stepped(loop, states=None):
    """``loop`` stepped ITERATIONS times, iteration i from ``states[i]`` (None: from where the
    previous one left it): its log, one row per iteration (the row's quantities, ||e||, the
    projector and cMo, the behind flags, the state after the step), and the states it
    stepped from."""
    homogeneous = (lambda x: x) if loop.robot.joint_space else (lambda M: M.homogeneous)
    before, norms, after = [], [], []
    for i in range(ITERATIONS):
        if states is not None:
            _set_state(loop, states[i])
        before.append(_state(loop))
        norms.append([loop.step(i)])
        after.append(homogeneous(_state(loop)).ravel())
    log = {key: loop._rows[:, cols] for key, cols in loop._columns.items() if key != "law_us"}
    log.update({"||e||": np.array(norms), "projector and cMo": loop._derived, "behind": loop._behind.astype(float),
                "state after": np.array(after)})
    return log, before


def _reversed_points(scenario):
    """The same servo with the target points in reverse order: other sums, a pure rounding change."""
    return dataclasses.replace(scenario, points=scenario.points[::-1].copy())


def _points_in_order(log, p):
    """A log of :func:`_reversed_points` with its feature columns put back in order (in place)."""
    for key in ("e", "s", "h", "behind"):
        a = log[key]
        log[key] = a.reshape(len(a), p, -1)[:, ::-1].reshape(a.shape)


def _one_step_spread(scenario, label, states, reference):
    """How far the reference's log of iteration i moves, the largest |difference| over each
    row of each key, when it is stepped from the same ``states`` with only its rounding
    changed: the target points reversed, and the state moved by one ulp toward +inf and toward
    -inf (every joint of q, or every coordinate of cMo's translation)."""
    def ulp(state, toward):
        if isinstance(state, np.ndarray):
            return np.nextafter(state, toward)
        return pin.SE3(state.rotation, np.nextafter(state.translation, toward))

    flipped = _reversed_points(scenario)
    with numpy_reference():
        others = [_stepped(ClosedLoop(flipped, flipped.run(label), ITERATIONS), states)[0]]
        others += [_stepped(ClosedLoop(scenario, scenario.run(label), ITERATIONS), [ulp(s, toward) for s in states])[0]
                   for toward in (np.inf, -np.inf)]
    _points_in_order(others[0], scenario.points.shape[0])
    return {key: np.max([np.abs(o[key] - expected).max(axis=1) for o in others], axis=0)
            for key, expected in reference.items()}


def _beyond_one_step_spread(scenario, label, states, mine, theirs):
    """The keys, iterations and largest error / allowed of ``mine`` (a log stepped from
    ``states``) against ``theirs`` (the reference's, stepped from the same states), row by
    row (iteration) of each key: allowed = RTOL max(1, |theirs[key]|_inf) or, where an ill-
    conditioned one-step map makes a row exceed that, 10x the reference's
    :func:`_one_step_spread` at that row. The extra loops run only when a row exceeds RTOL."""
    spread, beyond = None, {}
    for key, expected in theirs.items():
        error = np.abs(mine[key] - expected).max(axis=1)
        allowed = np.full(len(error), RTOL * max(1.0, np.abs(expected).max(initial=0.0)))
        if (error > allowed).any():
            spread = _one_step_spread(scenario, label, states, theirs) if spread is None else spread
            allowed = np.maximum(allowed, 10 * spread[key])
            if (error > allowed).any():
                beyond[key] = np.flatnonzero(error > allowed).tolist(), float((error / allowed).max())
    return beyond


@pytest.mark.parametrize(("name", "label"), RUNS)
def test_every_bundled_run_logs_the_reference_row_from_the_same_state(name, label):
    """Each iteration from the fast loop's state, both log the same row to RTOL or, at an
    ill-conditioned state (the continuous inverse near a re-entering point, the adaptive
    large projection: 1e-10 under some OpenBLAS kernels), within 10x the reference's own
    one-step spread there."""
    scenario, fast, reference = _loops(name, label)
    mine, states = _stepped(fast)
    assert not _beyond_one_step_spread(scenario, label, states, mine, _stepped(reference, states)[0])


def test_the_one_step_spread_still_catches_a_wrong_kernel():
    """The bound of the test above is not vacuous: on a run where the reference's one-step
    spread of qdot reaches 1e-7 at one iteration (the adaptive large projection; 1e-15 at
    the median one), a command off by 1e-6 relative, or one of its signs flipped, is caught
    at 299 or 300 of the 300 iterations."""
    scenario = dataclasses.replace(load_scenario("seed003_case3_panda"), stop_at_tolerance=False)
    label = "large_projection_adaptive"
    with numpy_reference():
        theirs, states = _stepped(ClosedLoop(scenario, scenario.run(label), ITERATIONS))
    flipped = theirs["qdot"].copy()
    flipped[:, 0] *= -1
    for qdot in (theirs["qdot"] * (1 + 1e-6), flipped):
        beyond = _beyond_one_step_spread(scenario, label, states, dict(theirs, qdot=qdot), theirs)
        assert len(beyond["qdot"][0]) >= 0.9 * ITERATIONS, beyond


def _rounding_spread(scenario, run, reference):
    """How far the reference moves, key by key, when only its rounding changes: from a start
    whose translation is moved by one ulp toward +inf or -inf along each axis, and with the
    target points reversed (the feature columns put back in order)."""
    starts = []
    for axis, toward in itertools.product(range(3), (np.inf, -np.inf)):
        t = scenario.initial.translation.copy()
        t[axis] = np.nextafter(t[axis], toward)
        starts.append(dataclasses.replace(scenario, initial=pin.SE3(scenario.initial.rotation, t)))
    with numpy_reference():
        others = [simulate(start, run, ITERATIONS).trajectory for start in [*starts, _reversed_points(scenario)]]
    _points_in_order(others[-1], scenario.points.shape[0])
    return {key: max(np.abs(o[key].astype(float) - reference[key]).max(initial=0.0) for o in others)
            for key in reference}


@pytest.mark.parametrize(("name", "label"), RUNS)
def test_every_bundled_trajectory_follows_the_reference_within_its_rounding_sensitivity(name, label):
    scenario = dataclasses.replace(load_scenario(name), stop_at_tolerance=False)
    run = scenario.run(label)
    fast = simulate(scenario, run, ITERATIONS).trajectory
    with numpy_reference():
        reference = simulate(scenario, run, ITERATIONS).trajectory
    spread = None
    for key in reference.keys() - {"law_us", "t"}:
        scale = max(1.0, np.abs(reference[key]).max(initial=0.0))
        error = np.abs(fast[key].astype(float) - reference[key]).max(initial=0.0)
        if error > RTOL * scale:  # a servo amplifying rounding: bounded by the reference's own spread
            spread = _rounding_spread(scenario, run, reference) if spread is None else spread
            assert error <= 10 * spread[key], (key, error, spread[key])


def test_the_rounding_spread_sees_a_servo_that_amplifies_rounding():
    """The bound of the test above is not vacuous: the norm law near convergence moves by
    1e-3 when only the rounding changes, the classical law by ~1e-16."""
    for label, low, high in (("norm", 1e-6, 1e-1), ("classical", 0.0, 1e-14)):
        scenario = dataclasses.replace(load_scenario("seed003_case1"), stop_at_tolerance=False)
        with numpy_reference():
            reference = simulate(scenario, scenario.run(label), ITERATIONS).trajectory
        assert low <= _rounding_spread(scenario, scenario.run(label), reference)["e"] <= high


def test_the_kernel_cache_falls_back_to_the_user_cache_when_the_package_is_read_only(tmp_path):
    """A read-only install (no ``__pycache__`` can be made next to the kernels: here a file
    stands in its place, which stops root too) caches in numba's user-wide folder
    ($XDG_CACHE_HOME/numba), and a second process loads the kernel from there. The copy runs
    with ``-S``, so that an editable install's import hook does not shadow it. The first
    process says on stderr that it compiles (:data:`qpvfs.compiled.COMPILING_MESSAGE`)."""
    import os
    import shutil
    import subprocess
    import sys
    import sysconfig
    from pathlib import Path

    import qpvfs
    from qpvfs.compiled import COMPILING_MESSAGE

    site = tmp_path / "site"
    shutil.copytree(Path(qpvfs.__file__).parent, site / "qpvfs", ignore=shutil.ignore_patterns("__pycache__"))
    (site / "qpvfs" / "kernels" / "__pycache__").write_text("")
    for path in site.rglob("*"):
        path.chmod(0o444 if path.is_file() else 0o555)
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=os.pathsep.join([str(site), sysconfig.get_paths()["purelib"]]),
               XDG_CACHE_HOME=str(tmp_path / "cache"))
    code = ("import qpvfs.kernels.loop as k; assert k.__file__.startswith(%r); k._exp6(0.0, 0.0, 0.0, 0.1, 0.0, 0.0); "
            "print(sum(k._exp6.stats.cache_hits.values()), sum(k._exp6.stats.cache_misses.values()))" % str(site))
    runs = [subprocess.run([sys.executable, "-S", "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True)
            for _ in range(2)]
    for path in site.rglob("*"):
        path.chmod(0o755 if path.is_dir() else 0o644)
    assert [run.stdout.split() for run in runs] == [["0", "1"], ["1", "0"]], [run.stderr for run in runs]
    assert list((tmp_path / "cache" / "numba").rglob("loop._exp6-*.nbi"))
    # the compilation says so once on stderr (not a terminal here); the load from the cache does not
    assert [run.stderr for run in runs] == [COMPILING_MESSAGE + "\n", ""]


def test_a_log_that_grows_keeps_the_compiled_iteration_on_the_new_rows(monkeypatch):
    """The compiled iteration binds the log's arrays: when they double, it is made again."""
    from qpvfs import simulate as module

    monkeypatch.setattr(module, "LOG_CHUNK", 16)
    for name in ("seed003_case2", "seed003_case2_arm7_posture"):
        scenario = dataclasses.replace(load_scenario(name), stop_at_tolerance=False)
        run = scenario.run("large_projection")
        fast = simulate(scenario, run, 70).trajectory
        with numpy_reference():
            reference = simulate(scenario, run, 70).trajectory
        assert fast["qdot"].shape[0] == 70 and np.abs(fast["qdot"][-1]).max() > 0
        for key in reference.keys() - {"law_us"}:
            _close(fast[key], reference[key], err_msg=key)
