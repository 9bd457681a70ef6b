"""QP backends: the registry, known solutions, persistence, and the failure paths."""

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from qpvfs.backends import QP, Solution, available_backends, get_backend
from qpvfs.backends.base import ATOL_FACTOR, MAX_QP_MAGNITUDE
from qpvfs.backends.proxsuite_ import MAX_ITER, MAX_ITER_IN
from qpvfs.errors import BackendError, DomainError, ShapeError, SolverError, UnknownNameError
from qpvfs.operators import damped_pinv

#: every backend qpvfs can name; the ones not installed are skipped with their reason
ALL = [
    "numpy", "proxsuite", "osqp",
    "qpsolvers:daqp", "qpsolvers:quadprog", "qpsolvers:proxqp", "qpsolvers:osqp",
    "casadi:qpoases", "casadi:osqp", "casadi:daqp", "casadi:proxqp", "casadi:qrqp",
]
#: absolute tolerance on x for each backend with its default settings
TOL = {"casadi:proxqp": 1e-6}
ACTIVE_SET_FREE = {"numpy"}  # backends that need the inequalities inactive


def backend_params(names=ALL):
    out = []
    for name in names:
        marks = [] if name in available_backends() else [
            pytest.mark.skip(reason=f"backend {name!r} not installed")]
        out.append(pytest.param(name, marks=marks, id=name))
    return out


def known_qp(rng, n=6, n_eq=2, n_in=4, active=(0, 1)):
    """A strictly convex QP built from its KKT point: rows in ``active`` are tight."""
    M = rng.standard_normal((n + 2, n))
    P = M.T @ M + 0.1 * np.eye(n)
    x = rng.standard_normal(n)
    A, C = rng.standard_normal((n_eq, n)), rng.standard_normal((n_in, n))
    y, z = rng.standard_normal(n_eq), np.zeros(n_in)
    Cx = C @ x
    l, u = Cx - 1.0, Cx + 1.0
    l[1::3] = -np.inf
    for i in active:
        if i % 2:
            u[i], z[i] = Cx[i], 1.0 + rng.random()
        else:
            l[i], z[i] = Cx[i], -1.0 - rng.random()
    q = -(P @ x + A.T @ y + C.T @ z)
    return QP(P, q, A, A @ x, C, l, u), x, y, z


class TestRegistry:
    def test_lists_the_persistent_backends(self):
        assert {"numpy", "proxsuite", "osqp"} <= set(available_backends())
        assert available_backends() == sorted(available_backends())

    def test_unknown_name_lists_the_available_ones(self):
        with pytest.raises(UnknownNameError, match=r"unknown backend 'cvxopt'.*numpy, osqp"):
            get_backend("cvxopt")

    @pytest.mark.parametrize("name", ["qpsolvers:nosuchsolver", "casadi:nosuchplugin"])
    def test_missing_solver_of_a_family(self, name):
        with pytest.raises(BackendError, match=r"finds no solver 'nosuch.*available backends"):
            get_backend(name)

    def test_unknown_setting(self):
        with pytest.raises(BackendError, match=r"unknown setting\(s\) \['tolerance'\]"):
            get_backend("proxsuite", tolerance=1e-3)

    @pytest.mark.parametrize("name", backend_params(["casadi:qpoases"]))
    def test_unknown_plugin_option(self, name):
        with pytest.raises(BackendError, match=r"rejected its settings.*Unknown option: tolerance"):
            get_backend(name, tolerance=1e-3).solve(QP(np.eye(2), np.ones(2)))


class TestSettings:
    """Setting values are checked by kind when a backend is made; a pass-through solver's
    refusal at its first solve is a BackendError naming the settings."""

    @pytest.mark.parametrize("name, settings, message", [
        ("proxsuite", {"eps_abs": -1e-9}, r"'eps_abs' must be a finite number >= 0; got -1e-09"),
        ("proxsuite", {"max_iter": 0}, r"'max_iter' must be an int > 0; got 0"),
        ("proxsuite", {"max_iter": 100.0}, r"'max_iter' must be an int > 0; got 100.0"),
        ("proxsuite", {"rho": "1e-6"}, r"'rho' must be a finite number >= 0; got '1e-6'"),
        ("proxsuite", {"warm_start": -1}, r"'warm_start' must be a bool or an int mode >= 0; got -1"),
        ("osqp", {"eps_rel": np.nan}, r"'eps_rel' must be a finite number >= 0; got nan"),
        ("osqp", {"sigma": 0.0}, r"'sigma' must be a finite number > 0; got 0.0"),
        ("osqp", {"eps_prim_inf": 0.0}, r"'eps_prim_inf' must be a finite number > 0; got 0.0"),
        ("osqp", {"scaling": True}, r"'scaling' must be an int >= 0; got True"),
        ("osqp", {"polishing": "no"}, r"'polishing' must be a bool or an int mode >= 0; got 'no'"),
        ("osqp", {"max_iter": np.float64(100.0)}, r"'max_iter' must be an int > 0; got np.float64"),
        ("numpy", {"rtol": -1e-12}, r"'rtol' must be a finite number >= 0; got -1e-12"),
        ("numpy", {"feas_tol": np.inf}, r"'feas_tol' must be a finite number >= 0; got inf"),
        ("numpy", {"residual_rtol": None}, r"'residual_rtol' must be a finite number >= 0; got None"),
        ("numpy", {"residual_rtol": False}, r"'residual_rtol' must be a finite number >= 0; got False"),
    ])
    def test_bad_value_names_the_setting(self, name, settings, message):
        with pytest.raises(BackendError, match=rf"backend '{name}': setting {message}"):
            get_backend(name, **settings)

    def test_numpy_scalars_are_good_values(self, rng):
        backend = get_backend("osqp", max_iter=np.int64(20_000), eps_abs=np.float64(1e-9),
                              polishing=np.bool_(False))
        qp, x, _, _ = known_qp(rng)
        np.testing.assert_allclose(backend.solve(qp).x, x, atol=1e-7)
        with pytest.raises(BackendError, match=r"setting 'max_iter' must be an int > 0; got np.int64\(-1\)"):
            get_backend("osqp", max_iter=np.int64(-1))

    @pytest.mark.parametrize("name, settings", [
        ("osqp", {"adaptive_rho": 2}),  # OSQP 1.x's time-based adaptive rho, a mode
        ("osqp", {"polishing": 1, "eps_abs": np.array(1e-9)}),
        ("proxsuite", {"warm_start": 0, "eps_abs": np.array(1e-9)}),
    ])
    def test_values_the_solver_takes_are_accepted(self, name, settings, rng):
        qp, x, _, _ = known_qp(rng)
        np.testing.assert_allclose(get_backend(name, **settings).solve(qp).x, x, atol=1e-7)

    def test_osqp_needs_a_tolerance(self):
        with pytest.raises(BackendError, match=r"backend 'osqp': eps_abs or eps_rel must be > 0; "
                                               r"got eps_abs=0.0, eps_rel=0.0"):
            get_backend("osqp", eps_abs=0.0)  # eps_rel is 0 by default
        assert get_backend("osqp", eps_abs=0.0, eps_rel=1e-9).settings["eps_rel"] == 1e-9

    @pytest.mark.parametrize("name, match", [
        ("qpsolvers:proxqp", r"raised TypeError on its first use with the settings \{.*'tolerance': 0.001\}: "
                             r"solve\(\): incompatible function arguments"),
        ("qpsolvers:osqp", r"raised ValueError on its first use .*: Unrecognized settings \['tolerance'\]"),
        ("casadi:osqp", r"rejected its settings .*'tolerance': 0.001\}: Error calling OsqpInterface::init "
                        r"for 'qp': Not recognised"),
    ])
    def test_a_pass_through_solver_refusing_a_setting(self, name, match):
        if name not in available_backends():
            pytest.skip(f"backend {name!r} not installed")
        backend = get_backend(name, tolerance=1e-3)  # unchecked: the solver decides
        for _ in range(2):  # at the first solve, and again while none has succeeded
            with pytest.raises(BackendError, match=rf"backend '{name}' {match}") as info:
                backend.solve(QP(np.eye(2), np.ones(2)))
            assert info.value.__cause__ is not None  # the solver's own exception


