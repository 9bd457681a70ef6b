"""The closed loop under a Perturbation: what the law sees, what is logged, what is applied,
and the sweeps that draw it."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fuzz_settings, generators

from qpvfs.camera import point_interaction_matrix
from qpvfs.comparison import load_comparison
from qpvfs.compiled import numpy_reference
from qpvfs.errors import DomainError, ShapeError
from qpvfs.metrics import saturation
from qpvfs.scenario import load_scenario
from qpvfs.simulate import MAX_PIXEL_NOISE, SCALE_RANGE, ClosedLoop, Perturbation, simulate
from qpvfs.sweep import parse_sweep, plan_sweep, run_sweep

SCENARIO = load_scenario("seed000_exp1")  # free camera, L* ("desired")
CURRENT = replace(SCENARIO, interaction="current")
RUN = SCENARIO.run("continuous")
P = len(SCENARIO.points)
N = 40


def _same(a, b):
    """Every array of trajectory ``a`` is bitwise in ``b`` (the wall times apart)."""
    return all(np.array_equal(a[k], b[k]) for k in a if k != "law_us")


@pytest.fixture(scope="module")
def reference():
    with numpy_reference():
        return simulate(SCENARIO, RUN, N).trajectory


@pytest.mark.parametrize("perturbation", [
    Perturbation(), Perturbation(pixel_noise=np.zeros((N, 2 * P))), Perturbation(intrinsics_scale=np.ones(4)),
    Perturbation(depth_scale=np.ones(P)),
], ids=["defaults", "zero_noise", "unit_intrinsics", "unit_depths"])
def test_an_identity_perturbation_is_bitwise_the_unperturbed_loop(reference, perturbation):
    with numpy_reference():
        traj = simulate(SCENARIO, RUN, N, perturbation=perturbation).trajectory
    assert _same(reference, traj)
    assert np.array_equal(traj["s_measured"], traj["s"]) and np.array_equal(traj["e_measured"], traj["e"])
    assert "s_measured" not in reference and "qdot_sent" not in reference
    assert np.array_equal(traj["qdot_sent"], traj["qdot"])  # no delay: the command itself


def test_a_delay_applies_the_previous_command():
    traj = simulate(SCENARIO, RUN, N, perturbation=Perturbation(delay=1)).trajectory
    assert np.array_equal(traj["qdot_applied"][0], np.zeros(6))
    assert np.array_equal(traj["qdot_applied"][1:], traj["qdot"][:-1])
    assert np.abs(traj["qdot"][0]).max() > 0  # a command was withheld at iteration 0
    # the pose at 1 is still the initial one: the robot did not move at 0
    assert np.array_equal(traj["pose"][1], traj["pose"][0])
    # the command sent is logged, and saturation compares the applied velocity with it
    # (with qdot, every delayed iteration would count as saturated)
    assert np.array_equal(traj["qdot_sent"], traj["qdot_applied"])
    assert saturation(traj) == {"iterations_saturated": 0}
    assert saturation({k: v for k, v in traj.items() if k != "qdot_sent"})["iterations_saturated"] >= N - 1


def test_pixel_noise_moves_the_measured_features_only(reference):
    noise = np.random.default_rng(7).normal(0.0, 2.0, (N + 5, 2 * P))
    traj = simulate(SCENARIO, RUN, N, perturbation=Perturbation(pixel_noise=noise)).trajectory
    focal = np.tile([SCENARIO.camera.px, SCENARIO.camera.py], P)
    assert np.array_equal(traj["s"][0], reference["s"][0])  # the logged s is the true one
    assert np.array_equal(traj["s_measured"][0], traj["s"][0] + noise[0] / focal)
    assert np.array_equal(traj["e_measured"][0], traj["s_measured"][0] - reference["s"][0] + reference["e"][0])
    assert np.array_equal(traj["e"], traj["s"] - (reference["s"][0] - reference["e"][0]))
    assert np.allclose(traj["error_norm"].ravel(), np.linalg.norm(traj["e"], axis=1), rtol=1e-15, atol=0)
    assert not np.array_equal(traj["qdot"][0], reference["qdot"][0])  # the law saw the noise


def _first_jacobian(scenario, perturbation):
    """The J the law gets at iteration 0, and the loop."""
    loop = ClosedLoop(scenario, scenario.run("continuous"), N, perturbation)
    seen, command = [], loop.law.command_unchecked
    loop.law.command_unchecked = lambda J, *args: seen.append(J.copy()) or command(J, *args)
    loop.step(0)
    return seen[0], loop


@pytest.mark.parametrize("scenario", [CURRENT, SCENARIO], ids=["current", "desired"])
def test_a_depth_scale_of_two_doubles_the_depths_of_the_interaction_matrix(scenario):
    J, loop = _first_jacobian(scenario, Perturbation(depth_scale=np.full(P, 2.0)))
    features = loop.features  # the true ones, observed at iteration 0
    if scenario.interaction == "current":
        expected = point_interaction_matrix(features.s, 2.0 * features.depth)
    else:
        expected = point_interaction_matrix(features.s_star, 2.0 * features.depth_star)
    assert np.array_equal(J, expected)
    assert not np.allclose(J, point_interaction_matrix(features.s, features.depth))


def test_the_law_reads_the_image_through_its_own_camera():
    """Pixels of the true camera read back by the scaled one: x' = (u0 + px x - u0') / px'."""
    k = np.array([1.05, 0.97, 1.02, 0.99])
    traj = simulate(CURRENT, RUN, N, perturbation=Perturbation(intrinsics_scale=k)).trajectory
    camera, law_camera = CURRENT.camera, replace(CURRENT.camera, px=800 * 1.05, py=800 * 0.97, u0=320 * 1.02,
                                                 v0=240 * 0.99)
    uv = camera.to_pixels(traj["s"][0])
    expected = np.empty(2 * P)
    expected[0::2] = (uv[0::2] - law_camera.u0) / law_camera.px
    expected[1::2] = (uv[1::2] - law_camera.v0) / law_camera.py
    assert np.allclose(traj["s_measured"][0], expected, rtol=0, atol=1e-15)
    assert np.array_equal(traj["h"][0], law_camera.activation(traj["s_measured"][0], traj["behind"][0]))
    s_star = traj["s_measured"][0] - traj["e_measured"][0]
    star_uv = camera.to_pixels(traj["s"][0] - traj["e"][0])
    assert np.allclose(s_star[0::2], (star_uv[0::2] - law_camera.u0) / law_camera.px, rtol=0, atol=1e-15)


