"""The compiled QP path of the formulations (ProxsuiteBackend.solve_task, issue 11) against the
numpy reference path (Backend.solve on task_qp's QP): the same data, solve and verdict, so the
same x bit for bit along a sequence of calls, and the same error on a failure."""

from contextlib import nullcontext

import numpy as np
import pytest

from qpvfs.backends import get_backend
from qpvfs.backends.base import _built_stats
from qpvfs.backends.problem import unit_scales
from qpvfs.bench.solvers import _raw_us
from qpvfs.command import Context
from qpvfs.compiled import compiled, numpy_reference
from qpvfs.errors import ShapeError, SolverError
from qpvfs.formulations.qp import solve_task, task_qp
from qpvfs.kernels import qp as kernels
from qpvfs.laws import get_law
from qpvfs.task import Task, empty_task, row_task

pytestmark = pytest.mark.skipif(not compiled(), reason="QPVFS_KERNELS=numpy")


def tasks(rng, count=40):
    """(task, weight, target, A, b) of every kind solve_task takes: tall, wide and
    rank-deficient M, damped or not, with or without target and equality rows."""
    for i in range(count):
        n = (6, 7, 12)[i % 3]
        k = (8, 3, 0, 20)[i % 4]
        rank = min(k, n) - (i % 5 == 0 and min(k, n) > 1)
        M = rng.standard_normal((k, rank)) @ rng.standard_normal((rank, n)) if k else np.zeros((0, n))
        task = Task(M, rng.standard_normal(k))
        target = rng.standard_normal(n) if i % 2 else None
        weight = (1e-6, 1e-12, 1.0, 1e-4)[i % 4]
        if i % 3 == 1:
            A, _ = np.linalg.qr(rng.standard_normal((n, n)))
            A = A[: i % n + 1].copy()
            yield empty_task(n), 1.0, target, A, A @ rng.standard_normal(n)
        else:
            yield task, weight, target, None, None


@pytest.mark.parametrize("scale", [1e-160, 1e-9, 1.0, 2.0**15, 1e6, 1e151])
def test_the_data_kernel_builds_task_qps_qp_and_its_checks(scale):
    """task_data's P and q are the numpy reference task_qp's bit for bit; its statistics are the compiled data
    check's; it passes exactly the QPs that pass that check and need no scaling."""
    rng = np.random.default_rng(5)
    backend, verdicts = get_backend("proxsuite"), set()
    for task, weight, target, A, b in tasks(rng, 24):
        task = Task(scale * task.M, task.r, task.damping)
        with numpy_reference():
            qp = task_qp(task, weight, target, None, A, b)
        n = qp.n
        work = np.empty(n * n + n + 10)
        P, q, stats = kernels.workspace_parts(work, n)
        rows, rhs = (kernels.NO_ROWS, np.zeros(0)) if A is None else (A, b)
        passed = kernels.task_data(work, n, task.M, task.r, weight, np.zeros(0) if target is None else target,
                                   rows, rhs, backend._limits)
        np.testing.assert_array_equal(P, qp.P)
        np.testing.assert_array_equal(q, qp.q)
        reference = _built_stats(qp)
        if reference is not None:
            np.testing.assert_array_equal(stats, reference[2])
        assert passed == (reference is not None and unit_scales(qp, *reference[:2]) is None)
        verdicts.add(passed)
    assert True in verdicts and (False in verdicts or scale in (1e-9, 1.0))  # equality QPs pass at any scale


def test_the_compiled_products_are_the_references_bit_for_bit():
    """task_qp's P and q on the compiled path (task_products) and on the numpy reference are
    the same bits, on rows whose magnitudes span 16 decades (where any other summation order
    rounds differently), from no row to 40, one column included (where numpy's add.reduce
    would sum pairwise), with and without target; and P is exactly symmetric."""
    rng = np.random.default_rng(11)
    for _ in range(400):
        m, n = int(rng.integers(0, 41)), int(rng.integers(1, 13))
        M = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-8, 8, (m, 1))
        task = Task(M, rng.standard_normal(m) * 10.0 ** rng.uniform(-8, 8, m))
        weight, target = float(rng.choice([0.0, 1e-12, 1.0])), rng.standard_normal(n) if m % 2 else None
        fast = task_qp(task, weight, target)
        with numpy_reference():
            slow = task_qp(task, weight, target)
        assert np.array_equal(fast.P, slow.P) and np.array_equal(fast.q, slow.q)
        assert np.array_equal(fast.P, fast.P.T)
        np.testing.assert_allclose(slow.P, M.T @ M + weight * np.eye(n), rtol=1e-12, atol=1e-12 * np.abs(M).max(initial=0) ** 2)


