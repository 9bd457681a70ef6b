"""wls and hqp formulations: equal to the closed forms, their regularisation, their freedom."""

import contextlib
from dataclasses import replace

import numpy as np
import pytest
from test_backends import ALL, backend_params

from qpvfs.backends import get_backend
from qpvfs.classify import non_redundant
from qpvfs.errors import DomainError, ShapeError, SolverError, UnknownNameError
from qpvfs.formulations import Context, make_law
from qpvfs.laws import LAWS, get_law
from qpvfs.operators import pinv
from qpvfs.scenario import bundled_scenarios, load_scenario
from qpvfs.simulate import simulate

SWITCHED = {"norm_switched", "large_projection", "large_projection_adaptive"}
EPS = 1e-6  # the wls default
#: (wls, hqp) solver error relative to 1 + ||qdot|| with default settings, measured on the
#: seeded problems below (docs/backends.md): the eps-weighted directions of wls are
#: resolved to about (dual tolerance) / eps by iterative solvers
TOL = {
    "proxsuite": (3e-5, 1e-6),  # warm-started: wls error depends on the previous call
    "qpsolvers:proxqp": (1e-5, 1e-6),
    "casadi:qpoases": (1e-3, 1e-4),
    "casadi:osqp": (1e-3, 1e-5),
    "casadi:proxqp": (1e-3, 1e-3),
}
WLS_TOL = {name: TOL.get(name, (1e-6, 1e-6))[0] for name in ALL}
HQP_TOL = {name: TOL.get(name, (1e-6, 1e-6))[1] for name in ALL}
FAST = ["numpy", "proxsuite", "osqp"]


def problem(rng, active: int, k: int = 8, n: int = 6):
    """Seeded J (k, n), e (k,), g (n,) and a binary h with ``active`` rows on."""
    J, e, g = rng.standard_normal((k, n)), rng.standard_normal(k), rng.standard_normal(n)
    h = np.zeros(k)
    h[rng.permutation(k)[:active]] = 1.0
    return J, e, h, g


def wls_bias(J, e, h):
    """Bound on the relative bias of wls: eps / sigma^2 for the smallest sigma of its tasks."""
    s = np.linalg.svd(h[:, None] * J, compute_uv=False)
    sigma = min(s[s > 1e-12].min(), np.linalg.norm(J.T @ (h * e)))
    return 2.0 * EPS / sigma**2


def law_params(name, J, e, h):
    """Thresholds that put ||He|| inside the switching interval (e0, e1)."""
    if name == "dls":
        return {"eta": 1e-3}  # the paper's 1e-6 (eps = 1e-12) is beyond iterative solvers
    if name not in SWITCHED:
        return {}
    norm = float(np.linalg.norm(h * e))
    return {"e0": 0.5 * norm, "e1": 2.0 * norm}


@pytest.mark.parametrize("backend", backend_params())
@pytest.mark.parametrize("formulation", ["wls", "hqp"])
@pytest.mark.parametrize("name", list(LAWS))
def test_equal_to_closed_form_at_binary_activations(name, formulation, backend):
    rng = np.random.default_rng(4)
    for active in (8, 6, 4):
        J, e, h, g = problem(rng, active)
        params = law_params(name, J, e, h)
        ref = get_law(name, **params).command(J, e, h, g)
        cmd = get_law(name, formulation, backend, **params).command(J, e, h, g)
        tol = HQP_TOL[backend]
        if formulation == "wls":
            tol = WLS_TOL[backend] + (0.0 if name == "dls" else wls_bias(J, e, h))
        tol *= 1.0 + np.linalg.norm(ref.qdot)
        np.testing.assert_allclose(cmd.main, ref.main, atol=tol, err_msg=f"{active} active")
        np.testing.assert_allclose(cmd.secondary, ref.secondary, atol=tol)
        np.testing.assert_allclose(cmd.projector, ref.projector, atol=tol)


@pytest.mark.parametrize("backend", backend_params(FAST))
@pytest.mark.parametrize("name", list(LAWS))
def test_hqp_equal_to_closed_form_in_the_buffer(name, backend, rng):
    """Off binary activations too: each law's H and H^ land where the closed form puts them."""
    J, e, _, g = problem(rng, 8)
    h = np.array([1.0, 0.3, 1.0, 0.8, 1.0, 0.0, 1.0, 0.6])
    params = law_params(name, J, e, h)
    ref = get_law(name, **params).command(J, e, h, g)
    cmd = get_law(name, "hqp", backend, **params).command(J, e, h, g)
    tol = 1e-6 * (1.0 + np.linalg.norm(ref.qdot))
    np.testing.assert_allclose(cmd.main, ref.main, atol=tol)
    np.testing.assert_allclose(cmd.secondary, ref.secondary, atol=tol)