@pytest.mark.parametrize("name", backend_params())
class TestEveryBackend:
    def test_equality_qp(self, name, rng):
        qp, x, y, _ = known_qp(rng, n_in=0, active=())
        sol = get_backend(name).solve(QP(qp.P, qp.q, qp.A, qp.b))
        tol = TOL.get(name, 1e-7)
        np.testing.assert_allclose(sol.x, x, atol=tol)
        np.testing.assert_allclose(sol.y, y, atol=100 * tol)
        assert sol.status == "solved" and sol.solve_time_us > 0 and sol.backend == name

    def test_active_inequalities(self, name, rng):
        if name in ACTIVE_SET_FREE:
            pytest.skip(f"{name} is a reference for inactive inequalities only")
        backend = get_backend(name)
        for _ in range(3):  # the same object, new data each call
            qp, x, y, z = known_qp(rng)
            sol = backend.solve(qp)
            np.testing.assert_allclose(sol.x, x, atol=TOL.get(name, 1e-7))
            np.testing.assert_allclose(sol.z, z, atol=1e-4)

    def test_infeasible_raises_with_problem_and_status(self, name):
        C = np.array([[1.0, 0.0], [1.0, 0.0]])
        qp = QP(np.eye(2), np.zeros(2), C=C, l=np.array([1.0, -np.inf]), u=np.array([np.inf, 0.0]))
        with pytest.raises(SolverError, match=r"failed on a QP with n=2.*status") as info:
            get_backend(name).solve(qp)
        assert info.value.problem is qp and info.value.status is not None


@pytest.mark.parametrize("name", backend_params(["numpy", "proxsuite", "osqp"]))
def test_semidefinite_least_squares(name, rng):
    """P = M^T M of rank 3 < n: the solvers attain the optimum, numpy the minimum norm."""
    M = rng.standard_normal((3, 6))
    r = rng.standard_normal(3)
    sol = get_backend(name).solve(QP(M.T @ M, -M.T @ r))
    np.testing.assert_allclose(M @ sol.x, r, atol=1e-6)
    if name == "numpy":
        np.testing.assert_allclose(sol.x, np.linalg.pinv(M) @ r, atol=1e-12)


@pytest.mark.parametrize("sigma", [1e-7, 1e-6])
def test_numpy_keeps_a_tiny_damping(sigma, rng):
    """P = J^T J + eta^2 I, eta = 1e-6, J (3, 6) with a singular value sigma near eta: the
    solution is the damped law -J^dagger e (least squares at rcond 1e-12 dropped eta^2 and
    that direction with it); to cond(P) eps, the forward error of a backward-stable solve."""
    eta = 1e-6
    U, V = np.linalg.qr(rng.standard_normal((3, 3)))[0], np.linalg.qr(rng.standard_normal((6, 3)))[0]
    J = U @ np.diag([2.0, 1.0, sigma]) @ V.T
    e = rng.standard_normal(3)
    P = J.T @ J + eta**2 * np.eye(6)
    ref = -damped_pinv(J, eta) @ e
    x = get_backend("numpy").solve(QP(P, J.T @ e)).x
    np.testing.assert_allclose(x, ref, rtol=0,
                               atol=np.linalg.cond(P) * np.finfo(float).eps * np.linalg.norm(ref))


@pytest.mark.parametrize("name", backend_params(["proxsuite", "osqp", "casadi:qpoases"]))
def test_solver_objects_persist_per_shape(name, rng):
    backend = get_backend(name)
    cache = backend._objects
    for n_in in (4, 4, 3, 4):
        qp, x, _, _ = known_qp(rng, n_in=n_in, active=(0,))
        np.testing.assert_allclose(backend.solve(qp).x, x, atol=1e-7)
    assert len(cache) == 2  # one per shape, reused when the shape comes back


def test_proxsuite_warm_start_from_previous_result(rng):
    backend = get_backend("proxsuite")
    qp, _, _, _ = known_qp(rng)
    cold = backend.solve(qp).iterations
    assert backend.solve(qp).iterations < max(cold, 1)
    assert backend.regularization == backend.settings["rho"]


