"""Bad input gets a clear error from one hierarchy, naming the argument and what was expected."""

import numpy as np
import pytest

from qpvfs import (
    DomainError,
    QpvfsError,
    ShapeError,
    UnknownNameError,
    continuous_inverse,
    damped_pinv,
    norm_projector,
    switched_projector,
)
from qpvfs.classify import activation_sweep, classify, max_rate, verdict
from qpvfs.laws import LAWS, get_law

J = np.arange(12.0).reshape(2, 6) / 10 + np.eye(2, 6)
E = np.array([0.1, -0.2])


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda law: law(J[0], E), ShapeError, r"J must be a 2-D matrix; got an array of shape \(6,\)"),
        (lambda law: law(J, np.ones(3)), ShapeError, "e must have length 2; got length 3"),
        (lambda law: law(J, E, h=np.ones(3)), ShapeError, "h must have length 2"),
        (lambda law: law(J, E, g=np.ones(5)), ShapeError, "g must have length 6; got length 5"),
        (lambda law: law(J, [np.nan, 0.0]), DomainError, r"e must be finite; found nan at index \(0,\)"),
        (lambda law: law(np.where(J > 0.5, np.inf, J), E), DomainError, "J must be finite; found inf"),
        (lambda law: law(J, E, h=[0.5, 1.2]), DomainError, r"h must lie in \[0, 1\]; found 1.2 at index 1"),
        (lambda law: law(J, E, h=[-0.1, 1.0]), DomainError, r"h must lie in \[0, 1\]"),
        (lambda law: law(J, E, g=[0, 0, 0, 0, 0, np.nan]), DomainError, "g must be finite"),
        (lambda law: law(J, ["a", "b"]), DomainError,
         r"e must be a real number or an array of real numbers; got \['a', 'b'\]"),
        (lambda law: law([[1.0, 2.0], [3.0]], E), DomainError, "J must be a real number or an array of real numbers"),
        (lambda law: law(J + 0.5j, E), DomainError, r"J must be a real number or an array of real numbers; got array"),
        (lambda law: law(J, E + 0j), DomainError, "e must be a real number or an array of real numbers"),
        (lambda law: law(J, E, h=[1.0, 0.5j]), DomainError, "h must be a real number or an array of real numbers"),
        (lambda law: law(J, E, g=np.ones(6) * 1j), DomainError, "g must be a real number or an array of real numbers"),
        (lambda law: law(J, E, h=[True, False]), DomainError, "h must be a real number or an array of real numbers"),
        (lambda law: law(J, ["0.1", "0.2"]), DomainError, "e must be a real number or an array of real numbers"),
        (lambda law: law(None, E), DomainError, "J must be a real number or an array of real numbers; got None"),
        (lambda law: law(np.zeros((2, 0)), E), ShapeError, r"J must have at least one column .*got shape \(2, 0\)"),
        (lambda law: law(J, [1e60, 0.0]), DomainError, r"e must have entries of magnitude at most 1e\+50 \(MAX_MAGNITUDE\)"),
        (lambda law: law(J * 1e-310, E), DomainError, r"J must be zero or have its largest entry at least 1e-50"),
    ],
)
@pytest.mark.parametrize("name", list(LAWS))
def test_every_law_rejects_bad_calls(name, call, error, match):
    with pytest.raises(error, match=match) as info:
        call(get_law(name))
    assert isinstance(info.value, QpvfsError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "name, params, match",
    [
        ("classical", {"gain": -1.0}, "gain must be > 0; got -1.0"),
        ("continuous", {"gain": 0.0}, "gain must be > 0; got 0.0"),
        ("dls", {"eta": -1e-3}, "eta must be > 0"),
        ("large_projection", {"e0": 0.5, "e1": 0.2}, "e0 must be smaller than e1; got e0=0.5, e1=0.2"),
        ("norm_switched", {"e0": -0.1}, "e0 must be >= 0"),
        ("classical", {"gain_schedule": "fast"}, "gain_schedule must be 'constant' or 'norm'"),
        ("no_approx", {"eta": 1e-3}, r"law 'no_approx' has no parameter 'eta'; its parameters are \['gain'\]"),
        ("dls", {"gain": "high"}, "gain must be a real number; got 'high'"),
        ("continuous", {"max_buffer": 2.7}, r"max_buffer must be an integer >= 0; got 2\.7"),
        ("continuous", {"max_buffer": 3.0}, r"max_buffer must be an integer >= 0; got 3\.0"),
        ("continuous", {"max_buffer": True}, "max_buffer must be an integer >= 0; got True"),
        ("classical", {"gain": 0.5j}, r"gain must be a real number; got 0.5j"),
        ("classical", {"gain": np.complex128(0.5)}, r"gain must be a real number"),
        ("classical", {"gain": "0.5"}, "gain must be a real number; got '0.5'"),
        ("classical", {"gain": True}, "gain must be a real number; got True"),
        ("classical", {"gain": [0.5]}, r"gain must be a real number; got \[0.5\]"),
        ("classical", {"gain": 1e51}, r"gain must be of magnitude at most 1e\+50 \(MAX_MAGNITUDE\); got 1e\+51"),
        ("classical", {"gain_schedule": np.array(["norm"])}, "gain_schedule must be 'constant' or 'norm'"),
        ("dls", {"eta": "x"}, "eta must be a real number; got 'x'"),
        ("dls", {"eta": 1e200}, r"eta must be of magnitude at most 1e\+50"),
        ("dls", {"eta": 1e-60}, r"eta must be at least 1e-50 \(MIN_SCALE\); got 1e-60"),
        ("large_projection", {"e1": 1j}, "e1 must be a real number"),
    ],
)
def test_bad_parameters(name, params, match):
    with pytest.raises(DomainError, match=match):
        get_law(name, **params)