@pytest.mark.parametrize("backend", backend_params(FAST))
@pytest.mark.parametrize("formulation", ["wls", "hqp"])
def test_continuous_blend_in_the_buffer(formulation, backend, rng):
    """(43) off binary activations: the blend of the 2^b subset problems is J^(+)H."""
    J, e, _, g = problem(rng, 8)
    h = np.array([1.0, 0.3, 1.0, 0.8, 1.0, 0.0, 1.0, 1.0])
    law = get_law("continuous", formulation, backend)
    ref = get_law("continuous").command(J, e, h, g)
    cmd = law.command(J, e, h, g)
    tol = WLS_TOL[backend] + wls_bias(J, e, h) if formulation == "wls" else 1e-6
    tol *= 1.0 + np.linalg.norm(ref.qdot)
    np.testing.assert_allclose(cmd.qdot, ref.qdot, atol=tol)
    np.testing.assert_allclose(cmd.secondary, ref.secondary, atol=tol)
    if formulation == "wls" and backend != "numpy":  # 4 subsets share one warm solver
        assert len(law.formulation.backend._objects) == 1


@pytest.mark.parametrize("backend", backend_params(["numpy", "proxsuite"]))
def test_equal_to_closed_form_on_the_bundled_scenarios(backend):
    """hqp reproduces every run of every bundled scenario over its first 5 iterations."""
    for name, _ in bundled_scenarios():
        scenario = load_scenario(name)
        for run in () if scenario.levels else scenario.runs:  # stacks: test_stack_scenarios.py
            if backend != "numpy" and run.params.get("eta", 1.0) < 1e-3:
                continue  # eps = eta^2 below what an iterative solver resolves (see docs)
            ref = simulate(scenario, run, iterations=5)
            got = simulate(scenario, replace(run, formulation="hqp", backend=backend), iterations=5)
            assert got.status == ref.status, (name, run.label, got.message)
            qdot = ref.trajectory["qdot"]
            np.testing.assert_allclose(got.trajectory["qdot"], qdot,
                                       atol=_qp_rounding(run, qdot.shape[1]) * (1.0 + np.abs(qdot).max()),
                                       err_msg=f"{name}: {run.label}")


def _qp_rounding(run, n: int) -> float:
    """1e-6, plus for (19) on a redundant arm (n > 6) the rounding of its QP: J^T J + eta^2 I
    has the eigenvalue eta^2 along the self-motion, where q is rounding (eps ||J|| ||r||), so
    any exact solver moves by ~eps ||J||^2 / eta^2 relative (numpy, daqp, quadprog: 2e-4 to
    8e-4 at eta = 1e-6 on the 7-DOF arm, whose ||J||^2 is about 30)."""
    eta = run.params.get("eta")
    return 1e-6 if eta is None or n <= 6 else 1e-6 + 30.0 * np.finfo(float).eps / eta**2


class TestRegularisation:
    """At a rank change, wls (18) with eps is (19) with eta = sqrt(eps); the solvers' own
    proximal terms (ProxQP rho, OSQP sigma) act the same way, reported as effective_eta.

    Rows 0-5 of J are orthonormal, so the singular value that row 5 brings is its
    activation t: (18) jumps by gain |e_5| as t leaves 0, (19) blends it in around t = eta.
    """

    rng = np.random.default_rng(3)
    J = np.vstack([np.linalg.qr(rng.standard_normal((6, 6)))[0], rng.standard_normal((2, 6))])
    e = rng.standard_normal(8)
    base = np.array([1.0, 1, 1, 1, 1, 0, 0, 0])

    def activation(self, t):
        h = self.base.copy()
        h[5] = t
        return h

    @pytest.mark.parametrize("backend", backend_params(FAST))
    def test_wls_18_is_19_with_eta_sqrt_eps(self, backend):
        wls = get_law("no_approx", "wls", backend, eps=1e-6)
        assert wls.formulation.effective_eta == pytest.approx(1e-3)
        dls = get_law("dls", eta=1e-3)
        for t in np.logspace(-6, 0, 7):
            h = self.activation(t)
            np.testing.assert_allclose(wls(self.J, self.e, h), dls(self.J, self.e, h),
                                       atol=WLS_TOL[backend])

    def test_the_blend_is_centred_on_eta(self):
        wls = get_law("no_approx", "wls", "numpy", eps=1e-6)
        closed = get_law("no_approx")
        off = closed(self.J, self.e, self.base)
        jump = 0.5 * abs(self.e[5])  # gain |e_5|
        at_once = closed(self.J, self.e, self.activation(1e-9))  # (18): the whole jump
        assert np.linalg.norm(at_once - off) == pytest.approx(jump)
        for t, fraction in ((1e-5, 1e-4), (1e-3, 0.5), (1e-1, 1 - 1e-4)):
            moved = np.linalg.norm(wls(self.J, self.e, self.activation(t)) - off)
            assert moved == pytest.approx(fraction * jump, rel=1e-3)

    @pytest.mark.parametrize(("backend", "setting"), [("proxsuite", "rho"), ("osqp", "sigma")])
    def test_solver_regularisation_acts_like_eta(self, backend, setting):
        """hqp (18) without ridge: exact on numpy; on a proximal solver the new row is kept
        above t ~ effective_eta = sqrt(rho) and lost below, wherever rho puts it."""
        closed, off = get_law("no_approx"), get_law("no_approx")(self.J, self.e, self.base)
        for reg, t, kept in ((1e-6, 1e-1, True), (1e-6, 1e-5, False), (1e-12, 1e-5, True)):
            hqp = get_law("no_approx", "hqp", get_backend(backend, **{setting: reg}), ridge=0.0)
            assert hqp.formulation.effective_eta == pytest.approx(np.sqrt(reg))
            h = self.activation(t)
            ref = closed(self.J, self.e, h)
            exact = get_law("no_approx", "hqp", "numpy", ridge=0.0)
            np.testing.assert_allclose(exact(self.J, self.e, h), ref, atol=1e-5)  # cond t^-2
            share = np.linalg.norm(hqp(self.J, self.e, h) - off) / np.linalg.norm(ref - off)
            assert share == pytest.approx(1.0, abs=1e-2) if kept else share < 0.5