class TestProblemChecks:
    @pytest.mark.parametrize("field", ["A", "b", "C", "q"])
    def test_nan_in_any_block_after_a_good_one(self, field):
        """The fast path's total of squares: a NaN in a later block is not hidden (a max()
        over the blocks' sums skipped it)."""
        data = {"P": np.eye(2), "q": np.zeros(2), "A": np.ones((1, 2)), "b": np.ones(1),
                "C": np.eye(2), "l": np.zeros(2), "u": np.ones(2)}
        bad = data[field].copy()
        bad.flat[-1] = np.nan
        with pytest.raises(DomainError, match=rf"QP.{field} must be finite; found nan"):
            QP(**{**data, field: bad}).check()

    def test_nan_in_data(self):
        P = np.eye(2)
        P[1, 0] = np.nan
        with pytest.raises(DomainError, match=r"QP.P must be finite; found nan at index \(1, 0\)"):
            get_backend("proxsuite").solve(QP(P, np.zeros(2)))

    def test_nan_bound(self):
        qp = QP(np.eye(2), np.zeros(2), C=np.eye(2), l=np.array([0.0, np.nan]), u=np.ones(2))
        with pytest.raises(DomainError, match=r"QP.l must be not NaN"):
            get_backend("osqp").solve(qp)

    def test_crossed_bounds(self):
        qp = QP(np.eye(2), np.zeros(2), C=np.eye(2), l=np.array([0.0, 2.0]), u=np.ones(2))
        with pytest.raises(DomainError, match=r"l must be <= u; row 1 has l=2.0 > u=1.0"):
            get_backend("numpy").solve(qp)

    def test_wrong_shape(self):
        with pytest.raises(ShapeError, match=r"QP.b must have shape \(1,\); got \(2,\)"):
            get_backend("numpy").solve(QP(np.eye(2), np.zeros(2), np.ones((1, 2)), np.ones(2)))

    @pytest.mark.parametrize("field, value, error, message", [
        ("C", np.array([[1.0, 0.0], [0.0, -np.inf]]), DomainError,
         r"QP.C must be finite; found -inf at index \(1, 1\)"),
        ("b", np.array([np.inf]), DomainError, r"QP.b must be finite; found inf at index \(0,\)"),
        ("u", np.array([1.0, np.nan]), DomainError, r"QP.u must be not NaN"),
        ("b", None, ShapeError, r"QP.b must have shape \(1,\); got \(\)"),
        ("u", np.ones(3), ShapeError, r"QP.u must have shape \(2,\); got \(3,\)"),
        ("q", np.zeros((2, 1)), ShapeError, r"QP.q must have shape \(n,\) with n >= 1 variables; got \(2, 1\)"),
    ])
    def test_each_field(self, field, value, error, message):
        data = {"P": np.eye(2), "q": np.zeros(2), "A": np.ones((1, 2)), "b": np.ones(1),
                "C": np.eye(2), "l": np.array([-np.inf, 0.0]), "u": np.array([np.inf, 1.0])}
        QP(**data).check()  # infinite bounds are fine
        with pytest.raises(error, match=message):
            QP(**{**data, field: value}).check()

    def test_non_symmetric_P(self, rng):
        M, w = rng.standard_normal((8, 6)), rng.random(8)
        P = (M.T * w) @ M  # M^T W M in floats: symmetric to rounding only
        assert not np.array_equal(P, P.T)
        get_backend("proxsuite").solve(QP(P, np.ones(6)))
        P[0, 1] += 1e-9 * np.linalg.norm(P)  # 14 times SYMMETRY_RTOL
        with pytest.raises(DomainError, match=r"QP.P must be symmetric \(\|\|P - P\^T\|\| <= 1e-10 "
                                              r"\|\|P\|\|\); found P\[0, 1\]=.* and P\[1, 0\]="):
            get_backend("proxsuite").solve(QP(P, np.ones(6)))
        big = np.array([[1.0, MAX_QP_MAGNITUDE], [0.0, 1.0]])  # at the limit: squares stay finite
        with pytest.raises(DomainError, match=r"found P\[0, 1\]=1e\+150"):
            QP(big, np.zeros(2)).check()

    def test_data_at_the_magnitude_limit_pass(self):
        big = np.full(2, MAX_QP_MAGNITUDE)  # their sum of squares overflows: a false alarm
        qp = QP(np.diag(big), big, C=np.eye(2), l=-big, u=big)
        assert qp.check() is qp  # and no warning (the suite runs it with -W error too)

    @pytest.mark.parametrize("field", ["P", "q", "A", "C"])
    def test_refusing_data_near_overflow_warns_nothing(self, field):
        """Squares of 1e200 overflow in the fast check: numpy's "overflow encountered in
        dot" escaped with the DomainError."""
        fields = {"P": np.eye(2), "q": np.ones(2), "A": np.ones((1, 2)), "b": np.ones(1),
                  "C": np.ones((1, 2)), "l": -np.ones(1), "u": np.ones(1)}
        fields[field] = fields[field] * 1e200
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(DomainError, match=rf"QP.{field} must be of magnitude <= 1e\+150"):
                get_backend("numpy").solve(QP(**fields))

    def test_a_huge_wrong_x_is_refused(self):
        """||x||^2 of an x of 1e200 overflowed: every tolerance became inf and passed a row
        violated by 1e200 (found with the fuzz's QPs of P ~ 1e-200, optimum ~ 1e186)."""
        backend = get_backend("numpy")
        backend._solve = lambda qp: Solution(np.array([1e200, 0.0]), z=np.zeros(1))
        qp = QP(np.eye(2), np.zeros(2), C=np.array([[1.0, 0.0]]), l=np.array([-np.inf]), u=np.ones(1))
        with pytest.raises(SolverError, match=r"row 0 of C x is 1e\+200, outside \[-inf, 1\] by 1e\+200"):
            backend.solve(qp)

    def test_non_finite_x_is_refused(self):
        backend = get_backend("numpy")
        backend._solve = lambda qp: Solution(np.array([0.0, np.inf]))
        with pytest.raises(SolverError, match=r"status solved but a non-finite x"):
            backend.solve(QP(np.eye(2), np.zeros(2)))


def test_the_documented_example_runs():
    docs = Path(__file__).resolve().parents[1] / "docs" / "backends.md"
    for block in re.findall(r"```python\n(.*?)```", docs.read_text(), flags=re.S):
        exec(block, {})


ALL_INSTALLED = backend_params(available_backends())
#: wls accuracy (relative to 1 + ||qdot||) of the backends below 1e-5, docs/backends.md
WLS_TOL = {"casadi:osqp": 1e-3, "casadi:qpoases": 1e-3, "casadi:proxqp": 1e-3,
           "proxsuite": 3e-5, "qpsolvers:proxqp": 1e-5}


