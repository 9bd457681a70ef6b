"""pink as a peer (formulation "pink"): the same weighted least-squares problem as qpvfs's
wls formulation, its secondary motion and projector, and its refusals."""

import numpy as np
import pytest

from qpvfs.errors import BackendError, DomainError, ScenarioError, UnknownNameError
from qpvfs.laws import get_law
from qpvfs.peers import PINK_LAWS, pink_classes
from qpvfs.peers.pink_ import PINK_DAMPING

EXACT = ("qpsolvers:daqp", "qpsolvers:quadprog")  # active-set: the solution of the linear system
TOL = {"qpsolvers:daqp": 1e-10, "qpsolvers:quadprog": 1e-10, "qpsolvers:proxqp": 1e-7}
FULL, BUFFER = np.ones(8), np.r_[np.ones(5), 0.4, 0.7, 0.0]


def _task(rng):
    return rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)


def _wls(law, eps, **params):
    return get_law(law, "wls", "qpsolvers:quadprog", eps=eps, **params)


@pytest.mark.parametrize("backend", sorted(TOL))
@pytest.mark.parametrize("law, params", [("no_approx", {}), ("full_approx", {}), ("classical", {}),
                                         ("classical", {"gain_schedule": "norm"})])
@pytest.mark.parametrize("h", [FULL, BUFFER], ids=["full", "buffer"])
def test_pink_gives_the_wls_command_of_the_same_problem(backend, law, params, h, rng):
    """pink's min ||diag(h)(J qdot + gain e)||^2 + w^2 ||qdot - g||^2 + d ||qdot||^2 is wls with
    eps = w^2 + d and target w^2 g / (w^2 + d); (17) takes the binary H^ (the same at full h)."""
    J, e, g = _task(rng)
    w, d = 1e-3, PINK_DAMPING
    pink = get_law(law, "pink", backend, gain=0.7, **params)
    reference = _wls(law, w**2 + d, gain=0.7, **params)
    got = pink.command(J, e, h, g)
    np.testing.assert_allclose(got.qdot, reference.command(J, e, h, g * w**2 / (w**2 + d)).qdot,
                               atol=TOL[backend], rtol=0)
    np.testing.assert_allclose(got.projector, reference.command(J, e, h, g).projector * w**2 / (w**2 + d),
                               atol=1e-12, rtol=0)
    np.testing.assert_allclose(pink.command(J, e, h).qdot, reference.command(J, e, h).qdot,
                               atol=TOL[backend], rtol=0)


@pytest.mark.parametrize("backend", EXACT)
def test_pink_damps_19_by_eta_squared(backend, rng):
    """(19) through pink: its Tikhonov damping is eta^2; without posture task it is wls (19),
    with one it is wls with eps = w^2 + eta^2."""
    J, e, g = _task(rng)
    eta, w = 0.05, 0.02
    alone = get_law("dls", "pink", backend, eta=eta, posture_cost=0.0)
    assert alone.damping == eta**2
    np.testing.assert_allclose(alone(J, e, BUFFER), get_law("dls", "wls", backend, eta=eta)(J, e, BUFFER),
                               atol=1e-12, rtol=0)
    posture = get_law("dls", "pink", backend, eta=eta, posture_cost=w)
    eps = w**2 + eta**2
    np.testing.assert_allclose(posture(J, e, BUFFER, g), _wls("no_approx", eps)(J, e, BUFFER, g * w**2 / eps),
                               atol=1e-12, rtol=0)