def test_the_row_task_kernel_gives_numpys_arrays_bit_for_bit():
    """row_task on the compiled path (one kernel) and on the numpy reference: the same M and r,
    with h, binary rows, zero rows and magnitudes spanning 300 decades."""
    rng = np.random.default_rng(4)
    for _ in range(200):
        k, n = int(rng.integers(0, 12)), int(rng.integers(1, 9))
        J = rng.standard_normal((k, n)) * 10.0 ** rng.uniform(-150, 150, (k, 1))
        e = rng.standard_normal(k) * 10.0 ** rng.uniform(-150, 150, k)
        jac, err = rng.uniform(0, 1, k) * (rng.uniform(size=k) > 0.3), (rng.uniform(size=k) > 0.5).astype(float)
        gain, damping = float(rng.uniform(0.01, 2.0)), float(rng.choice([0.0, 1e-4]))
        fast = row_task(J, e, jac, err, gain, damping)
        with numpy_reference():
            slow = row_task(J, e, jac, err, gain, damping)
        assert fast.damping == slow.damping and fast.M.shape == slow.M.shape
        np.testing.assert_array_equal(fast.M, slow.M)
        np.testing.assert_array_equal(fast.r, slow.r)
        assert np.array_equal(np.signbit(fast.r), np.signbit(slow.r))


def test_solve_task_equals_the_reference_bit_for_bit():
    """Each call on the compiled path gives the reference's x exactly (the objects of both
    backends see the same history); the compiled path did solve (it did not decline)."""
    rng = np.random.default_rng(0)
    fast, slow = get_backend("proxsuite"), get_backend("proxsuite")
    compiled = 0
    for task, weight, target, A, b in tasks(rng):
        for _ in range(2):  # the first call of a shape creates its object (reference path)
            task = Task(task.M, task.r + 0.01 * rng.standard_normal(task.r.shape), task.damping)
            before = fast.task_solve_us
            fast.task_solve_us = -1.0
            x = solve_task(fast, task, weight, target, None, A, b, fast=True)
            compiled += fast.task_solve_us >= 0.0
            fast.task_solve_us = before
            with numpy_reference():
                expected = slow.solve(task_qp(task, weight, target, None, A, b), built=True).x
            np.testing.assert_array_equal(x, expected)
    assert compiled >= 30


@pytest.mark.parametrize("name, formulation, params", [
    ("classical", "wls", {}), ("classical", "hqp", {}), ("dls", "hqp", {"eta": 1e-2}),
    ("continuous", "wls", {}), ("continuous", "hqp", {}), ("large_projection", "hqp", {}),
    ("classical", "wls", {"gain_schedule": "norm"}), ("approx_jacobian", "wls", {}), ("approx_error", "hqp", {}),
    ("dls", "wls", {"eta": 1e-2}), ("norm", "wls", {}),
    ("joint_limits", "wls", {"q_min": -np.ones(7), "q_max": np.ones(7), "qdot_max": np.full(7, 0.3)}),
])
def test_laws_equal_the_reference_bit_for_bit(name, formulation, params):
    """A servo-like sequence (J, e, h, g changing) gives the reference's command exactly:
    qdot and its secondary part, with and without g, rank-deficient J included; an undamped
    hqp to 1e-12 of 1 + ||qdot||, its null space N being the kernels' factorisation (a
    rotation of the reference's SVD basis, the same projector: tests/test_hqp_reduced.py)."""
    rng = np.random.default_rng(1)
    fast = get_law(name, formulation, "proxsuite", **params)
    with numpy_reference():
        slow = get_law(name, formulation, "proxsuite", **params)
    assert fast.formulation.fast and not slow.formulation.fast
    J = rng.standard_normal((8, 6)) @ rng.standard_normal((6, 7))
    e, g = rng.standard_normal(8), rng.standard_normal(7)
    context = Context(s=rng.uniform(-0.3, 0.3, 8), q=np.zeros(7))
    for i in range(60):
        h = np.ones(8)
        h[: i % 3] = rng.uniform(0.1, 0.9, i % 3)
        Ji, ei, gi = J + 0.01 * np.sin(0.1 * i), 0.97**i * e, None if i % 2 else g
        a = fast.command(Ji, ei, h, gi, context=context)
        b = slow.command(Ji, ei, h, gi, context=context)
        if formulation == "hqp" and name != "dls":
            tol = 1e-12 * (1.0 + np.linalg.norm(b.qdot))
            np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=tol)
            np.testing.assert_allclose(a.secondary, b.secondary, rtol=0, atol=tol)
        else:
            np.testing.assert_array_equal(a.qdot, b.qdot)
            np.testing.assert_array_equal(a.secondary, b.secondary)
        if gi is None:
            assert not a.secondary.any()