class TestIssue9:
    """Regression tests of issue 9: no silent wrong answer, no escaping exception."""

    @pytest.mark.parametrize("name", ALL_INSTALLED)
    def test_infeasible_equalities_are_refused(self, name):
        qp = QP(np.eye(2), np.zeros(2), A=np.array([[1.0, 0], [2.0, 0]]), b=np.array([0.0, 1.0]))
        with pytest.raises(SolverError, match=r"n=2, 2 equalities") as info:
            get_backend(name).solve(qp)
        assert info.value.problem is qp

    def test_daqp_infeasible_returned_as_solved_is_caught(self):
        if "qpsolvers:daqp" not in available_backends():
            pytest.skip("qpsolvers:daqp not installed")
        qp = QP(np.eye(2), np.zeros(2), A=np.array([[1.0, 0], [2.0, 0]]), b=np.array([0.0, 1.0]))
        with pytest.raises(SolverError, match=r"status solved but \|\|A x - b\|\| = 1 > "):
            get_backend("qpsolvers:daqp").solve(qp)

    @pytest.mark.parametrize("name", ALL_INSTALLED)
    def test_infeasible_decrease_law(self, name):
        from qpvfs.laws import get_law
        J, e = np.vstack([np.eye(4, 6), np.zeros((4, 6))]), np.r_[np.zeros(4), np.ones(4)]
        with pytest.raises(SolverError):  # J^T e = 0, e != 0: no decreasing command
            get_law("decrease", formulation="wls", backend=name)(J, e)

    @pytest.mark.parametrize("name", ALL_INSTALLED)
    def test_decrease_law_independent_of_history(self, name, rng):
        """(J, e), then e = 0, then a g that decreases ||e||: g itself (qpOASES hot-started
        returned 8/7 g)."""
        from qpvfs.laws import get_law
        J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
        if name in ACTIVE_SET_FREE:
            pytest.skip(f"{name} is a reference for inactive inequalities only")
        law = get_law("decrease", formulation="wls", backend=name)
        law(J, e)
        law(J, np.zeros(8))
        g = -J.T @ e
        cmd = law(J, e, None, g)
        fresh = get_law("decrease", formulation="wls", backend=name)(J, e, None, g)
        np.testing.assert_allclose(cmd, fresh, rtol=WLS_TOL.get(name, 1e-5))
        np.testing.assert_allclose(cmd, g, rtol=1e-3)  # 8/7 g before

    @pytest.mark.parametrize("name", ALL_INSTALLED)
    def test_shuffled_sequence_equals_fresh_solves(self, name):
        rng = np.random.default_rng(9)
        problems = [known_qp(rng, n_in=n_in, active=active)
                    for n_in, active in [(4, (0, 1)), (4, ()), (3, (0,)), (4, (1,)), (0, ())] * 2]
        if name in ACTIVE_SET_FREE:
            problems = [p for p in problems if not np.any(p[3])]
        order = rng.permutation(len(problems))
        backend, tol = get_backend(name), TOL.get(name, 1e-7)
        for i in order:
            qp, x, _, _ = problems[i]
            np.testing.assert_allclose(backend.solve(qp).x, get_backend(name).solve(qp).x,
                                       atol=10 * tol)
            np.testing.assert_allclose(backend.solve(qp).x, x, atol=10 * tol)

    @pytest.mark.parametrize("name", ALL_INSTALLED)
    def test_wls_integer_jacobian_keeps_the_secondary_task(self, name):
        """casadi:highs (no longer offered) returned its start as optimal, 1.2 off."""
        from qpvfs.laws import get_law
        J = (np.arange(48).reshape(8, 6) % 5 - 2).astype(float)
        e, g = np.arange(8.0) - 3, np.ones(6)
        ref = get_law("classical")(J, e, None, g)
        cmd = get_law("classical", formulation="wls", backend=name)(J, e, None, g)
        np.testing.assert_allclose(cmd, ref, atol=WLS_TOL.get(name, 1e-5) * (1 + np.linalg.norm(ref)))

    @pytest.mark.parametrize("name", ALL_INSTALLED)
    def test_zero_variables(self, name):
        with pytest.raises(ShapeError, match=r"QP.q must have shape \(n,\) with n >= 1 variables; got \(0,\)"):
            get_backend(name).solve(QP(np.zeros((0, 0)), np.zeros(0)))

    @pytest.mark.parametrize("field, value, got", [
        ("P", [[1.0, 0.0], [0.0, 1.0]], "list"), ("q", "ab", "str"),
        ("P", np.eye(2, dtype=int), "int64 array"), ("q", np.zeros(2) + 0.5j, "complex128 array"),
        ("l", [0.0, 0.0], "list"),
    ])
    def test_wrong_types_name_the_field(self, field, value, got):
        data = {"P": np.eye(2), "q": np.zeros(2), "C": np.eye(2), "l": np.zeros(2), "u": np.ones(2)}
        with pytest.raises(DomainError, match=rf"QP.{field} must be a float64 numpy array; got {got}"):
            QP(**{**data, field: value}).check()

    @pytest.mark.parametrize("field, rows", [("b", "A"), ("l", "C"), ("u", "C")])
    def test_bounds_without_their_rows(self, field, rows):
        with pytest.raises(ShapeError, match=rf"QP.{field} must be None without QP.{rows} \(no rows\); "
                                             r"got ndarray of shape \(1,\)"):
            QP(np.eye(1), np.ones(1), **{field: np.ones(1)}).check()

    def test_none_for_a_required_field(self):
        with pytest.raises(ShapeError, match=r"QP.q must have shape \(n,\) with n >= 1 variables; got \(\)"):
            QP(np.eye(2), None).check()

    @pytest.mark.parametrize("name", [123, None, ["numpy"]])
    def test_backend_name_must_be_a_str(self, name):
        with pytest.raises(BackendError, match=rf"backend must be a name \(str\) among .*numpy.*; got {re.escape(repr(name))}"):
            get_backend(name)

    @pytest.mark.parametrize("field, value, message", [
        ("P", 1e200 * np.eye(2), r"QP.P must be of magnitude <= 1e\+150 \(MAX_QP_MAGNITUDE\); found 1e\+200 at index \(0, 0\)"),
        ("P", 1e300 * np.eye(2), r"QP.P must be of magnitude <= 1e\+150"),
        ("q", np.array([0.0, -1e151]), r"QP.q must be of magnitude .* found -1e\+151 at index \(1,\)"),
        ("u", np.array([1e160, np.inf]), r"QP.u must be within \+-1e\+150 or \+inf; found 1e\+160 at index \(0,\)"),
        ("l", np.array([-np.inf, -1e160]), r"QP.l must be within \+-1e\+150 or -inf; found -1e\+160"),
        ("l", np.array([np.inf, 0.0]), r"QP.l must be within \+-1e\+150 or -inf; found inf"),
    ])
    def test_magnitudes_beyond_the_limit(self, field, value, message):
        data = {"P": np.eye(2), "q": np.zeros(2), "C": np.eye(2), "l": np.full(2, -np.inf),
                "u": np.full(2, np.inf)}
        if field == "l" and value[0] == np.inf:
            data["u"] = np.full(2, np.inf)
        with pytest.raises(DomainError, match=message):
            QP(**{**data, field: value}).check()

    @pytest.mark.parametrize("name", backend_params(["casadi:proxqp", "casadi:qrqp"]))
    def test_huge_hessian_refused_before_the_solver(self, name):
        for scale in (1e200, 1e300):  # proxqp hung, qrqp returned x = 0 as success
            with pytest.raises(DomainError, match=r"QP.P must be of magnitude"):
                get_backend(name).solve(QP(scale * np.eye(2), np.ones(2)))

    @pytest.mark.parametrize("name", ALL_INSTALLED)
    def test_tiny_scaled_problem_is_solved_or_refused(self, name):
        """P = 1e-200 I, q = -1e-200: x = 1. An exact backend (atol 0) returns it or fails;
        the others are held to their stated absolute tolerance only."""
        backend = get_backend(name)
        try:
            x = backend.solve(QP(1e-200 * np.eye(2), np.full(2, -1e-200))).x
        except SolverError as err:
            assert err.status is not None
        else:
            if backend.atol == 0.0:
                np.testing.assert_allclose(x, 1.0, rtol=1e-6)
            assert np.linalg.norm(1e-200 * (x - 1.0)) <= ATOL_FACTOR * backend.atol + 1e-206

    @pytest.mark.parametrize("name", backend_params(
        [n for n in available_backends() if n.startswith(("qpsolvers:", "casadi:"))]))
    def test_pass_through_failure_after_first_use_is_a_solver_error(self, name, rng, monkeypatch):
        """The solver's own exception after a first success: SolverError with its status."""
        backend = get_backend(name)
        qp, _, _, _ = known_qp(rng)
        backend.solve(qp)  # first use succeeds

        def broken(*args, **kwargs):
            raise RuntimeError("solver blew up\ndetails")
        if name.startswith("qpsolvers:"):
            monkeypatch.setattr("qpsolvers.solve_problem", broken)
        else:
            for key in backend._objects:  # the kept function, and any fresh one of the retry
                backend._objects[key] = broken
            monkeypatch.setattr(backend, "_create", lambda *shape, **tight: broken)
        with pytest.raises(SolverError, match=rf"backend '{re.escape(name)}' failed on a QP with "
                                              r"n=6.*status raised RuntimeError: solver blew up \.\.\. details") as info:
            backend.solve(qp)
        assert info.value.problem is qp and info.value.status.startswith("raised RuntimeError")
        assert isinstance(info.value.__cause__, RuntimeError)

    def test_quadprog_problem_error_is_a_solver_error(self):
        if "qpsolvers:quadprog" not in available_backends():
            pytest.skip("qpsolvers:quadprog not installed")
        with pytest.raises(SolverError, match=r"status raised ProblemError: matrix P is not positive definite"):
            get_backend("qpsolvers:quadprog").solve(QP(np.zeros((2, 2)), np.ones(2)))

    @pytest.mark.parametrize("name", backend_params(
        ["qpsolvers:osqp", "qpsolvers:proxqp", "casadi:osqp", "casadi:proxqp"]))
    def test_pass_through_known_setting_checked(self, name):
        with pytest.raises(BackendError, match=rf"backend '{name}': setting 'eps_abs' must be a finite number >= 0; got 'x'"):
            get_backend(name, eps_abs="x")

    @pytest.mark.parametrize("name", backend_params(["casadi:daqp", "qpsolvers:daqp", "casadi:qrqp"]))
    def test_pass_through_unknown_kind_fails_at_first_use_as_backend_error(self, name):
        backend = get_backend(name, eps_abs="x")
        with pytest.raises(BackendError, match=r"(on its first use with the|rejected its) settings") as info:
            backend.solve(QP(np.eye(2), np.ones(2)))
        assert "eps_abs" in info.value.status

    def test_verification_costs_no_more_than_the_data_check(self, rng):
        """The verification is a few products: at n = 6 with 2 + 4 rows it costs about what
        QP.check does, whatever the machine (11 against 23 µs on a slow 2-core Xeon; under
        2x allows for a loaded machine, an SVD or a solve would be far above)."""
        import timeit
        from qpvfs.backends.verification import verify as _verify
        qp, _, _, _ = known_qp(rng)
        sol, norms = get_backend("proxsuite").solve(qp), qp.norms()
        assert _verify(qp, sol, norms, 1e-8, False) is None

        def best(f):
            return min(timeit.repeat(f, number=500, repeat=5))
        assert best(lambda: _verify(qp, sol, norms, 1e-8, False)) < 2 * best(qp.check)