@pytest.mark.parametrize("kwargs, match", [
    ({"name": ["x"]}, r"unknown law \['x'\]; available laws: full_approx"),
    ({"name": None}, "unknown law None; available laws"),
    ({"name": "classical", "formulation": 5}, "unknown formulation 5; available: closed_form, hqp, wls, pink"),
    ({"name": "classical", "formulation": ["wls"]}, r"unknown formulation \['wls'\]"),
    ({"name": "classical", "formulation": np.array(["wls", "hqp"])}, "unknown formulation array"),
])
def test_a_name_of_the_wrong_type_is_an_unknown_name(kwargs, match):
    with pytest.raises(UnknownNameError, match=match):
        get_law(**kwargs)


def test_a_gain_takes_numpy_and_python_reals():
    ref = get_law("classical", gain=0.25)(J, E)
    for gain in (np.float32(0.25), np.array(0.25), 0.25, np.int64(1) / 4):
        np.testing.assert_array_equal(get_law("classical", gain=gain)(J, E), ref)


def test_unknown_law_lists_the_available_ones():
    with pytest.raises(UnknownNameError, match="unknown law 'pinv'; available laws: full_approx, no_approx"):
        get_law("pinv")


def test_operators_reject_bad_input():
    with pytest.raises(DomainError, match="h must lie in"):
        continuous_inverse(J, [0.2, 2.0])
    with pytest.raises(DomainError, match="eta must be >= 0"):
        damped_pinv(J, -1.0)
    with pytest.raises(ShapeError, match="e must have length 2"):
        norm_projector(J, np.ones(6))
    with pytest.raises(DomainError, match="e0 must be smaller than e1"):
        switched_projector(J, E, 0.3, 0.3)


@pytest.mark.parametrize("call, match", [
    (lambda: activation_sweep(get_law("no_approx"), J, E, 2), r"row must index a row of J \(0 <= row < 2\); got 2"),
    (lambda: activation_sweep(get_law("no_approx"), J, E, -1), "row must be an integer >= 0; got -1"),
    (lambda: activation_sweep(get_law("no_approx"), J, E, 0, [1.0, 1.5]), r"hs must lie in \[0, 1\]; found 1.5"),
    (lambda: activation_sweep(get_law("no_approx"), J + 1j, E, 0), "J must be a real number"),
    (lambda: max_rate([1.0, 1.0], np.zeros((2, 6))), "hs must hold at least 2 values, each different"),
    (lambda: verdict(np.nan), "rate must be finite"),
    (lambda: classify(n=2), "n must be an integer >= 4; got 2"),
])
def test_classify_checks_its_arguments(call, match):
    with pytest.raises(DomainError, match=match):
        call()


def test_max_rate_wants_one_command_per_activation():
    with pytest.raises(ShapeError, match=r"qdots must have shape \(2, n\); got \(3, 6\)"):
        max_rate([1.0, 0.5], np.zeros((3, 6)))


def test_activation_sweep_known_values():
    qdots = activation_sweep(get_law("no_approx"), J, E, 1, [1.0, 0.0])
    np.testing.assert_allclose(qdots[0], get_law("no_approx")(J, E), atol=1e-15)
    np.testing.assert_allclose(qdots[1], get_law("no_approx")(J, E, [1.0, 0.0]), atol=1e-15)
    assert max_rate([1.0, 0.0], qdots) == pytest.approx(np.linalg.norm(qdots[1] - qdots[0]))


@pytest.mark.parametrize("ridge", ["x", -1.0, float("nan"), float("inf"), None])
def test_a_bad_ridge_is_refused_on_every_hqp_backend(ridge):
    from qpvfs.hierarchy import get_stack

    for backend in ("daqp", "proxsuite"):  # daqp's native hierarchy reads no ridge, but checks it
        with pytest.raises(DomainError, match=r"^ridge must be"):
            get_stack("classical", "hqp", backend, ridge=ridge)


def test_se3_to_pose_names_what_is_not_a_pose():
    from qpvfs.robots import se3_to_pose

    with pytest.raises(DomainError, match=r"^M must be a pinocchio.SE3; got None"):
        se3_to_pose(None)


@pytest.mark.parametrize("name", ["large_projection", "large_projection_adaptive"])
@pytest.mark.parametrize(("formulation", "backend"), [("hqp", "qpsolvers:quadprog"), ("wls", "proxsuite")])
def test_a_projector_within_hard_rows_is_read_where_its_term_ends_without_g(name, formulation, backend):
    # the large projection's g term has no main part: without g, its projector is read at
    # its own constrained solve; the decrease row inactive there, it is the law's own
    rng = np.random.default_rng(3)
    J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
    constrained = get_law(name, formulation, backend, constraints=[{"kind": "error_decrease"}]).command(J, e)
    np.testing.assert_allclose(constrained.projector, get_law(name).command(J, e).projector, atol=1e-12)