def test_a_failure_is_the_references_error():
    """An infeasible equality QP on a kept object: the compiled path's solve fails, the
    reference names it and runs its retries, and the error is the reference's, word for word."""
    rng = np.random.default_rng(2)
    n, a = 6, rng.standard_normal(6)
    feasible = (np.vstack([a, rng.standard_normal(6)]), np.array([1.0, 0.0]))
    infeasible = (np.vstack([a, a]), np.array([1.0, 2.0]))
    errors = []
    for fast in (True, False):
        backend = get_backend("proxsuite")
        solve_task(backend, empty_task(n), 1.0, None, None, *feasible, fast=fast)  # kept object
        with pytest.raises(SolverError, match=r"failed on a QP with n=6, 2 equalities") as error:
            solve_task(backend, empty_task(n), 1.0, None, None, *infeasible, fast=fast)
        errors.append(str(error.value))
        np.testing.assert_array_equal(error.value.problem.A, infeasible[0])
        assert not backend._objects and backend._ran is None  # dropped by the retries
    assert errors[0] == errors[1]


def test_a_result_the_kernel_does_not_pass_goes_to_the_reference(monkeypatch):
    """Where the compiled verification declines, the reference verifies that very solve
    (no second solve): the same x as the reference path."""
    rng = np.random.default_rng(3)
    M, r = rng.standard_normal((8, 6)), rng.standard_normal(8)
    fast, slow = get_backend("proxsuite"), get_backend("proxsuite")
    for backend in (fast, slow):
        backend.solve(task_qp(Task(M, r), 1e-6, None), built=True)
    monkeypatch.setattr(kernels, "task_verified", lambda *args: False)
    r = r + 0.1
    x = fast.solve_task(M, r, 1e-6, None)
    with numpy_reference():
        np.testing.assert_array_equal(x, slow.solve(task_qp(Task(M, r), 1e-6, None), built=True).x)
    assert fast._ran is None


def test_declines_where_the_reference_must_decide():
    """No object of the shape yet, or a QP to scale (||P|| beyond 2^15): None, no solve."""
    backend = get_backend("proxsuite")
    M, r = np.eye(3), np.ones(3)
    assert backend.solve_task(M, r, 1e-6, None) is None and not backend._objects
    backend.solve(task_qp(Task(M, r), 1e-6, None), built=True)
    assert backend.solve_task(1e3 * M, r, 1e-6, None) is None
    np.testing.assert_allclose(backend.solve_task(M, r, 1e-6, None), r / (1 + 1e-6), rtol=1e-12)


def test_the_bench_counts_the_compiled_paths_solves():
    """qpvfs bench's raw solver time includes the solves of the compiled path (it was 0)."""
    law = get_law("classical", "wls", "proxsuite")
    rng = np.random.default_rng(4)
    J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
    law.command_unchecked(J, e, np.ones(8), None)
    raw = _raw_us(lambda: law.command_unchecked(J, e, np.ones(8), None), law.formulation.backend, calls=8)
    assert 0.0 < raw < 1e4
    assert "solve_task" not in vars(law.formulation.backend)  # the instrumentation removed


def test_a_zero_hessian_goes_to_the_reference():
    """A zero P (hqp's level 1 with ridge = 0 on a zero task): the data kernel's common-case
    test must not divide by ||P|| (it raised ZeroDivisionError); the reference decides."""
    backend = get_backend("proxsuite")
    backend.solve(task_qp(Task(np.eye(3), np.ones(3)), 1.0, None), built=True)  # a kept object
    assert backend.solve_task(np.zeros((2, 3)), np.zeros(2), 0.0, None) is None



@pytest.mark.parametrize("kernels", [True, False])
def test_tasks_of_inconsistent_shapes_are_refused_before_any_kernel_reads_them(kernels):
    """The kernels index M, r, e and the row weights as given: a Task whose r has not M's
    rows, or a row_task whose e or row weights have not J's, is a ShapeError naming them
    (the kernels would read or write past the arrays), on both paths."""
    J, ok = np.ones((4, 3)), np.ones(4)
    with (nullcontext() if kernels else numpy_reference()):
        with pytest.raises(ShapeError, match=r"Task: M must be \(m, n\) and r \(m,\); got shapes \(4, 3\) and \(3,\)"):
            Task(J, np.ones(3))
        with pytest.raises(ShapeError, match=r"Task: M must be .*got shapes \(4,\) and \(4,\)"):
            Task(ok, ok)
        for e, jac, err in ((np.ones(5), ok, ok), (ok, np.ones(3), ok), (ok, ok, np.ones(1))):
            with pytest.raises(ShapeError, match=r"row_task: e, jac_rows and err_rows must have J's 4 rows; got shapes "
                                                 rf"\({e.size},\), \({jac.size},\) and \({err.size},\)"):
                row_task(J, e, jac, err, 0.5)