#: a QP on which ProxQP from a zero start stops after two iterations at a non-optimal point
#: (row 0 inactive by 4e-3 with multiplier 1.2), reported solved; the optimum has row 0 active
_STALLED = QP(
    P=np.array([[11.86589176, 3.58862942, 1.33908801, -2.14964625, 2.26676657, 2.46801818],
                [3.58862942, 3.2289579, -0.54408517, -0.26616969, 0.12050508, 1.70874114],
                [1.33908801, -0.54408517, 4.23689776, 3.38138479, 0.56380919, 2.03637303],
                [-2.14964625, -0.26616969, 3.38138479, 7.98670916, -1.57794672, 2.33239197],
                [2.26676657, 0.12050508, 0.56380919, -1.57794672, 5.88077633, 0.64633668],
                [2.46801818, 1.70874114, 2.03637303, 2.33239197, 0.64633668, 7.16541746]]),
    q=np.array([-29.23813198, -12.43415099, -0.97535793, 10.29186797, -5.32826144, -8.5104423]),
    C=np.array([[-1.28836146, 0.39512206, 0.42986369, 0.69604272, -1.18411797, -0.66170257],
                [-0.43643525, -1.16980191, 1.73936788, -0.49591073, 0.32896963, -0.25857255]]),
    l=np.array([-np.inf, -2.27508534]), u=np.array([-2.91806389, -0.27508534]),
)


