"""Pinhole projection, interaction matrix and the activation of image points."""

import numpy as np
import pinocchio as pin
import pytest

from qpvfs.activation import border_activation
from qpvfs.camera import (
    Z_MIN,
    Camera,
    PointFeatures,
    interaction_matrix,
    point_interaction_matrix,
    project,
)
from qpvfs.errors import DomainError, ShapeError, UnknownNameError

TOL = {"finite_difference": 1e-6, "exact": 1e-12}
SQUARE = [[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]]


def _features(points):
    s, depth, _ = project(points)
    return s, depth


def test_interaction_matrix_matches_finite_differences_of_the_projection(rng):
    points = rng.uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 2.0], size=(6, 3))
    s, depth = _features(points)
    L = point_interaction_matrix(s, depth)
    step = 1e-6
    for _ in range(5):
        v = rng.normal(size=6)
        moved = [(pin.exp6(-sign * step * v).act(P)) for sign in (1.0, -1.0) for P in points]
        plus, minus = np.reshape(moved, (2, -1, 3))
        derivative = (_features(plus)[0] - _features(minus)[0]) / (2 * step)
        np.testing.assert_allclose(L @ v, derivative, atol=TOL["finite_difference"])


def test_point_behind_the_camera_is_flagged_finite_and_inactive():
    points = np.array([[0.0, 0.0, 1.0], [0.01, 0.0, -1.0], [0.0, 0.0, 0.0]])
    s, depth, behind = project(points)
    assert behind.tolist() == [False, True, True]
    assert np.all(np.isfinite(s)) and np.all(depth >= Z_MIN)
    h = Camera().activation(s, behind)
    assert h.tolist() == [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    assert np.all(np.isfinite(point_interaction_matrix(s, depth)))


def test_camera_bounds_and_buffer_in_normalised_coordinates():
    cam = Camera(px=800, py=600, u0=320, v0=240, width=640, height=480, buffer_px=30)
    np.testing.assert_allclose(cam.bounds, (-0.4, 0.4, -0.4, 0.4))
    np.testing.assert_allclose(cam.eps, (30 / 800, 30 / 600))
    np.testing.assert_allclose(cam.to_pixels([0.4, -0.4]), [640, 0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"px": 0}, "px must be > 0"), ({"buffer_px": 300}, "buffer_px must be at most"), ({"u0": np.nan}, "u0 must be finite")],
)
def test_invalid_camera_is_refused(kwargs, match):
    with pytest.raises(DomainError, match=match):
        Camera(**kwargs)


def test_interaction_modes(rng):
    points = rng.uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.5], size=(4, 3))
    s, depth = _features(points)
    L_star = point_interaction_matrix(*_features(points + [0.0, 0.0, 0.5]))
    L = point_interaction_matrix(s, depth)
    np.testing.assert_array_equal(interaction_matrix(s, depth, "current"), L)
    np.testing.assert_array_equal(interaction_matrix(s, depth, "desired", L_star), L_star)
    np.testing.assert_allclose(interaction_matrix(s, depth, "mean", L_star), (L + L_star) / 2, atol=TOL["exact"])
    with pytest.raises(UnknownNameError, match="interaction mode"):
        interaction_matrix(s, depth, "median", L_star)


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ShapeError, match="points must have shape"):
        project(np.zeros((3, 2)))
    with pytest.raises(DomainError, match=r"every depth must be >= Z_MIN = 0.001 m .*; got 0.0"):
        point_interaction_matrix([0.0, 0.0], [0.0])
    with pytest.raises(ShapeError, match="even length"):
        point_interaction_matrix([0.0, 0.0, 0.0], [1.0])


@pytest.mark.parametrize("mode", ["current", "desired", "mean"])
def test_point_features_match_the_reference_functions(mode, rng):
    cam = Camera(buffer_px=60)
    desired = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.5]))
    features = PointFeatures(cam, SQUARE, desired, mode)
    for _ in range(20):  # poses with points inside, in the buffer, outside and behind
        cMo = pin.SE3(pin.exp3(rng.normal(scale=0.3, size=3)), rng.uniform([-0.3, -0.3, -0.2], [0.3, 0.3, 1.2]))
        features.observe(cMo)
        s, depth, behind = project(np.array(SQUARE) @ cMo.rotation.T + cMo.translation)
        np.testing.assert_allclose(features.s, s, atol=TOL["exact"])
        np.testing.assert_array_equal(features.behind, behind)
        expected_h = border_activation(s, cam.bounds, cam.eps) * np.repeat(~behind, 2)
        np.testing.assert_allclose(features.h, expected_h, atol=TOL["exact"])
        expected_L = interaction_matrix(s, depth, mode, features.L_star)
        np.testing.assert_allclose(features.interaction(), expected_L, atol=TOL["exact"])