@pytest.mark.parametrize("t", [6e-7, 1e-6])
@pytest.mark.parametrize("formulation", ["wls", "hqp"])
def test_dls_with_the_papers_eta_on_numpy(formulation, t, rng):
    """(19) with eta = 1e-6 is its own QP on numpy as a row enters (singular value ~ t ~ eta),
    to the QP's rounding cond(P) eps <= ||J||^2 eps / eta^2 (Table I's non-redundant case)."""
    J, row = non_redundant(rng)
    e, h = rng.standard_normal(4), np.ones(4)
    h[row] = t
    ref = get_law("dls", eta=1e-6)(J, e, h)
    got = get_law("dls", formulation, "numpy", eta=1e-6)(J, e, h)
    tol = np.linalg.norm(J, 2) ** 2 * np.finfo(float).eps / 1e-12
    np.testing.assert_allclose(got, ref, rtol=0, atol=tol * np.linalg.norm(ref))


def test_numpy_keeps_the_damping_down_to_the_rounding_of_p(rng):
    """The QP of (19) with eta = 1e-6 is (19) while eta^2 > 2 n eps ||J||^2 (||J|| < ~19
    at n = 6); past it eta^2 is rounding in J^T J and the QP is undamped least squares at
    the backend's rtol = 1e-12 on J^T J: -gain J^+ e with J's singular values below
    sqrt(rtol) ||J|| cut."""
    U, V = (np.linalg.qr(rng.standard_normal((m, m)))[0] for m in (8, 6))
    e = rng.standard_normal(8)
    wls = get_law("dls", "wls", "numpy", gain=0.5, eta=1e-6)
    damped = get_law("dls", gain=0.5, eta=1e-6)
    for top, law in ((10.0, damped), (40.0, lambda J, e: -0.5 * pinv(J, rtol=1e-6) @ e)):
        J = U[:, :6] @ np.diag([top, 2.0, 1.0, 0.5, 0.2, 1e-6]) @ V.T
        ref = law(J, e)
        np.testing.assert_allclose(wls(J, e), ref, rtol=0, atol=1e-2 * np.linalg.norm(ref), err_msg=str(top))


@pytest.mark.parametrize("t", [6e-7, 1e-6])
def test_hqp_ridge_acts_as_eta_at_a_rank_change(t, rng):
    """hqp (18) with the default ridge 1e-12 on numpy is (19) with eta = sqrt(ridge) = 1e-6
    as a row enters, not the closed form (18), to the rounding of level 1's QP."""
    J, row = non_redundant(rng)
    e, h = rng.standard_normal(4), np.ones(4)
    h[row] = t
    hqp = get_law("no_approx", "hqp", "numpy")
    assert hqp.formulation.effective_eta == pytest.approx(1e-6)
    ref = get_law("dls", eta=1e-6)(J, e, h)
    tol = np.linalg.norm(J, 2) ** 2 * np.finfo(float).eps / 1e-12
    np.testing.assert_allclose(hqp(J, e, h), ref, rtol=0, atol=tol * np.linalg.norm(ref))
    assert np.linalg.norm(get_law("no_approx")(J, e, h) - ref) > 0.1 * np.linalg.norm(ref)


class TestSecondaryFreedom:
    """8 features, rank 6, all active: what each law lets through of g."""

    rng = np.random.default_rng(8)
    J, e, g = rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)

    @pytest.mark.parametrize("backend", backend_params(FAST))
    def test_classical_task_realises_none_of_g(self, backend):
        cmd = get_law("classical", "hqp", backend).command(self.J, self.e, None, self.g)
        np.testing.assert_allclose(cmd.secondary, 0.0, atol=1e-7)

    @pytest.mark.parametrize("backend", backend_params(FAST))
    def test_norm_task_realises_all_of_g_but_along_its_jacobian(self, backend):
        cmd = get_law("norm", "hqp", backend).command(self.J, self.e, None, self.g)
        a = self.J.T @ self.e  # J_||e|| up to 1/||e||
        np.testing.assert_allclose(cmd.secondary, self.g - (a @ self.g) / (a @ a) * a, atol=1e-7)
        np.testing.assert_allclose(a @ cmd.qdot, -0.5 * self.e @ self.e, rtol=1e-7)

    @pytest.mark.parametrize("backend", backend_params(["proxsuite", "osqp", "qpsolvers:daqp"]))
    def test_decrease_inequality_realises_g_when_it_decreases_the_error(self, backend):
        law = get_law("decrease", "hqp", backend, gain=0.5)
        a = self.J.T @ self.e
        fast = self.g - ((a @ self.g) + self.e @ self.e) / (a @ a) * a  # e^T J g = -||e||^2
        cmd = law.command(self.J, self.e, None, fast)
        np.testing.assert_allclose(cmd.qdot, fast, atol=1e-7)
        slow = self.g - (a @ self.g) / (a @ a) * a  # e^T J g = 0: not enough
        ref = get_law("norm", gain=0.5).command(self.J, self.e, None, slow)
        cmd = law.command(self.J, self.e, None, slow)
        np.testing.assert_allclose(cmd.qdot, ref.qdot, atol=1e-7)
        np.testing.assert_allclose(cmd.projector, ref.projector, atol=1e-7)  # the active row