@pytest.mark.parametrize("name", backend_params([b for b in available_backends() if b != "numpy"]))
def test_a_non_optimal_point_reported_solved_is_not_returned(name):
    """ProxQP's zero-start answer satisfies feasibility and stationarity (with a multiplier
    on an inactive row): only the duality-gap check sees it; the fresh retry starts from the
    equality-constrained guess and finds the optimum, which quadprog (exact) gives."""
    x = get_backend(name).solve(_STALLED).x
    exact = get_backend("qpsolvers:quadprog").solve(_STALLED).x
    assert abs(_STALLED.C[0] @ exact - _STALLED.u[0]) < 1e-9  # row 0 active at the optimum
    np.testing.assert_allclose(x, exact, atol=1e-6)


@pytest.mark.parametrize("name", ["proxsuite", "osqp", "casadi:proxqp"])
@pytest.mark.parametrize("size", [1e8, 1e12])
def test_a_large_solution_is_solved_at_unit_scale_without_stalling(name, size):
    """At ||x|| ~ 1e8 the absolute eps_abs = 1e-9 asked for 1e-17 relative accuracy: ProxQP
    ran 1.4 million inner iterations (9 s). Solved at unit scale (exact powers of two), it
    takes a few, and the answer is the exact one to the solver's relative accuracy."""
    import time

    rng = np.random.default_rng(0)
    M = rng.standard_normal((8, 4))
    qp = QP(M.T @ M, size * rng.standard_normal(4), C=rng.standard_normal((3, 4)),
            l=-np.ones(3), u=np.ones(3))
    start = time.perf_counter()
    x = get_backend(name).solve(qp).x
    assert time.perf_counter() - start < 0.5
    exact = get_backend("qpsolvers:quadprog").solve(qp).x
    np.testing.assert_allclose(x, exact, rtol=0, atol=1e-6 * np.linalg.norm(exact))


@pytest.mark.parametrize("name", ["proxsuite", "osqp", "casadi:proxqp", "qpsolvers:quadprog"])
def test_a_huge_solution_behind_a_tiny_row_is_solved_at_unit_scale(name):
    """The decrease row J^T e of a law at ||e|| ~ 1e38 (fuzz): a row of norm 5e-7 bounding
    x at 1e84. ProxQP did not return (minutes); the bound and the row now enter the scale
    (x / 2^280, row / 2^-21), and the answer is the exact projection."""
    import time

    c = np.array([-3.45499006e-08, 4.62359374e-07, -1.26730059e-07, 2.80244006e-08])
    qp = QP(np.eye(4), np.zeros(4), C=c[None, :], l=np.array([-np.inf]), u=np.array([-2.96701579e77]))
    start = time.perf_counter()
    x = get_backend(name).solve(qp).x
    assert time.perf_counter() - start < 0.5
    np.testing.assert_allclose(x, qp.u[0] * c / (c @ c), rtol=1e-6)


def test_osqp_failing_to_factor_its_kkt_matrix_is_a_solver_error(monkeypatch):
    """Equality rows of 1e100 (fuzz): OSQP's setup raised its own OSQPException ("KKT matrix
    factorization"), which escaped the hierarchy; now a SolverError, and the broken solver
    is not kept."""
    import osqp

    def setup(self, *args, **kwargs):
        raise osqp.interface.OSQPException(4)

    monkeypatch.setattr(osqp.OSQP, "setup", setup)
    backend = get_backend("osqp")
    with pytest.raises(SolverError, match=r"backend 'osqp' failed .*: status raised OSQPException: 4"):
        backend.solve(QP(np.eye(2), np.ones(2)))
    assert not backend._objects
    monkeypatch.undo()
    np.testing.assert_allclose(backend.solve(QP(np.eye(2), np.ones(2))).x, -np.ones(2), atol=1e-6)


def test_highs_is_not_offered_and_says_why():
    """HiGHS's QP solver failed on well-posed QPs (long fuzz profile): not listed, and
    asking for it names the limit and the alternatives."""
    assert "casadi:highs" not in available_backends()
    with pytest.raises(BackendError, match=r"backend 'casadi:highs' is not offered: HiGHS 1.13's "
                                           r"QP solver fails on about 7 in 10,000 .*use casadi:daqp"):
        get_backend("casadi:highs")


#: well-posed QPs on which a backend returned a wrong or unverifiable result (long fuzz
#: profile), and the backend that failed
_FUZZ_FOUND = {
    # qrqp: "converged" after a blocked step, 0.51 outside row 0 (retry resumes from there)
    "casadi:qrqp": QP(
        P=np.array([[5.6752953, -0.80703283, 1.63594772], [-0.80703283, 1.34927643, 0.08584729],
                    [1.63594772, 0.08584729, 1.74158084]]),
        q=np.array([-7.63548879, 2.48532528, 0.08027891]),
        A=np.array([[0.07794622, 2.23540681, 0.80493372]]), b=np.array([-3.15868151]),
        C=np.array([[-0.69669742, -0.44599523, -1.45681903], [-0.04850934, 0.94493955, -1.83982525]]),
        l=np.array([-np.inf, -2.18608905]), u=np.array([-0.15365864, -0.18608905])),
    # qrqp: "Failed to calculate search direction" (a singular active set; also on resuming
    # with the rows it enforces at a zero multiplier)
    "casadi:qrqp singular": QP(
        P=np.array([[6.77570134, 1.12639337], [1.12639337, 0.98712029]]),
        q=np.array([10.16082066, -1.52950775]),
        C=np.array([[0.23538092, 1.57562603], [0.31664502, 0.51054666], [-1.49311668, 2.25272912]]),
        l=np.array([-np.inf, -1.38578882, 1.94585856]), u=np.array([2.40534473e-03, 6.14211177e-01, 3.94585856])),
    # ProxQP: a duality gap of 1.4e-5 even after its retry at rho = 1e-6 (0.08 off at 1e-12)
    "proxsuite": QP(
        P=np.array([[3.23484453, -1.07958045, -0.14739596], [-1.07958045, 2.35977135, 0.9815614],
                    [-0.14739596, 0.9815614, 1.47268607]]),
        q=np.array([-0.93898609, 1.16823834, 0.46957813]),
        C=np.array([[-0.78190846, -0.25719224, 0.00814218], [-0.27560291, 1.29406381, 1.00672432],
                    [-2.71116248, -1.88901325, -0.17477209]]),
        l=np.array([-np.inf, -1.40806414, -2.64749169]), u=np.array([-0.48084037, 0.59193586, -0.64749169])),
    # qpsolvers:proxqp: x = 0.601 returned as verified, the optimum 0.105 (its gap untested)
    "qpsolvers:proxqp": QP(
        P=np.array([[0.94340095]]), q=np.array([0.82747547]),
        C=np.array([[-0.53566937], [0.36159505], [1.30400005]]),
        l=np.array([-np.inf, -0.96206864, -0.86321024]), u=np.array([-0.05619178, 1.03793136, 1.13678976])),
}