@pytest.mark.parametrize(("fields", "error", "match"), [
    ({"pixel_noise": np.zeros((N - 1, 2 * P))}, ShapeError, r"pixel_noise must have shape \(N, 4\) with N >= 40 .*; got \(39, 4\)"),
    ({"pixel_noise": np.zeros((N, 2 * P + 1))}, ShapeError, r"pixel_noise must have shape \(N, 4\) .*; got \(40, 5\)"),
    ({"pixel_noise": np.zeros(2 * P)}, ShapeError, r"perturbation.pixel_noise must be a 2-D matrix; got .* \(4,\)"),
    ({"pixel_noise": np.full((N, 2 * P), np.nan)}, DomainError, r"perturbation.pixel_noise must be finite; found nan"),
    ({"pixel_noise": np.full((N, 2 * P), 2e4)}, DomainError, r"perturbation.pixel_noise must have entries in \[-10000, 10000\] px"),
    ({"pixel_noise": "noise"}, DomainError, r"perturbation.pixel_noise must be a real number or an array"),
    ({"depth_scale": np.ones(P + 1)}, ShapeError, rf"perturbation.depth_scale must have length {P}; got length {P + 1}"),
    ({"depth_scale": np.zeros(P)}, DomainError, r"perturbation.depth_scale must hold factors in \[0.001, 1000\]; got \[0.0"),
    ({"depth_scale": np.full(P, -1.0)}, DomainError, r"perturbation.depth_scale must hold factors in"),
    ({"depth_scale": np.full(P, np.inf)}, DomainError, r"perturbation.depth_scale must be finite"),
    ({"intrinsics_scale": np.ones(3)}, ShapeError, r"perturbation.intrinsics_scale must have length 4; got length 3"),
    ({"intrinsics_scale": [1, 1, 1, 1e4]}, DomainError, r"perturbation.intrinsics_scale must hold factors in"),
    ({"delay": 2}, DomainError, r"perturbation.delay must be 0 or 1 \(periods\); got 2"),
    ({"delay": -1}, DomainError, r"perturbation.delay must be an integer >= 0; got -1"),
    ({"delay": True}, DomainError, r"perturbation.delay must be an integer >= 0; got True"),
    ({"delay": 0.5}, DomainError, r"perturbation.delay must be an integer >= 0; got 0.5"),
])
def test_every_bad_field_is_named(fields, error, match):
    with pytest.raises(error, match=match):
        ClosedLoop(SCENARIO, RUN, N, Perturbation(**fields))