@pytest.mark.parametrize("backend", backend_params([b for b in ALL if b != "numpy"]))
@pytest.mark.parametrize("formulation", ["wls", "hqp"])
class TestHardConstraints:
    def test_visibility_keeps_the_points_in_the_image(self, formulation, backend, rng):
        J, e, _, g = problem(rng, 8)
        s = rng.uniform(-0.4, 0.4, 8)
        law = get_law("visibility", formulation, backend, dt_s=0.5)
        qdot = law(J, e, None, 10 * g, context=Context(s=s))
        assert np.all(np.abs(s + 0.5 * J @ qdot) <= 0.5 + 1e-7)

    def test_visibility_bounds_a_point_in_the_buffer_as_firmly(self, formulation, backend, rng):
        J, e, _, g = problem(rng, 8)
        s = np.r_[0.49, 0.49, rng.uniform(-0.3, 0.3, 6)]  # point 0 next to the corner
        h = np.r_[0.02, 0.02, np.ones(6)]  # ... deep in the activation buffer
        law = get_law("visibility", formulation, backend, dt_s=0.5)
        qdot = law(J, e, h, 10 * g, context=Context(s=s))
        assert np.all(np.abs(s + 0.5 * J @ qdot) <= 0.5 + 1e-7)

    def test_joint_limits_bound_the_velocity(self, formulation, backend, rng):
        J, e, _, g = problem(rng, 8)
        limits = {"q_min": -np.ones(6), "q_max": np.ones(6), "qdot_max": np.full(6, 0.2)}
        law = get_law("joint_limits", formulation, backend, dt_s=0.1, **limits)
        q = np.array([0.0, 0.99, 0.0, -0.99, 0.0, 0.0])
        qdot = law(J, 5 * e, None, g, context=Context(q=q))
        assert np.all(np.abs(qdot) <= 0.2 + 1e-7)
        assert qdot[1] <= 0.1 + 1e-7 and qdot[3] >= -0.1 - 1e-7


class TestErrors:
    def test_infeasible_decrease(self):
        J = np.array([[1.0, 0.0], [1.0, 0.0]])  # J^T e = 0 for e = (1, -1): no decrease
        with pytest.raises(SolverError, match=r"failed on a QP with n=2.*status") as info:
            get_law("decrease", "hqp", "proxsuite")(J, np.array([1.0, -1.0]))
        assert info.value.problem.n_in == 1

    def test_nan_in_the_jacobian(self):
        J = np.eye(2)
        J[0, 1] = np.nan
        with pytest.raises(DomainError, match=r"J must be finite; found nan at index \(0, 1\)"):
            get_law("classical", "wls", "proxsuite")(J, np.ones(2))

    def test_nan_in_g(self):
        with pytest.raises(DomainError, match=r"g must be finite"):
            get_law("norm", "hqp", "osqp")(np.eye(2), np.ones(2), None, np.array([0.0, np.nan]))

    def test_unknown_backend_through_get_law(self):
        with pytest.raises(UnknownNameError, match=r"unknown backend 'cplex'.*proxsuite"):
            get_law("classical", formulation="hqp", backend="cplex")

    def test_unknown_formulation_and_law(self):
        with pytest.raises(UnknownNameError, match=r"unknown formulation 'lp'.*closed_form, hqp"):
            get_law("classical", "lp")
        with pytest.raises(UnknownNameError, match=r"unknown law 'pid'.*decrease"):
            get_law("pid", "wls")

    def test_dls_takes_eta_not_eps(self):
        with pytest.raises(DomainError, match=r"'dls' sets eps = eta\^2"):
            get_law("dls", "wls", eps=1e-4)

    def test_missing_context(self):
        with pytest.raises(DomainError, match=r"'visibility' needs context.s"):
            get_law("visibility", "hqp")(np.eye(2), np.ones(2))

    def test_joint_limits_need_their_limits(self):
        with pytest.raises(DomainError, match=r"needs the parameter 'q_min'"):
            get_law("joint_limits", "hqp")