@pytest.mark.parametrize("found_on", sorted(_FUZZ_FOUND))
@pytest.mark.parametrize("name", backend_params([b for b in ALL if b != "numpy"]))
def test_well_posed_qps_found_by_the_fuzz_are_solved_by_every_backend(name, found_on):
    """Each QP has an active row at its optimum (quadprog, exact); every backend returns that
    optimum to 1e-6 (casadi:proxqp too, now that its duality gap is verified)."""
    qp = _FUZZ_FOUND[found_on]
    exact = get_backend("qpsolvers:quadprog").solve(qp).x
    assert np.min(np.abs(np.r_[qp.C @ exact - qp.u, qp.C @ exact - qp.l])) < 1e-9
    np.testing.assert_allclose(get_backend(name).solve(qp).x, exact,
                               atol=1e-6 * (1 + np.linalg.norm(exact)))


@pytest.mark.parametrize("name, gap", [("proxsuite", "0.128"), ("qpsolvers:proxqp", "0.692")])
def test_proxqp_retry_tests_its_duality_gap(name, gap):
    """The cause of the proxsuite and qpsolvers:proxqp failures: ProxQP stops on its primal
    and dual residuals alone. The gap of ProxQP's duals is verified on both paths (it was
    not on qpsolvers:proxqp), and the first retry sets ProxQP's own duality-gap test at
    eps_abs (fresh at rho = 1e-6 without it, proxsuite still stopped 1.4e-5 off)."""
    qp, backend = _FUZZ_FOUND[name], get_backend(name)
    assert backend.complementary
    with pytest.raises(SolverError, match=rf"a duality gap sum \|z_i\| slack_i = {gap} > "):
        backend._verified(qp, None, qp.norms())  # the first solve alone
    exact = get_backend("qpsolvers:quadprog").solve(qp).x
    assert backend._forget(1)  # with ProxQP's duality-gap test
    np.testing.assert_allclose(backend._verified(qp, None, qp.norms()).x, exact, atol=1e-8)
    if name == "proxsuite":  # the last retry, fresh at rho = 1e-6 without the gap test, stops early
        assert backend._forget(2)
        with pytest.raises(SolverError, match=r"a duality gap sum \|z_i\| slack_i = 1.39e-05 > "):
            backend._verified(qp, None, qp.norms())
    last = 2 if name == "proxsuite" else 1
    assert not backend._forget(last + 1)  # no further retry


def test_qrqp_retry_resumes_from_its_active_set():
    """qrqp's first answer is 0.51 outside a row; the retry resumes from it (not a fresh
    start, which stops at the same point)."""
    backend, qp = get_backend("casadi:qrqp"), _FUZZ_FOUND["casadi:qrqp"]
    sol = backend._solve(qp)
    assert np.max(qp.C @ sol.x - qp.u) > 0.5  # qrqp's own answer: outside row 0
    backend._forget()
    assert set(backend._resume) == {"x0", "lam_a0", "lam_x0"}
    np.testing.assert_allclose(backend._solve(qp).x, get_backend("qpsolvers:quadprog").solve(qp).x,
                               atol=1e-9)