def test_s_star_and_l_star_are_those_of_the_desired_pose(rng):
    """s* and L* against the projection at the desired pose and finite differences of it
    (independent of the features' own computation)."""
    desired = pin.SE3(pin.exp3(np.array([0.1, -0.2, 0.3])), np.array([0.05, -0.02, 0.6]))
    features = PointFeatures(Camera(), SQUARE, desired, "desired")
    features.observe(pin.SE3(np.eye(3), np.array([0.1, 0.0, 1.2])))  # elsewhere
    points = np.array([desired.act(P) for P in np.array(SQUARE)])
    np.testing.assert_allclose(features.s_star, _features(points)[0], atol=TOL["exact"])
    step = 1e-6
    for _ in range(3):
        v = rng.normal(size=6)
        plus, minus = ([pin.exp6(-sign * step * v).act(P) for P in points] for sign in (1.0, -1.0))
        derivative = (_features(np.array(plus))[0] - _features(np.array(minus))[0]) / (2 * step)
        np.testing.assert_allclose(features.interaction() @ v, derivative, atol=TOL["finite_difference"])


def test_point_features_refuse_a_target_behind_the_desired_camera():
    with pytest.raises(DomainError, match="in front of the camera at the desired pose"):
        PointFeatures(Camera(), SQUARE, pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.5])))


def test_complex_points_and_features_are_refused_not_truncated():
    with pytest.raises(DomainError, match=r"points must be a real number or an array of real numbers"):
        project(np.array(SQUARE) + 0.5j)
    with pytest.raises(DomainError, match=r"s must be a real number"):
        point_interaction_matrix([0.1 + 1j, 0.0], [1.0])
    with pytest.raises(DomainError, match=r"s must be a real number"):
        Camera().to_pixels([0.1j, 0.0])
    with pytest.raises(DomainError, match=r"points must be a real number"):
        PointFeatures(Camera(), np.array(SQUARE, dtype=complex), pin.SE3(np.eye(3), np.array([0, 0, 0.5])))


def test_projection_stays_finite_over_the_accepted_range():
    # |X| <= MAX_MAGNITUDE at Z = Z_MIN gives |x| = 1e53: finite; 1e308 was inf, now refused.
    s, depth, behind = project([[1e50, -1e50, 0.5], [1e50, 0.0, -1.0]])
    np.testing.assert_array_equal(s, [2e50, -2e50, 1e53, 0.0])
    np.testing.assert_array_equal(behind, [False, True])
    L = point_interaction_matrix([1e50, -1e50], [Z_MIN])  # the largest accepted features
    assert np.isfinite(L).all()
    np.testing.assert_allclose(L[0, 3:], [-1e100, -1e100, -1e50], rtol=1e-15)  # x y, -(1 + x^2), y
    with pytest.raises(DomainError, match=r"points must have entries of magnitude at most 1e\+50 \(MAX_MAGNITUDE\); "
                                          r"found 1e\+308 at index \(0, 0\)"):
        project([[1e308, 0.0, 0.5]])


def test_a_depth_below_z_min_is_refused_not_nan():
    # 1/Z = 1e160 squared overflowed, times the zero entries of the map: NaN in L.
    with pytest.raises(DomainError, match=r"every depth must be >= Z_MIN = 0.001 m .*; got 1e-160"):
        point_interaction_matrix([0.1, 0.0], [1e-160])
    L = point_interaction_matrix([0.1, 0.0], [Z_MIN])
    np.testing.assert_allclose(L[0, :3], [-1 / Z_MIN, 0.0, 0.1 / Z_MIN])


@pytest.mark.parametrize("call, error, match", [
    (lambda: Camera(u0="x"), DomainError, "u0 must be a real number; got 'x'"),
    (lambda: Camera(v0=np.inf), DomainError, "v0 must be finite; got inf"),
    (lambda: Camera(px=True), DomainError, "px must be a real number; got True"),
    (lambda: Camera().activation([0.0, 0.0, 0.1, 0.1], [True]), ShapeError,
     r"behind must be a bool array of shape \(2,\); got shape \(1,\)"),
    (lambda: Camera().activation([0.0, 0.0], [[True], []]), DomainError, r"behind must be a bool array of shape \(1,\); got \[\[True\], \[\]\]"),
    (lambda: Camera().activation([0.0, 0.0], [1]), DomainError, r"behind must be a bool array of shape \(1,\); got \[1\]"),
    (lambda: interaction_matrix(None, [1.0], "desired", np.zeros((2, 6))), DomainError,
     "s must be a real number or an array of real numbers; got None"),
    (lambda: interaction_matrix([0.0, 0.0], [1.0], ["current"]), UnknownNameError, "interaction mode must be one of"),
    (lambda: PointFeatures(Camera(), SQUARE, None), DomainError, "desired must be a pinocchio.SE3"),
    (lambda: PointFeatures({}, SQUARE, pin.SE3.Identity()), DomainError, "camera must be a qpvfs.camera.Camera"),
])
def test_wrong_types_name_the_argument(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_camera_activation_zeroes_the_points_behind():
    h = Camera().activation([0.0, 0.0, 0.1, 0.1], np.array([False, True]))
    np.testing.assert_array_equal(h, [1.0, 1.0, 0.0, 0.0])