def test_the_secondary_motion_is_what_the_posture_tasks_aim_at_g_adds(rng, monkeypatch):
    """secondary = qdot - (the command with the posture task aiming at no motion), solved
    only when read: projector @ g, the part due to g as for qpvfs's laws."""
    pink = pink_classes()[0]
    J, e, g = _task(rng)
    J, e, h = J[:4], e[:4], np.ones(4)  # 4 rows on 6 joints: a null space for g
    law = get_law("no_approx", "pink", "qpsolvers:daqp", posture_cost=0.1)
    targets = []
    solve = pink.solve_ik
    monkeypatch.setattr(pink, "solve_ik", lambda *a, **k: targets.append(a[1][1].target_q.copy()) or solve(*a, **k))
    cmd = law.command(J, e, h, g)
    np.testing.assert_array_equal(targets, [g])  # one solve_ik, the posture task one second of g ahead
    later = law.command(J, -e, h, -g)  # the next call does not change cmd's secondary
    targets.clear()
    still = law.command(J, e, h)
    np.testing.assert_allclose(cmd.secondary, cmd.qdot - still.qdot, atol=1e-12)
    np.testing.assert_array_equal(targets, [np.zeros(6), np.zeros(6)])  # still, then cmd.secondary's solve
    np.testing.assert_allclose(cmd.secondary, cmd.projector @ g, atol=1e-12)
    np.testing.assert_allclose(later.secondary, -cmd.secondary, atol=1e-12)
    monkeypatch.undo()
    # w^2 (A^T A + w^2 I)^-1 g: g's null-space part nearly whole, its row-space part damped by w^2 / sigma^2
    null = np.eye(6) - np.linalg.pinv(J) @ J
    np.testing.assert_allclose(cmd.secondary, null @ g, atol=0.1**2 / np.linalg.svd(J)[1][-1] ** 2 * 3)
    # without a posture task, pink ignores g
    plain = get_law("no_approx", "pink", "qpsolvers:daqp", posture_cost=0.0).command(J, e, h, g)
    np.testing.assert_array_equal(plain.secondary, np.zeros(6))
    np.testing.assert_array_equal(plain.projector, np.zeros((6, 6)))
    np.testing.assert_allclose(plain.qdot, np.linalg.pinv(J) @ (-0.5 * e), atol=1e-9)


@pytest.mark.parametrize("posture_cost", [1e-160, 1e-100, 1e-3])
def test_the_projector_is_finite_at_a_posture_cost_whose_square_is_subnormal(posture_cost):
    """w^2 (A^T A + w^2 I)^-1 at d = 0 on a rank-deficient A: 1 on null(A), w^2 / sigma^2 on
    its rows (the inverse of A^T A + 1e-320 I was inf and NaN at w = 1e-160, issue 23)."""
    J = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 0.0])[:, :6]
    law = get_law("no_approx", "pink", "qpsolvers:daqp", posture_cost=posture_cost, damping=0.0)
    P = law.command(J, np.ones(6), None, np.ones(6)).projector
    w2 = posture_cost**2
    np.testing.assert_allclose(P, np.diag([w2 / (s * s + w2) for s in (1.0, 2.0, 3.0, 4.0, 5.0, 0.0)]),
                               rtol=1e-12, atol=1e-300)  # w^2 = 1e-320 is subnormal