def test_a_perturbation_of_another_type_is_refused():
    with pytest.raises(DomainError, match=r"perturbation must be a qpvfs.simulate.Perturbation; got \{'delay': 1\}"):
        simulate(SCENARIO, RUN, N, perturbation={"delay": 1})


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    path = tmp_path_factory.mktemp("comparisons") / "short.toml"
    path.write_text('scenario = "seed000_exp1"\niterations = 30\n')
    return load_comparison(path)


def test_a_noisy_sweep_runs_and_is_seeded(short, tmp_path):
    base = {"samples": 3, "seed": 2, "runs": ["continuous", "no_approx"], "initial": {"translation": [0.01, 0.01, 0.02]}}
    tables = {}
    for name, extra in [("clean", {}), ("noisy", {"pixel_noise": 1.0, "depth_error": 0.1, "delay": True}),
                        ("again", {"pixel_noise": 1.0, "depth_error": 0.1, "delay": True})]:
        result = run_sweep(plan_sweep(short, parse_sweep({**base, **extra})), tmp_path / name, jobs=1)
        assert [r["status"] for r in result.rows] == ["max_iterations"] * 6
        tables[name] = (tmp_path / name / "samples.csv").read_text()
    assert tables["noisy"] != tables["clean"] and tables["noisy"] == tables["again"]


@st.composite
def perturbations(draw):
    """Any accepted perturbation: noise up to MAX_PIXEL_NOISE, factors across SCALE_RANGE (log-uniform)."""
    rng = draw(generators())
    lo, hi = np.log(SCALE_RANGE)
    std = draw(st.sampled_from([0.0, 0.5, 50.0, MAX_PIXEL_NOISE / 4]))
    noise = np.clip(std * rng.standard_normal((N, 2 * P)), -MAX_PIXEL_NOISE, MAX_PIXEL_NOISE)
    return Perturbation(draw(st.sampled_from([None, noise])), np.exp(rng.uniform(lo, hi, P)),
                        draw(st.sampled_from([None, np.exp(rng.uniform(lo, hi, 4))])), draw(st.integers(0, 1)))


@pytest.mark.fuzz
@fuzz_settings
@given(perturbations(), st.sampled_from([CURRENT, SCENARIO]))
def test_any_accepted_perturbation_gives_a_finite_true_log_or_a_named_divergence(perturbation, scenario):
    result = simulate(scenario, RUN, 8, perturbation=perturbation)
    traj, done = result.trajectory, result.iterations
    assert result.status in ("max_iterations", "converged") or result.message.startswith(f"iteration {done}: ")
    assert all(np.isfinite(traj[k]).all() for k in ("qdot", "qdot_applied", "s", "e", "s_measured", "h"))
    s_star = traj["s"][0] - traj["e"][0]
    assert np.array_equal(traj["e"], traj["s"] - s_star)  # the true task, whatever the law saw
    if perturbation.delay and done:
        assert np.array_equal(traj["qdot_applied"][1:], traj["qdot"][:-1]) and not traj["qdot_applied"][0].any()