def test_a_damping_the_backend_cannot_resolve_is_refused():
    # With eps = eta^2 = 1e-12 and eps_abs = 1e-9, ProxQP accepts its warm start as optimal:
    # after a row is switched off it returned the previous command unchanged.
    with pytest.raises(DomainError, match=r"hqp law 'dls' damps by eta\^2 = 1e-12, below what backend 'proxsuite'"):
        get_law("dls", "hqp", "proxsuite", eta=1e-6)
    with pytest.raises(DomainError, match="wls law 'no_approx' damps by eps = 1e-09"):
        get_law("no_approx", "wls", "osqp", eps=1e-9)
    J, e = np.eye(2), np.array([1.0, -2.0])
    exact = get_law("dls", "hqp", "numpy", eta=1e-6)  # an exact backend resolves it
    np.testing.assert_allclose(exact(J, e, np.array([1.0, 0.0])), [-0.5, 0.0], atol=1e-9)


class TestParametersFirst:
    """Every parameter is checked, in one place, before any backend or solver is built."""

    @pytest.mark.parametrize("formulation, name, params, match", [
        ("wls", "classical", {"eps": "x"}, "eps must be a real number; got 'x'"),
        ("wls", "classical", {"eps": None}, "eps must be a real number; got None"),
        ("hqp", "classical", {"ridge": "x"}, "ridge must be a real number; got 'x'"),
        ("hqp", "norm", {"rtol": 1j}, "rtol must be a real number; got 1j"),
        *[(f, name, params, match) for f in ("wls", "hqp") for name, params, match in [
            ("dls", {"eta": "x"}, "eta must be a real number; got 'x'"),
            ("dls", {"eta": 1e200}, r"eta must be of magnitude at most 1e\+50 \(MAX_MAGNITUDE\); got 1e\+200"),
            ("dls", {"eta": None}, "eta must be a real number; got None"),
            ("decrease", {"gain": "x"}, "gain must be a real number; got 'x'"),
            ("visibility", {"bounds": (0.5, -0.5, -0.5, 0.5)}, "bounds must be"),
            ("joint_limits", {"q_min": [1j], "q_max": [1.0], "qdot_max": [1.0]}, "q_min must be a real number"),
        ]],
    ])
    def test_a_bad_parameter_is_a_domain_error_whatever_the_backend(self, formulation, name, params, match):
        # eps="x" raised TypeError and eta=1e200 OverflowError from the damping check
        for backend in ("proxsuite", "osqp", "qpsolvers:quadprog", "no-such-backend"):
            with pytest.raises(DomainError, match=match):
                get_law(name, formulation=formulation, backend=backend, **params)

    @pytest.mark.parametrize("backend", [123, ["numpy"], 1.5])
    def test_a_backend_of_the_wrong_type_names_the_argument(self, backend):
        with pytest.raises(DomainError, match=r"backend must be a backend name or a qpvfs.backends.Backend; got"):
            get_law("classical", formulation="wls", backend=backend)
        with pytest.raises(DomainError, match=r"backend must be a backend name"):
            get_law("decrease", "hqp", backend)
        with pytest.raises(DomainError, match="the closed_form formulation takes no backend"):
            get_law("classical", backend=backend)

    def test_a_name_of_the_wrong_type_is_an_unknown_name(self):
        with pytest.raises(UnknownNameError, match=r"unknown law \['x'\]; available laws: .*decrease"):
            get_law(["x"], "wls")
        with pytest.raises(UnknownNameError, match=r"unknown formulation \{\}"):
            get_law("classical", {})

    def test_a_context_of_the_wrong_type_names_the_argument(self):
        law = get_law("visibility", "hqp", "numpy")
        with pytest.raises(DomainError, match=r"context must be a qpvfs.command.Context or None; got \{'s'"):
            law(np.eye(2), np.ones(2), context={"s": np.zeros(2)})
        with pytest.raises(DomainError, match="context.s must be a real number or an array of real numbers"):
            law(np.eye(2), np.ones(2), context=Context(s=np.array([0.1, 0.2]) + 1j))
        with pytest.raises(DomainError, match="context.q must be a real number"):
            get_law("joint_limits", "wls", "numpy", q_min=-np.ones(2), q_max=np.ones(2),
                     qdot_max=np.ones(2))(np.eye(2), np.ones(2), context=Context(q=["a", "b"]))


def _all_laws(formulation):
    limits = {"q_min": -np.ones(3), "q_max": np.ones(3), "qdot_max": np.ones(3)}
    names = list(LAWS) + ([] if formulation == "closed_form" else ["decrease", "visibility", "joint_limits"])
    for name in names:
        params = limits if name == "joint_limits" else {}
        if formulation == "closed_form":
            yield name, get_law(name, **params)
        else:
            yield name, get_law(name, formulation, "numpy", **params)