class TestBoundedCost:
    """Every ProxQP solve has a bounded cost: at most MAX_ITER outer iterations of at most
    MAX_ITER_IN + 1 Newton steps, in each of at most three attempts (the solve and its two
    retries). Counted in Newton steps over every attempt (wall time would be flaky)."""

    BOUND = 3 * MAX_ITER * (MAX_ITER_IN + 1)

    @pytest.fixture
    def steps(self, monkeypatch):
        """(Newton steps, outer iterations) of each ProxQP solve, appended as they run."""
        from qpvfs.backends.proxsuite_ import ProxsuiteBackend

        counts, create = [], ProxsuiteBackend._create

        class Counted:
            def __init__(self, solver):
                self._solver = solver

            def __getattr__(self, key):
                return getattr(self._solver, key)

            def solve(self):
                self._solver.solve()
                info = self._solver.results.info
                counts.append((info.iter, info.iter_ext))

        monkeypatch.setattr(ProxsuiteBackend, "_create", lambda self, qp, retry=0: Counted(create(self, qp, retry)))
        return counts

    def test_huge_equality_rows_are_solved_at_unit_scale(self, steps):
        """Equality rows of norm 1e100 (the long fuzz profile's 1800 s stop: 1e149): ProxQP's
        iterates overflow to NaN and it ran to its limits, 15 million Newton steps (53 s) per
        attempt. The rows are now divided by their norms (powers of two, exact) and the QP
        solved in a few steps, to the known optimum."""
        qp, x, _, _ = known_qp(np.random.default_rng(0))
        big = qp._replace(A=qp.A * 1e100, b=qp.b * 1e100)
        raw = _raw_proxqp(big)  # the cause: unscaled, ProxQP's residuals are NaN
        assert raw.info.status.name == "PROXQP_MAX_ITER_REACHED" and np.isnan(raw.info.pri_res)
        sol = get_backend("proxsuite").solve(big)
        assert sum(s for s, _ in steps) <= 20
        np.testing.assert_allclose(sol.x, x, atol=1e-6 * (1 + np.linalg.norm(x)))
        assert abs(np.linalg.norm(big.A @ sol.x - big.b)) <= 1e-6 * np.linalg.norm(big.b)

    @pytest.mark.parametrize("qp, status", [
        # crossed parallel rows (the fuzz's infeasible kind): r x >= 1 and r x <= 0
        (QP(np.array([[2.0, 0.5], [0.5, 1.0]]), np.array([0.3, -0.2]), C=np.array([[0.7, -1.2], [0.7, -1.2]]),
            l=np.array([1.0, -np.inf]), u=np.array([np.inf, 0.0])), "MAX_ITER_REACHED"),
        # P = 0 and two rows, unbounded along (-2, 1): 209,015 steps (1.3 s) per attempt before
        (QP(np.zeros((2, 2)), np.array([1.0, 0.5]), C=np.array([[1.0, -1.0], [-1.0, -2.0]]),
            l=np.full(2, -np.inf), u=np.ones(2)), "MAX_ITER_REACHED"),
        (QP(np.zeros((3, 3)), np.array([1.0, -2.0, 0.5])), "DUAL_INFEASIBLE"),  # P = 0, no row
    ], ids=["infeasible", "unbounded with rows", "unbounded"])
    def test_infeasible_and_unbounded_are_refused_within_the_bound(self, steps, qp, status):
        """ProxQP's 1e-12 infeasibility tolerances (needed by the wls problems) do not flag
        these; its own limits (10,000 outer, 1500 Newton steps each) let it run to them. The
        refusal names the status, the iterations and the residuals."""
        with pytest.raises(SolverError, match=rf"status PROXQP_{status} \(\d+ iterations \(\d+ outer\), "
                                              r"primal residual [-+.e\d]+, dual residual [-+.e\d]+\)$"):
            get_backend("proxsuite").solve(qp)
        assert len(steps) == 3  # the solve and its two retries
        assert sum(s for s, _ in steps) <= self.BOUND and all(o <= MAX_ITER for _, o in steps)

    def test_the_bound_is_far_above_what_verified_solves_take(self, steps, rng):
        """Well-posed QPs of up to 20 variables and 40 rows take a few dozen steps (docs:
        the test suite, the reports and 3000 such QPs took at most 32)."""
        for n, n_in in ((6, 4), (12, 24), (20, 40)):
            qp, x, _, _ = known_qp(rng, n=n, n_eq=2, n_in=n_in, active=range(0, n_in, 5))
            np.testing.assert_allclose(get_backend("proxsuite").solve(qp).x, x, atol=1e-6 * (1 + np.linalg.norm(x)))
        assert max(o for _, o in steps) <= MAX_ITER // 5 and max(s for s, _ in steps) <= MAX_ITER // 2

    def test_the_limits_are_settings(self):
        backend = get_backend("proxsuite", max_iter=5, max_iter_in=3)
        solver = backend._create(known_qp(np.random.default_rng(0))[0])
        assert (solver.settings.max_iter, solver.settings.max_iter_in) == (5, 3)
        with pytest.raises(BackendError, match=r"setting 'max_iter_in' must be an int > 0; got 0"):
            get_backend("proxsuite", max_iter_in=0)


def _raw_proxqp(qp: QP):
    """ProxQP on ``qp`` as given (no unit scale), with the backend's settings; the solver."""
    from proxsuite import proxqp

    from qpvfs.backends.proxsuite_ import ProxsuiteBackend

    solver = proxqp.dense.QP(*qp.shape)
    for key, value in ProxsuiteBackend.defaults.items():
        if key not in ("rho", "warm_start"):
            setattr(solver.settings, key, value)
    solver.init(qp.P, qp.q, qp.A, qp.b, qp.C, qp.l, qp.u, rho=ProxsuiteBackend.defaults["rho"])
    solver.solve()
    return solver.results


def test_casadi_proxqp_duality_gap_is_verified():
    """casadi's proxqp plugin stopped 8.9e-6 off this optimum with a multiplier on an
    inactive row, as verified (its gap was not tested; it takes no gap setting). The gap is
    verified now, and the retry at eps_abs / 100 finds the optimum."""
    qp = QP(P=np.array([[3.78604451, -1.91195202], [-1.91195202, 3.42085546]]),
            q=np.array([4.02773924, -0.41304666]),
            C=np.array([[-0.71761528, 1.18562136], [0.89453375, -0.54404782], [-0.54658792, 1.92958774]]),
            l=np.array([-np.inf, -1.50415856, -2.77873213]), u=np.array([-0.57439615, 0.49584144, -0.77873213]))
    exact = get_backend("qpsolvers:quadprog").solve(qp).x
    backend = get_backend("casadi:proxqp")
    assert backend.complementary
    with pytest.raises(SolverError, match=r"a duality gap sum \|z_i\| slack_i = 2.\d+e-05 > 1.\d+e-05"):
        backend._verified(qp, None, qp.norms())  # the first solve alone
    assert backend._forget(1) and not backend._forget(2)  # one retry, at the tighter eps_abs
    np.testing.assert_allclose(backend.solve(qp).x, exact, atol=1e-7)


@pytest.mark.parametrize("value", ["x", None, 1e-3])
def test_an_eps_abs_passed_through_to_a_solver_without_one_is_not_read_by_the_damping_check(value):
    """casadi:qpoases has no eps_abs: the setting goes to the plugin unchecked, and the
    damping checks of laws and stacks float()ed it (a raw ValueError for 'x', TypeError for
    None, issue 23). They read Backend.eps_abs, 0 there; the plugin names what it refuses."""
    from qpvfs.hierarchy import Level, get_stack
    from qpvfs.laws import get_law

    backend = get_backend("casadi:qpoases", eps_abs=value)
    assert backend.eps_abs == 0.0 and get_backend("proxsuite", eps_abs=1e-7).eps_abs == 1e-7
    J, e = np.eye(3, 6), np.ones(3)
    for run in (lambda: get_law("dls", "wls", backend, eta=1e-1).command(J, e),
                lambda: get_stack("classical", "hqp", backend, eta=1e-1)([Level(J, e)])):
        if value is None:  # casadi drops an option of None
            run()
        else:
            with pytest.raises(BackendError, match=r"backend 'casadi:qpoases' rejected its settings .*eps_abs"):
                run()
