"""hqp's reduced cascade (qdot = qdot_1 + N z) and the null-space kernel that factors M."""

import contextlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fuzz_settings, generators
from test_backends import backend_params

from qpvfs.backends import QP, get_backend
from qpvfs.backends.problem import MAX_QP_MAGNITUDE
from qpvfs.compiled import compiled, numpy_reference
from qpvfs.errors import SolverError
from qpvfs.formulations import hqp
from qpvfs.formulations.hqp import Hqp, held_rows, row_space
from qpvfs.formulations.qp import solve_task
from qpvfs.kernels import linalg
from qpvfs.laws import get_law
from qpvfs.task import Task, empty_task

EPS = float(np.finfo(float).eps)
PATHS = [pytest.param(False, id="kernels"), pytest.param(True, id="reference")]
EXACT = ["qpsolvers:quadprog", "qpsolvers:daqp"]


def path(reference: bool):
    return numpy_reference() if reference else contextlib.nullcontext()


def reference(A: np.ndarray, rtol: float) -> tuple[int, np.ndarray]:
    """The reference's rank and N^T: numpy's full SVD."""
    _, s, vt = np.linalg.svd(A)
    rank = int(np.count_nonzero(s > rtol * s[0])) if s[0] > 0.0 else 0
    return rank, vt[rank:]


def kernel(A: np.ndarray, rtol: float | None = None) -> tuple[int, np.ndarray, float]:
    rtol = max(A.shape) * EPS if rtol is None else rtol
    Nt = np.full((A.shape[1],) * 2, np.nan)
    rank, kappa = linalg.null_space_into(A, rtol, Nt)
    return rank, Nt[rank:], kappa


def product(rng, k: int, n: int, rank: int) -> np.ndarray:
    """A (k, n) matrix of rank ``rank``: (k x rank)(rank x n)."""
    return rng.standard_normal((k, rank)) @ rng.standard_normal((rank, n))


def spectrum(rng, k: int, n: int, s: np.ndarray) -> np.ndarray:
    """U diag(s) V^T, U and V with random orthonormal columns."""
    U = np.linalg.qr(rng.standard_normal((k, s.size)))[0]
    V = np.linalg.qr(rng.standard_normal((n, s.size)))[0]
    return (U * s) @ V.T


def conditioned(rng, k: int, n: int, rank: int) -> np.ndarray:
    """Rank ``rank``, singular values in [0.5, 2]: a level 1 solved to ProxQP's tolerance."""
    return spectrum(rng, k, n, rng.uniform(0.5, 2.0, rank))


def closed(M: np.ndarray, r: np.ndarray, g: np.ndarray) -> np.ndarray:
    """M^+ r + (I - M^+ M) g."""
    P = np.linalg.pinv(M)
    return P @ r + (np.eye(M.shape[1]) - P @ M) @ g


def scaled_rows(A: np.ndarray, rng, scale: float) -> np.ndarray:
    A = A.copy()
    A[rng.random(A.shape[0]) < 0.4] *= scale
    return A


# --- the kernel against the reference ---------------------------------------------------