@pytest.mark.parametrize("formulation", ["closed_form", "wls", "hqp"])
def test_no_feature_rows_command_the_projected_g_which_is_g(formulation):
    # k = 0: no task, so main = 0 and P = I, as for all rows at h = 0.
    J0, g, context = np.zeros((0, 3)), np.array([0.1, -0.2, 0.3]), Context(s=np.zeros(0), q=np.zeros(3))
    for name, law in _all_laws(formulation):
        cmd = law.command(J0, np.zeros(0), None, g, context=context)
        np.testing.assert_allclose(cmd.qdot, g, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(cmd.projector, np.eye(3), atol=1e-12, err_msg=name)
        np.testing.assert_array_equal(law.command(J0, np.zeros(0), context=context).qdot, np.zeros(3))
        if name not in ("visibility", "joint_limits", "decrease"):  # the same as every row off
            off = law.command(np.ones((2, 3)), np.ones(2), np.zeros(2), g, context=context)
            np.testing.assert_allclose(cmd.qdot, off.qdot, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("formulation", ["closed_form", "wls", "hqp"])
def test_no_column_is_a_shape_error_naming_j(formulation):
    for name, law in _all_laws(formulation):
        with pytest.raises(ShapeError, match=r"J must have at least one column \(n >= 1"):
            law(np.zeros((2, 0)), np.ones(2), context=Context(s=np.zeros(2), q=np.zeros(0)))


# --- constraints composed with any law on any QP formulation ---

from qpvfs.constraints import CONSTRAINTS, ErrorDecrease, JointLimits, Visibility  # noqa: E402


def _arm_problem(rng, k=8, n=6):
    J, e, g = rng.standard_normal((k, n)), rng.standard_normal(k), rng.standard_normal(n)
    h = np.ones(k)
    h[[1, 4]] = [0.0, 0.6]
    s = rng.uniform(-0.45, 0.45, k)
    return J, e, h, g, Context(s=s, q=rng.uniform(-0.9, 0.9, n))


def _violation(law, J, e, h, context, qdot):
    """The largest violation of the law's hard rows at qdot (relative to 1 + |C qdot|)."""
    worst = 0.0
    for c in law.constraints:
        C, lo, hi = c.rows(J, e, h, context)
        Cq = C @ qdot
        worst = max(worst, float(np.max(np.maximum(lo - Cq, Cq - hi) / (1 + np.abs(Cq)), initial=0.0)))
    return worst


LIMITS = {"kind": "joint_limits", "q_min": -np.ones(6), "q_max": np.ones(6), "qdot_max": np.full(6, 0.2)}


class TestConstraintsCompose:
    @pytest.mark.parametrize("formulation", ["wls", "hqp"])
    @pytest.mark.parametrize("name", list(LAWS))
    def test_every_law_within_joint_limits_and_visibility(self, name, formulation):
        """"(43) under joint limits", "large projection under visibility": every law, both
        constraints, both formulations; the command satisfies the rows, and where no row is
        active it is the unconstrained law's."""
        rng = np.random.default_rng(5)
        J, e, h, g, context = _arm_problem(rng)
        constraints = [LIMITS, {"kind": "visibility", "bounds": (-0.5, 0.5, -0.5, 0.5), "dt_s": 0.04}]
        params = {"eta": 1e-2} if name == "dls" else {}  # an eta proxsuite resolves
        law = get_law(name, formulation, "proxsuite", constraints=constraints, **params)
        assert law.needs_context and law.name == name
        assert law.equation.endswith("s.t. joint_limits s.t. visibility")
        for scale in (1.0, 1e-3):  # binding limits, then a command well inside them
            cmd = law.command(J, scale * e, h, scale * g, context=context)
            assert _violation(law, J, scale * e, h, context, cmd.qdot) < 1e-6
        free = get_law(name, formulation, "proxsuite", **params)(J, 1e-3 * e, h, 1e-3 * g)
        np.testing.assert_allclose(cmd.qdot, free, atol=1e-6 * (1 + np.abs(free).max()))

    @pytest.mark.parametrize("formulation", ["wls", "hqp"])
    def test_a_switched_blend_outside_the_constraints_is_projected_back(self, formulation):
        """large_projection's main part is the classical law's, its g part the blend of two
        constrained tasks: not a convex combination. Here (seeded, lambda-bar = 0.5) the
        blend leaves the speed box; the command is its projection, the clipped blend."""
        rng = np.random.default_rng(82)
        J, e, g = rng.normal(size=(2, 3)), rng.normal(size=2), 5.0 * rng.normal(size=3)
        e *= 0.2 / np.linalg.norm(e)
        limits = JointLimits(q_min=-np.ones(3), q_max=np.ones(3), qdot_max=np.full(3, 0.15))
        law = get_law("large_projection", formulation, "qpsolvers:quadprog", constraints=[limits])
        h, context = np.ones(2), Context(q=np.zeros(3))
        (classical, norm), hard = law.law.terms(J, e, h), limits.rows(J, e, h, context)
        assert (classical.main, norm.main) == (1.0, 0.0)
        assert classical.secondary == pytest.approx(0.5) and norm.secondary == pytest.approx(0.5)
        solve = law.formulation.solve
        c0, cg = solve(classical.task, None, hard), solve(classical.task, g, hard)
        n0, ng = solve(norm.task, None, hard), solve(norm.task, g, hard)
        blend = c0 + classical.secondary * (cg - c0) + norm.secondary * (ng - n0)
        assert np.abs(blend).max() > 0.15 + 0.05  # outside the box
        cmd = law.command(J, e, h, g, context=context)
        np.testing.assert_allclose(cmd.qdot, np.clip(blend, -0.15, 0.15), atol=1e-9)
        np.testing.assert_allclose(cmd.main, c0, atol=1e-12)  # feasible: kept

    def test_shorthands_are_their_law_with_their_constraints(self, rng):
        J, e, h, g, context = _arm_problem(rng)
        params = {"q_min": -np.ones(6), "q_max": np.ones(6), "qdot_max": np.full(6, 0.2)}
        pairs = [
            (get_law("visibility", "hqp", "qpsolvers:quadprog", gain=0.7, dt_s=0.1),
             get_law("classical", "hqp", "qpsolvers:quadprog", gain=0.7,
                     constraints=[Visibility(dt_s=0.1)])),
            (get_law("joint_limits", "wls", "qpsolvers:quadprog", **params),
             get_law("classical", "wls", "qpsolvers:quadprog", constraints=[JointLimits(**params)])),
        ]
        for short, long in pairs:
            np.testing.assert_array_equal(short(J, e, h, g, context=context), long(J, e, h, g, context=context))
        decrease = get_law("decrease", "hqp", "qpsolvers:quadprog", gain=0.3)
        assert decrease.params == {"gain": 0.3, "ridge": 1e-12, "rtol": None, "backend": "qpsolvers:quadprog"}
        assert not decrease.needs_context and isinstance(decrease.constraints[0], ErrorDecrease)

    def test_kinds_and_errors(self):
        assert set(CONSTRAINTS) >= {"visibility", "joint_limits", "error_decrease"}
        with pytest.raises(UnknownNameError, match=r"unknown constraint kind 'walls'; available: error_decrease, visibility, joint_limits"):
            get_law("classical", "wls", "numpy", constraints=[{"kind": "walls"}])
        with pytest.raises(DomainError, match=r"constraint 'visibility' has no parameter 'gain'"):
            get_law("classical", "wls", "numpy", constraints=[{"kind": "visibility", "gain": 1.0}])
        with pytest.raises(DomainError, match=r"a constraint is a qpvfs.constraints.Constraint or a dict with a 'kind'; got 3"):
            get_law("classical", "wls", "numpy", constraints=[3])
        with pytest.raises(DomainError, match=r"constraint 'visibility' needs context.s"):
            get_law("norm", "wls", "numpy", constraints=[{"kind": "visibility"}])(np.eye(2), np.ones(2))

    def test_a_law_under_the_error_decrease_decreases_the_error(self, rng):
        J, e, h, g, context = _arm_problem(rng)
        law = get_law("large_projection_adaptive", "hqp", "qpsolvers:quadprog",
                      constraints=[{"kind": "error_decrease", "gain": 0.4}])
        qdot = law(J, e, h, 10.0 * g)
        He = h * e
        assert He @ ((h[:, None] * J) @ qdot) <= -0.4 * He @ He * (1 - 1e-9)


@pytest.mark.parametrize("backend", ["numpy", "proxsuite", "osqp", "qpsolvers:quadprog", "casadi:qpoases"])
@pytest.mark.parametrize("name", ["continuous", "visibility", "large_projection"])
def test_formulated_laws_pickle_and_command_the_same(name, backend):
    import pickle

    rng = np.random.default_rng(8)
    J, e, h, g, context = _arm_problem(rng)
    law = get_law(name, "hqp", backend)
    before = law(J, e, h, g, context=context)  # live solver objects now exist
    again = pickle.loads(pickle.dumps(law))
    assert again.params == law.params and again.formulation.backend.settings == law.formulation.backend.settings
    np.testing.assert_allclose(again(J, e, h, g, context=context), before, rtol=0, atol=1e-7)


class TestMakeLawOfAnObject:
    def test_a_law_object_on_a_formulation(self, rng):
        from qpvfs.laws import Continuous

        J, e, h, g, _ = _arm_problem(rng)
        law = make_law(Continuous(gain=0.3), "hqp", "numpy", ridge=0.0)
        assert law.params == {"gain": 0.3, "max_buffer": 12, "ridge": 0.0, "rtol": None, "backend": "numpy"}
        np.testing.assert_allclose(law(J, e, h, g), get_law("continuous", gain=0.3)(J, e, h, g), atol=1e-9)

    def test_law_parameters_with_an_object_refused(self):
        from qpvfs.laws import Classical

        with pytest.raises(DomainError, match=r"formulation 'wls' has no parameter 'gain'; its parameters are \['eps'\]"):
            make_law(Classical(), "wls", "numpy", gain=1.0)
        with pytest.raises(DomainError, match=r"law must be a law object \(qpvfs.laws.Law; qpvfs.laws.get_law takes a name\); got 'classical'"):
            make_law("classical", "wls", "numpy")

    def test_registering_a_non_law_refused(self):
        from qpvfs.constraints import register_constraint
        from qpvfs.laws import register_law

        with pytest.raises(DomainError, match=r"register_law takes a Law subclass with a str name; got <class 'int'>"):
            register_law(int)
        with pytest.raises(DomainError, match=r"register_constraint takes a Constraint subclass with a str kind; got 3"):
            register_constraint(3)


def test_the_projector_of_an_active_subnormal_row_is_finite_and_scale_invariant():
    """decrease at e ~ 1e-311 (long fuzz profile): the active row J^T e is subnormal and
    pinv(R) was NaN; rows scaled by powers of two give the projector of e at unit scale."""
    J, h = np.array([[0.12573022, 0.3], [-0.13210486, 0.2]]), np.array([0.0, 1.0])
    e = np.array([6.40422650e-311, 1.04900117e-311])
    tiny = get_law("decrease", "wls", "proxsuite").command(J, e, h).projector
    unit = get_law("decrease", "wls", "proxsuite").command(J, e / np.abs(e).max(), h).projector
    assert np.all(np.isfinite(tiny))
    np.testing.assert_allclose(tiny, unit, atol=1e-12)
    assert np.linalg.matrix_rank(unit, tol=1e-8) == 1  # the decrease row removes one direction


@pytest.mark.parametrize("reference", [False, True])
def test_hqp_factors_the_task_once_per_command(monkeypatch, reference):
    """The main part and the part due to g share the task's M: its factorisation (the null
    space level 2 moves in) is computed once per command, not once per part, on the numpy
    reference and on the kernels; and once for a task and its r = 0 twin."""
    from qpvfs.compiled import numpy_reference
    from qpvfs.formulations import hqp

    rng = np.random.default_rng(3)
    J, e, g = rng.standard_normal((4, 6)), rng.standard_normal(4), rng.standard_normal(6)
    with numpy_reference() if reference else contextlib.nullcontext():
        law = get_law("classical", "hqp", "proxsuite")
        expected = get_law("classical")(J, e, None, g)
        calls, row_space, fused = [], hqp.row_space, hqp.linalg.cascade_parts_into
        monkeypatch.setattr(hqp, "row_space", lambda *a: calls.append(1) or row_space(*a))
        # the kernels' split factorises in the kernel that also forms the parts
        monkeypatch.setattr(hqp.linalg, "cascade_parts_into", lambda *a: calls.append(1) or fused(*a))
        qdot = law(J, e, None, g)
        task = law.law.terms(J, e, np.ones(4))[0].task
        law.formulation.solve(task, None)
        law.formulation.solve(task.without_error(), g)
    np.testing.assert_allclose(qdot, expected, atol=1e-6)
    assert len(calls) == 2  # the command (was 2: once per part), the task with its twin


@pytest.mark.parametrize("backend", ["numpy", "proxsuite"])
def test_hqp_with_g_is_one_cascade_of_one_qp(backend):
    """A command with g and no hard row is the cascade with g: one QP, level 1 (it was
    three: the cascade without g, then that of the r = 0 twin with g; then two), level 2
    being solved in closed form without hard rows; its part due to g is the cascade's
    projector applied to g, the main part the closed form's."""
    rng = np.random.default_rng(9)
    J, e, g = rng.standard_normal((8, 6)) @ rng.standard_normal((6, 7)), rng.standard_normal(8), rng.standard_normal(7)
    law = get_law("classical", "hqp", backend)
    law(J, e, None, g)  # the solver objects (proxsuite: its compiled path from the next call on)
    solves = []
    formulation = law.formulation
    solve = formulation.backend.solve
    formulation.backend.solve = lambda qp, **kw: solves.append(qp) or solve(qp, **kw)
    if backend == "proxsuite":
        task = formulation.backend.solve_task
        formulation.backend.solve_task = lambda *a: solves.append(a) or task(*a)
    cmd = law.command(J, e, None, g)
    assert len(solves) == 1
    np.testing.assert_allclose(cmd.secondary, cmd.projector @ g, rtol=0, atol=1e-14)
    closed = get_law("classical").command(J, e, None, g)
    np.testing.assert_allclose(cmd.qdot - cmd.secondary, closed.qdot - closed.secondary, atol=1e-6)
    np.testing.assert_allclose(cmd.qdot, closed.qdot, atol=1e-6)


@pytest.mark.parametrize("k, n", [(0, 3), (1, 6), (8, 6), (3, 7), (40, 20)])
def test_task_qp_builds_what_solve_built_skips_checking(k, n):
    """Backend.solve(qp, built=True) skips the type, shape and symmetry checks: task_qp's P
    is exactly symmetric (a symmetric BLAS product), its norms are those of the full check,
    and the magnitudes are still checked."""
    from qpvfs.formulations.qp import task_qp
    from qpvfs.task import Task

    rng = np.random.default_rng(k + n)
    M = rng.standard_normal((k, n)) * rng.random(k)[:, None] * 3
    qp = task_qp(Task(M, rng.standard_normal(k)), 1e-6, rng.standard_normal(n),
                 (rng.standard_normal((2, n)), -np.ones(2), np.ones(2)))
    assert np.array_equal(qp.P, qp.P.T) and qp.P.dtype == np.float64
    assert qp.norms_quiet(built=True) == qp.norms()
    huge = task_qp(Task(M, 1e80 * np.ones(k)), 1e-6, 1e160 * np.ones(n))
    with pytest.raises(DomainError, match=r"QP.q must be of magnitude <= 1e\+150"):
        get_backend("proxsuite").solve(huge, built=True)