@pytest.mark.parametrize("call, error, match", [
    (lambda: get_law("continuous", "pink", "qpsolvers:daqp"), DomainError,
     r"formulation 'pink' solves the laws that are one weighted least-squares task, no_approx, full_approx, "
     r"dls, classical; law 'continuous' is not one of them"),
    (lambda: get_law("large_projection", "pink", "qpsolvers:daqp"), DomainError, r"law 'large_projection' is not one"),
    (lambda: get_law("visibility", "pink", "qpsolvers:daqp"), DomainError, r"law 'visibility' is not one"),
    (lambda: get_law("no_approx", "pink", "proxsuite"), DomainError,
     r"formulation 'pink' solves with pink.solve_ik through qpsolvers: backend must be 'qpsolvers:<solver>'; "
     r"got 'proxsuite'"),
    (lambda: get_law("no_approx", "pink", "qpsolvers:daqp", constraints=[{"kind": "error_decrease"}]), DomainError,
     r"formulation 'pink' takes no constraints .*; got \[.error_decrease.\] for law 'no_approx'"),
    (lambda: get_law("dls", "pink", "qpsolvers:daqp", damping=1e-3), DomainError,
     r"law 'dls' sets pink's damping = eta\^2: pass eta, not damping"),
    (lambda: get_law("no_approx", "pink", "qpsolvers:daqp", posture_cost=-1.0), DomainError, r"posture_cost"),
    (lambda: get_law("no_approx", "pink", "qpsolvers:daqp", eps=1e-6), DomainError,
     r"law 'no_approx' has no parameter 'eps'; its parameters are \['gain'\]"),
    (lambda: get_law("no_approx", "pinky", "qpsolvers:daqp"), UnknownNameError,
     r"unknown formulation 'pinky'; available: closed_form, hqp, wls, pink"),
])
def test_bad_pink_laws_are_refused(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_a_missing_pink_is_a_clear_error(monkeypatch):
    import sys

    pink_classes.cache_clear()
    monkeypatch.setitem(sys.modules, "pink", None)  # import pink raises ImportError
    try:
        with pytest.raises(BackendError, match=r"formulation 'pink' needs the pin-pink package \(pip install "
                                               r"pin-pink or pip install 'qpvfs\[peers\]'\)"):
            get_law("no_approx", "pink", "qpsolvers:daqp")
    finally:
        pink_classes.cache_clear()


def test_pink_laws_are_the_one_task_laws():
    assert sorted(PINK_LAWS) == ["classical", "dls", "full_approx", "no_approx"]


def test_a_pink_run_in_a_scenario_closes_the_loop():
    from qpvfs.scenario import load_scenario
    from qpvfs.scenario.toml import read_extended
    from qpvfs.scenario import find_scenario
    from qpvfs.simulate import simulate

    data = read_extended(find_scenario("seed000_exp1"))
    data["runs"] = [{"law": "no_approx", "formulation": "pink", "backend": "qpsolvers:daqp", "label": "pink"},
                    {"law": "no_approx", "formulation": "wls", "backend": "qpsolvers:daqp", "label": "wls",
                     "params": {"eps": 1e-6 + PINK_DAMPING}}]
    scenario = load_scenario(data)
    pink, wls = (simulate(scenario, run, iterations=200).trajectory for run in scenario.runs)
    np.testing.assert_allclose(pink["qdot"], wls["qdot"], atol=1e-9)
    data["runs"] = [{"law": "no_approx", "formulation": "pink"}]  # the default backend, proxsuite
    with pytest.raises(ScenarioError, match=r"key 'runs\[0\]\.params': .*backend must be 'qpsolvers:<solver>'"):
        load_scenario(data)


def test_the_documented_variant_loads(tmp_path):
    from pathlib import Path

    from qpvfs.comparison import load_comparison

    doc = (Path(__file__).resolve().parent.parent / "docs" / "peers.md").read_text()
    block = doc.split("```toml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "c.toml").write_text(f'scenario = "seed000_exp1"\n{block}')
    runs = load_comparison(tmp_path / "c.toml").runs
    assert [r.label for r in runs[-2:]] == ["no_approx.pink.qpsolvers-daqp", "dls_eta1e-3.pink.qpsolvers-daqp"]
    assert runs[-1].build_law().damping == 1e-3**2  # (19)'s eta^2


def test_with_no_feature_pink_commands_g():
    """k = 0 rows: nothing to do, qdot = g (the posture task alone, damped by d), as every law."""
    g = np.linspace(-1.0, 1.0, 6)
    cmd = get_law("no_approx", "pink", "qpsolvers:daqp").command(np.zeros((0, 6)), np.zeros(0), None, g)
    np.testing.assert_allclose(cmd.qdot, g * 1e-6 / (1e-6 + PINK_DAMPING), atol=1e-12)
    np.testing.assert_allclose(cmd.secondary, cmd.qdot, atol=1e-12)