CASES = {  # name: (rng -> A); the path each takes in null_space_into's docstring
    "tall 8x6 (QR)": lambda rng: rng.standard_normal((8, 6)),
    "wide 3x7 (QR)": lambda rng: rng.standard_normal((3, 7)),
    "one row 1x6 (QR)": lambda rng: rng.standard_normal((1, 6)),
    "8x7 of rank 6 (trailing QR)": lambda rng: product(rng, 8, 7, 6),
    "8x7 of rank 4 (trailing QR)": lambda rng: product(rng, 8, 7, 4),
    "wide 4x7 of rank 2 (trailing QR)": lambda rng: product(rng, 4, 7, 2),
    "leading columns dependent (Jacobi)": lambda rng: product(rng, 8, 7, 6)[:, [0, 0, 1, 2, 3, 4, 5]],
    "zero rows": lambda rng: scaled_rows(rng.standard_normal((8, 6)), rng, 0.0),
    "1e-200 rows": lambda rng: scaled_rows(rng.standard_normal((8, 7)), rng, 1e-200),
    "1e-200 rows, wide": lambda rng: scaled_rows(rng.standard_normal((4, 7)), rng, 1e-200),
    "a zero matrix": lambda rng: np.zeros((5, 6)),
    "kappa 1e5 (gesdd)": lambda rng: spectrum(rng, 8, 6, np.logspace(0.0, -5.0, 6)),
    "8x7 rank 6 at 1e-150 (unit scale)": lambda rng: 1e-150 * product(rng, 8, 7, 6),
    "1e100 rows next to rows of 1 (unit scale)": lambda rng: scaled_rows(product(rng, 3, 7, 3), rng, 1e100),
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_kernel_takes_the_reference_rank_and_null_space(name):
    """null_space_into: the reference's rank; an orthonormal N (its rows exactly so, to
    1e-14) orthogonal to A's rows; the projector N N^T of the reference to 1e-12 (the bases
    may differ by a rotation within the null space)."""
    rng = np.random.default_rng(len(name))
    for _ in range(20):
        A = CASES[name](rng)
        rtol = max(A.shape) * EPS
        rank, Nt, kappa = kernel(A)
        ref_rank, ref_Nt = reference(A, rtol)
        assert rank == ref_rank
        np.testing.assert_allclose(Nt @ Nt.T, np.eye(Nt.shape[0]), rtol=0, atol=1e-14)
        np.testing.assert_allclose(Nt.T @ Nt, ref_Nt.T @ ref_Nt, rtol=0, atol=1e-12)
        assert np.abs(A @ Nt.T).max(initial=0.0) <= 1e-12 * np.abs(A).max()
        assert kappa >= 1.0 - 1e-15  # a bound on sigma_max / sigma_r


def test_the_arms_rank_deficient_task_takes_the_trailing_qr():
    """An 8x7 task of rank 6 (an arm's L cJc) is certified by its QR alone: the full-rank
    test fails, the trailing block R[6, 6] is at the rounding level, R11 is well
    conditioned (the Jacobi SVD's 5 sweeps are not needed: 2 us instead of 6)."""
    rng = np.random.default_rng(7)
    A = product(rng, 8, 7, 6)
    T, tau, Y = np.empty((7, 8)), np.empty(7), np.zeros((7, 8))
    linalg._householder(A, np.arange(8), 8, T, tau)
    assert not linalg._r_inverse(T, 7, 8 * EPS, Y)
    Y[:, :] = 0.0
    rank, kappa = linalg._trailing_cut(T, 7, 8 * EPS, EPS, Y)
    s = np.linalg.svd(A, compute_uv=False)
    assert rank == 6 and s[0] / s[5] <= kappa <= linalg.KAPPA_QR


def test_where_the_kernel_cannot_certify_it_is_the_reference():
    """A singular value in the uncertain band (kappa 1e5): gesdd's own factors, bit for bit."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        A = CASES["kappa 1e5 (gesdd)"](rng)
        rank, Nt, _ = kernel(A)
        ref_rank, ref_Nt = reference(A, max(A.shape) * EPS)
        assert rank == ref_rank and np.array_equal(Nt, ref_Nt)


def test_a_singular_value_near_the_cut_takes_the_reference_decision():
    """sigma_7 = rtol sigma_max (1 -+ 1e-3): each side of the cut, the reference's rank."""
    rng = np.random.default_rng(5)
    for factor in (1 - 1e-3, 1 + 1e-3, 0.5, 2.0):
        A = spectrum(rng, 8, 7, np.array([1.0, 0.9, 0.8, 0.7, 0.6, 0.5, factor * 8 * EPS]))
        assert kernel(A)[0] == reference(A, 8 * EPS)[0]


def test_row_space_on_the_reference_path_is_numpys_svd():
    rng = np.random.default_rng(2)
    A = product(rng, 8, 7, 6)
    split = row_space(A, 8 * EPS, kernels=False)
    rank, Nt = reference(A, 8 * EPS)
    assert split.rank == rank == 6 and np.array_equal(split.nt, Nt)
    assert row_space(np.zeros((0, 4)), 1e-15).rank == 0


@pytest.mark.fuzz
@fuzz_settings
@given(generators(), st.integers(1, 9), st.integers(1, 8), st.integers(0, 8),
       st.sampled_from([1.0, 0.0, 1e-200, 1e-8, 1e100]), st.sampled_from([None, 1e-10, 1e-3]))
def test_fuzz_the_kernel_against_the_reference(rng, k, n, rank, scale, rtol):
    """Any shape, rank, row scale and rtol: the reference's rank, and its projector to
    (64 + 8 kappa) eps (the kernels' documented agreement)."""
    A = scaled_rows(product(rng, k, n, min(rank, k, n)), rng, scale)
    rtol = max(k, n) * EPS if rtol is None else rtol
    got, Nt, kappa = kernel(A, rtol)
    want, ref_Nt = reference(A, rtol)
    assert got == want
    assert np.abs(Nt.T @ Nt - ref_Nt.T @ ref_Nt).max(initial=0.0) <= (64 + 8 * kappa) * EPS


# --- the reduced cascade ----------------------------------------------------------------

def equality_cascade(backend, task: Task, g, hard, ridge: float = 1e-12):
    """The previous level 2: min ||qdot - g||^2 s.t. V_r qdot = V_r qdot_1 and ``hard``."""
    M = task.M
    _, s, vt = np.linalg.svd(M)
    Vr = vt[: np.count_nonzero(s > max(M.shape) * EPS * s[0])]
    first = solve_task(backend, task, ridge, None, hard)
    return solve_task(backend, empty_task(M.shape[1]), 1.0, g, hard, Vr, Vr @ first)


def boxed(rng, M, r, rows: int = 5):
    """Hard rows l <= C qdot <= u around the task's least-squares solution (feasible), narrow
    enough that the cascade's unconstrained answer leaves some."""
    C = rng.standard_normal((rows, M.shape[1]))
    centre = C @ np.linalg.pinv(M) @ r
    return C, centre - rng.uniform(0.05, 1.0, rows), centre + rng.uniform(0.05, 1.0, rows)


SHAPES = [(8, 7, 6), (4, 7, 4), (8, 7, 5), (3, 6, 2)]  # (k, n, rank): 1 to 4 directions left


@pytest.mark.parametrize("reference", PATHS)
@pytest.mark.parametrize("backend", backend_params(["numpy", "proxsuite", "qpsolvers:quadprog"]))
def test_the_reduced_cascade_is_the_closed_form(backend, reference):
    """Without hard rows: M^+ r + (I - M^+ M) g, and M^+ r without g, to 1e-9 relative
    (ProxQP's tolerance on a level 1 of singular values in [0.5, 2]; daqp solves level 1's
    Hessian M^T M + 1e-12 I, of condition 4e12, to 5e-7 only)."""
    rng = np.random.default_rng(11)
    with path(reference):
        formulation = Hqp(get_backend(backend))
        for t in range(24):
            k, n, rank = SHAPES[t % 4]
            M, r, g = conditioned(rng, k, n, rank), rng.standard_normal(k), rng.standard_normal(n)
            for with_g in (g, None):
                want = closed(M, r, np.zeros(n) if with_g is None else g)
                got = formulation.solve(Task(M, r), with_g)
                assert np.linalg.norm(got - want) <= 1e-9 * np.linalg.norm(want)


@pytest.mark.parametrize("backend", EXACT)
def test_the_reduced_cascade_is_the_equality_constrained_one_within_hard_rows(backend):
    """Within hard rows, on random feasible problems with rows active at the answer (more
    than 200 of the 500), on the exact solvers: the equality-constrained cascade's qdot to
    1e-9 of 1 + ||qdot||, the rows held to 1e-9."""
    rng = np.random.default_rng(5)
    active = 0
    reduced, equality = get_backend(backend), get_backend(backend)
    for t in range(100):
        k, n, rank = SHAPES[t % 4]
        M, r, g = product(rng, k, n, rank), rng.standard_normal(k), 2.0 * rng.standard_normal(n)
        C, l, u = hard = boxed(rng, M, r)
        got = Hqp(reduced).solve(Task(M, r), g, hard)
        want = equality_cascade(equality, Task(M, r), g, hard)
        assert np.linalg.norm(got - want) <= 1e-9 * (1.0 + np.linalg.norm(want))
        Cx = C @ got
        assert np.all(Cx >= l - 1e-9) and np.all(Cx <= u + 1e-9)
        active += np.count_nonzero((np.abs(Cx - l) < 1e-7) | (np.abs(Cx - u) < 1e-7))
    assert active > 200


def test_on_proxsuite_the_reduced_cascade_is_as_accurate_as_the_equality_constrained_one():
    """Against quadprog's cascade on 200 such problems: median 1e-10 for both (relative to
    1 + ||qdot||), and no answer off by 1e-5 (measured on 800: 4 reduced and 6 equality
    answers beyond 1e-6, at most 6.5e-6: ProxQP stops at degenerate vertices with some
    complementarity slack, which the verification's duality-gap tolerance admits)."""
    rng = np.random.default_rng(1)
    reduced, equality, exact = get_backend("proxsuite"), get_backend("proxsuite"), get_backend("qpsolvers:quadprog")
    errors = []
    for t in range(200):
        k, n, rank = SHAPES[t % 4]
        M, r, g = product(rng, k, n, rank), rng.standard_normal(k), 2.0 * rng.standard_normal(n)
        hard = boxed(rng, M, r)
        want = Hqp(exact).solve(Task(M, r), g, hard)
        got = (Hqp(reduced).solve(Task(M, r), g, hard), equality_cascade(equality, Task(M, r), g, hard))
        errors.append([np.linalg.norm(x - want) / (1.0 + np.linalg.norm(want)) for x in got])
    errors = np.array(errors)
    assert np.median(errors[:, 0]) <= 1e-9 and np.median(errors[:, 1]) <= 1e-9
    assert errors.max() <= 1e-5


@pytest.mark.parametrize("backend", backend_params(["proxsuite", *EXACT]))
def test_level_2_holds_level_1_exactly(backend, monkeypatch):
    """V_r qdot = V_r qdot_1 to 1e-12 (it was the backend's primal tolerance, ~1e-9 on
    ProxQP), hard rows active or not."""
    levels = []
    solve = hqp.solve_task
    monkeypatch.setattr(hqp, "solve_task", lambda *a, **k: levels.append(solve(*a, **k)) or levels[-1])
    formulation = Hqp(get_backend(backend))
    rng = np.random.default_rng(17)
    for t in range(40):
        k, n, rank = SHAPES[t % 4]
        M, r, g = product(rng, k, n, rank), rng.standard_normal(k), 2.0 * rng.standard_normal(n)
        levels.clear()
        qdot = formulation.solve(Task(M, r), g, boxed(rng, M, r) if t % 2 else None)
        _, _, vt = np.linalg.svd(M)
        Vr = vt[:rank]
        assert np.linalg.norm(Vr @ (qdot - levels[0])) <= 1e-12 * (1.0 + np.linalg.norm(qdot))


@pytest.mark.parametrize("backend", backend_params(["proxsuite", *EXACT]))
def test_a_level_1_outside_a_row_by_its_tolerance_leaves_level_2_feasible(backend, monkeypatch):
    """Level 1 holds hard rows to the backend's primal tolerance only: here it returns
    qdot_1 = (1 + 1e-10, -1e-10) at the corner of x_1 >= 0 and x_0 + x_1 <= 1, outside the
    first by 1e-10. In z (qdot = qdot_1 + N z, N = e_1) the rows ask z >= 1e-10 and z <= 0:
    infeasible, and quadprog says so (the iterative solvers accept it within their
    tolerance); widened to contain qdot_1 they hold qdot at the corner, within the
    tolerance level 1 had (and level 2's)."""
    M, r, g = np.array([[1.0, 0.0]]), np.array([1.0]), np.array([0.0, 5.0])
    C, l, u = np.array([[0.0, 1.0], [1.0, 1.0]]), np.array([0.0, -np.inf]), np.array([np.inf, 1.0])
    first = np.array([1.0 + 1e-10, -1e-10])
    solve = hqp.solve_task

    def level_1_outside(backend, task, *args, **kwargs):  # level 1 returns first
        return first.copy() if task.M.shape[0] else solve(backend, task, *args, **kwargs)

    monkeypatch.setattr(hqp, "solve_task", level_1_outside)
    qdot = Hqp(get_backend(backend)).solve(Task(M, r), g, (C, l, u))
    np.testing.assert_allclose(qdot, [1.0, 0.0], rtol=0, atol=1e-9)
    tol = 1e-13 if backend in EXACT else 1e-9  # the rows' rounding margin; ProxQP's eps_abs
    assert C[0] @ qdot >= -1e-10 - tol and C[1] @ qdot <= 1.0 + tol
    if backend == "qpsolvers:quadprog":  # the rows in z, not widened: no solution
        CN = C[:, 1:]
        with pytest.raises(SolverError):
            get_backend(backend).solve(QP(np.eye(1), np.zeros(1), None, None, CN, l - C @ first, u - C @ first))


@pytest.mark.parametrize("backend, tol", [("proxsuite", 1e-8), ("qpsolvers:quadprog", 1e-9)])
def test_a_hard_row_in_the_row_space_is_left_to_level_1(backend, tol):
    """A hard row c = w^T M lies in M's row space: level 1 fixed c qdot, active here at
    its bound. In y its row c N is rounding (~1e-16) with a bound of rounding sign: held,
    it would cut y's space in half along that random direction (the answer 0.9 to 5 off);
    dropped, the cascade is the closed form."""
    rng = np.random.default_rng(1)
    formulation = Hqp(get_backend(backend))
    for _ in range(20):
        M, r, g = product(rng, 8, 7, 6), rng.standard_normal(8), rng.standard_normal(7)
        c = rng.standard_normal(8) @ M
        C = np.vstack([c, rng.standard_normal(7)])
        hard = C, np.array([c @ closed(M, r, np.zeros(7)), -np.inf]), np.full(2, np.inf)
        want = closed(M, r, g)
        assert np.linalg.norm(formulation.solve(Task(M, r), g, hard) - want) <= tol * np.linalg.norm(want)


@pytest.mark.parametrize("reference", PATHS)
def test_a_hard_row_of_zero_reach_is_dropped(reference):
    """M's last column is zero: N = e_7 (exactly, on the kernels), and a joint row on q_0
    has C N = 0: no row of y is left, level 2 is qdot_free (the QP layer would take a zero
    row, but its row norms' minimum 0 sends unit_scales to the scaled branch)."""
    rng = np.random.default_rng(4)
    M = rng.standard_normal((8, 7))
    M[:, 6] = 0.0
    r, g = rng.standard_normal(8), rng.standard_normal(7)
    with path(reference):
        split = row_space(M, 8 * EPS, not reference)
        assert split.rank == 6 and np.abs(split.nt[0, :6]).max() <= (0.0 if not reference else 1e-15)
        first = np.linalg.pinv(M) @ r
        C = np.eye(7)[:1]
        hard = C, C @ first, np.full(1, np.inf)  # active at qdot_1
        assert held_rows(hard, split.nt, first, first + 1.0, 7 * EPS) is None
        qdot = Hqp(get_backend("qpsolvers:quadprog")).solve(Task(M, r), g, hard)
    np.testing.assert_allclose(qdot, closed(M, r, g), rtol=0, atol=1e-9)


def test_held_rows_judge_each_row_at_unit_scale():
    """A reach of 1e-8 of the row is kept, one of rounding dropped, at any row scale (1e-200
    included: the norms are taken on rows scaled by powers of two)."""
    nt = np.array([[0.0, 0.0, 1.0]])
    first = free = np.zeros(3)
    for scale in (1.0, 1e-200, 1e100):
        C = scale * np.array([[1.0, 2.0, 1e-8], [1.0, 2.0, 1e-17], [0.0, 0.0, 0.0]])
        held = held_rows((C, -np.ones(3), np.ones(3)), nt, first, free, 8 * EPS)
        assert held[0].shape == (1, 1) and held[0][0, 0] == C[0, 2]


def test_held_rows_widen_to_qdot_1_and_stay_within_the_qp_range():
    """Bounds widened to contain qdot_1 (and by the products' rounding, 4 n eps |C| |x|),
    relative to qdot_free; a bound shifted beyond +-MAX_QP_MAGNITUDE is clamped (the QP's
    data check would refuse it), infinite ones stay."""
    nt = np.array([[0.0, 1.0]])
    C = np.array([[1.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    first, free = np.array([1e149, 0.0]), np.array([1e149, 2.0])
    l, u = np.array([-1e150, 0.5, -np.inf]), np.array([1e150, np.inf, -0.5])
    _, lo, hi = held_rows((C, l, u), nt, first, free, 8 * EPS)
    slack = 8 * EPS * np.abs(C) @ (np.abs(first) + np.abs(free))
    np.testing.assert_array_equal(lo, [-MAX_QP_MAGNITUDE, -2.0 - slack[1], -np.inf])
    np.testing.assert_array_equal(hi, [1e150 - 1e149 + slack[0], np.inf, -2.0 + slack[2]])
    assert np.all(lo < C @ (first - free)) and np.all(C @ (first - free) < hi)


@pytest.mark.parametrize("reference", PATHS)
def test_split_and_projector(reference):
    """projector = N N^T = I - V_r^T V_r; split's parts sum to the cascade with g, its
    secondary the projector applied to g; rank 0: I and g exactly; rank n: zeros."""
    rng = np.random.default_rng(8)
    with path(reference):
        formulation = Hqp(get_backend("proxsuite"))
        for k, n, rank in [*SHAPES, (8, 6, 6), (2, 7, 2)]:
            M, r, g = product(rng, k, n, rank), rng.standard_normal(k), rng.standard_normal(n)
            task = Task(M, r)
            P = formulation.projector(task)
            _, _, vt = np.linalg.svd(M)
            np.testing.assert_allclose(P, np.eye(n) - vt[:rank].T @ vt[:rank], rtol=0, atol=1e-12)
            main, secondary = formulation.split(task, g)
            np.testing.assert_allclose(secondary, P @ g, rtol=0, atol=1e-12)
            np.testing.assert_allclose(main + secondary, formulation.solve(task, g), rtol=0, atol=1e-12)
        zero = Task(np.zeros((3, 5)), np.zeros(3))
        g = rng.standard_normal(5)
        assert np.array_equal(formulation.projector(zero), np.eye(5))
        assert np.array_equal(formulation.split(zero, g)[1], g)
        full = Task(rng.standard_normal((8, 6)), rng.standard_normal(8))
        assert not formulation.projector(full).any() and not formulation.split(full, rng.standard_normal(6))[1].any()


@pytest.mark.skipif(not compiled(), reason="QPVFS_KERNELS=numpy: no kernels to compare with")
@pytest.mark.parametrize("backend", backend_params(["proxsuite", "qpsolvers:quadprog"]))
def test_the_kernels_and_the_reference_give_the_same_commands(backend):
    """The law's command on the kernels and on QPVFS_KERNELS=numpy, to 1e-12 of 1 + ||qdot||:
    the same level 1, N differing by a rotation (within hard rows on the exact solver).
    Each law keeps the choice it was built with."""
    rng = np.random.default_rng(21)
    laws = {}
    for reference in (False, True):
        with path(reference):
            laws[reference] = get_law("classical", "hqp", backend)
    assert laws[False].formulation.kernels and not laws[True].formulation.kernels
    for t in range(20):
        k, n, rank = SHAPES[t % 4]
        J, e, g = product(rng, k, n, rank), rng.standard_normal(k), rng.standard_normal(n)
        fast, ref = (laws[reference].command(J, e, None, g) for reference in (False, True))
        for a, b in ((fast.qdot, ref.qdot), (fast.secondary, ref.secondary), (fast.projector, ref.projector)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * (1.0 + np.linalg.norm(ref.qdot)))
        if backend in EXACT:
            M = -J  # a task of the law's shape within hard rows
            hard = boxed(rng, M, e)
            fast = laws[False].formulation.solve(Task(M, e), g, hard)
            ref = laws[True].formulation.solve(Task(M, e), g, hard)
            np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-12 * (1.0 + np.linalg.norm(ref)))


@pytest.mark.parametrize("backend, tol", [("proxsuite", 1e-8), ("qpsolvers:quadprog", 1e-12)])
def test_a_level_2_blocked_by_a_speed_box_is_verified(backend, tol, monkeypatch):
    """|qdot_i| <= 0.1 binding far beyond (the task asks 10x more): level 1 ends at a box
    corner and the rows block level 2, whose correction is then ~0 in z = N^T (qdot -
    qdot_1). Posed in z, the verification's primal tolerance (relative to ||C|| ||z|| and
    bounds of rounding size) fell below quadprog's rounding ("row 3 of C x is -3.70205e-16,
    outside [-3.60822e-16, 0.2]"); in y, the bounds carry the rows' scale. The box holds to
    level 1's own excess (quadprog: up to 1.9e-9, its Hessian M^T M + 1e-12 I being of
    condition 1e12) plus ``tol`` (10 eps_abs on ProxQP; quadprog: the rounding margin of
    the rows in y, 4 n eps |C| (|qdot_1| + |qdot_free|), up to 1.1e-13 here). At the blocking vertex more rows
    than directions meet: without the rounding margin of the rows in y, quadprog read 5 of
    these 40 as infeasible; the equality-constrained cascade has no solution in about half (V_r
    qdot = V_r qdot_1 and a box that qdot_1 leaves by its rounding): SolverErrors on
    feasible problems."""
    levels = []
    solve = hqp.solve_task
    monkeypatch.setattr(hqp, "solve_task", lambda *a, **k: levels.append(solve(*a, **k)) or levels[-1])
    rng = np.random.default_rng(12)
    formulation, failed = Hqp(get_backend(backend)), 0
    for t in range(40):
        k, n, rank = SHAPES[t % 4]
        M, r, g = product(rng, k, n, rank), 10.0 * rng.standard_normal(k), 10.0 * rng.standard_normal(n)
        hard = np.eye(n), np.full(n, -0.1), np.full(n, 0.1)
        levels.clear()
        qdot = formulation.solve(Task(M, r), g, hard)
        assert np.abs(qdot).max() <= 0.1 + max(np.abs(levels[0]).max() - 0.1, 0.0) + tol
        try:
            equality_cascade(get_backend(backend), Task(M, r), g, hard)
        except SolverError:
            failed += 1
    assert (failed >= 10) == (backend == "qpsolvers:quadprog")  # 21 to 25 of 40, by the QP data's rounding


@pytest.mark.parametrize("rank", [0, 1, 4, 6])
def test_the_kernels_split_is_the_references_at_every_rank(rank):
    """Hqp.split on the kernels (level 1, then one kernel for the row space and both parts)
    against the numpy reference's (row space, then the parts): the same parts to 1e-12, at
    rank 0 (no row: (0, g) exactly), rank n (nothing left to g) and between; the row space
    the kernel kept gives the reference's projector."""
    rng = np.random.default_rng(20 + rank)
    M = rng.standard_normal((8, rank)) @ rng.standard_normal((rank, 6)) if rank else np.zeros((8, 6))
    task, g = Task(M, rng.standard_normal(8)), rng.standard_normal(6)
    fast = Hqp(get_backend("proxsuite"))
    with numpy_reference():
        slow = Hqp(get_backend("proxsuite"))
    for _ in range(2):  # the second call on the kept objects (the compiled QP path)
        parts, expected = fast.split(Task(M, task.r), g), slow.split(Task(M, task.r), g)
        for a, b in zip(parts, expected):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * (1.0 + np.abs(b).max()))
    if rank == 0:
        assert not parts[0].any() and np.array_equal(parts[1], g)
    if rank == 6:
        assert not parts[1].any()
    split = Task(M, task.r)
    fast.split(split, g)
    np.testing.assert_allclose(fast.projector(split), slow.projector(Task(M, task.r)), rtol=0, atol=1e-12)
