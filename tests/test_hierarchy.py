"""qpvfs.hierarchy: stacks of tasks, their methods and formulations (issue 14)."""

import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import null_space
from test_backends import ALL, backend_params
from test_formulations import HQP_TOL, WLS_TOL

from qpvfs.classify import CONTINUITY_THRESHOLD, SWEEP, max_rate
from qpvfs.command import Context
from qpvfs.constraints import JointLimits, Visibility
from qpvfs.errors import BufferTooLargeError, DomainError, ShapeError, SolverError, UnknownNameError
from qpvfs.hierarchy import METHODS, Level, get_stack, valid_pairs
from qpvfs.laws import get_law

N = 7
RECURSIVE = ["classical", "continuous", "intermediate"]


def lexicographic(levels, g, gain=0.5):
    """The lexicographic least-squares solution, independently: each level's least-squares
    problem min-norm on the null-space basis left by the levels above, then the point of the
    final affine set nearest to g; returns (main, secondary)."""
    x, basis = np.zeros(N), np.eye(N)
    for level in levels:
        w = level.activation * level.h
        A, b = w[:, None] * level.J @ basis, w * (-gain * level.e - level.J @ x)
        x = x + basis @ np.linalg.lstsq(A, b, rcond=None)[0]
        basis = basis @ null_space(A) if basis.shape[1] else basis
    main = x - basis @ (basis.T @ x)
    return main, basis @ (basis.T @ g)


def random_stack(rng, depth, binary=True, total=N, n=N):
    """``depth`` levels of random rows (total at most ``total``), binary or fractional h."""
    sizes = rng.multinomial(total - depth, np.ones(depth) / depth) + 1
    levels = []
    for k in sizes:
        h = rng.integers(0, 2, k).astype(float) if binary else rng.choice([0.0, 1.0, 0.3, 0.8], k)
        a = float(rng.integers(0, 2)) if binary else float(rng.choice([1.0, 0.6]))
        levels.append(Level(rng.standard_normal((k, n)), rng.standard_normal(k), h, activation=a))
    return levels


def rel(a, b):
    return np.abs(a - b).max() / (1.0 + np.abs(b).max())


# --- binary activations: every recursive method is the lexicographic solution -------------

@pytest.mark.parametrize("depth", [1, 2, 3, 4])
def test_binary_continuous_equals_classical_equals_lexicographic(depth):
    rng = np.random.default_rng(depth)
    for _ in range(20):
        levels, g = random_stack(rng, depth, total=int(rng.integers(depth, N + 1))), rng.standard_normal(N)
        main, secondary = lexicographic(levels, g)
        for method in ("classical", "continuous"):
            cmd = get_stack(method).command(levels, g)
            assert rel(cmd.main, main) < 1e-8 and rel(cmd.secondary, secondary) < 1e-8, method


def test_intermediate_is_lexicographic_when_every_level_is_fully_active():
    rng = np.random.default_rng(5)
    for depth in (1, 2, 3, 4):
        levels = [Level(lv.J, lv.e) for lv in random_stack(rng, depth)]
        g = rng.standard_normal(N)
        cmd, (main, secondary) = get_stack("intermediate").command(levels, g), lexicographic(levels, g)
        assert rel(cmd.main, main) < 1e-8 and rel(cmd.secondary, secondary) < 1e-8


def test_depth_one_equals_laws_18_and_43_and_the_damped_variant_law_19():
    rng = np.random.default_rng(6)
    J, e, g = rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)
    for h in (np.ones(8), np.r_[np.ones(5), 0.3, 0.0, 0.7], np.r_[0.2, 0.9, np.zeros(6)]):
        for method, law, params in (("classical", "no_approx", {}), ("continuous", "continuous", {}),
                                    ("classical", "dls", {"eta": 1e-2})):
            ref = get_law(law, gain=0.7, **params).command(J, e, h, g)
            cmd = get_stack(method, gain=0.7, **params).command([Level(J, e, h)], g)
            for part in ("qdot", "secondary", "projector"):
                np.testing.assert_allclose(getattr(cmd, part), getattr(ref, part), atol=1e-12, err_msg=law)


def test_a_level_own_gain_overrides_the_stack_gain():
    rng = np.random.default_rng(7)
    J, e = rng.standard_normal((3, N)), rng.standard_normal(3)
    np.testing.assert_allclose(get_stack("classical", gain=0.1)([Level(J, e, gain=2.0)]),
                               get_stack("classical", gain=2.0)([Level(J, e)]), atol=1e-14)


# --- insertion and removal of a whole task -----------------------------------------------

@pytest.mark.parametrize("method", ["classical", "continuous"])
def test_activation_zero_equals_the_stack_without_the_level(method):
    rng = np.random.default_rng(8)
    for depth in (2, 3, 4):
        levels, g = random_stack(rng, depth, binary=False, total=N + 3), rng.standard_normal(N)
        for i in range(depth):
            off = levels[i]
            levels_off = [*levels[:i], Level(off.J, off.e, off.h, activation=0.0), *levels[i + 1:]]
            cmd = get_stack(method).command(levels_off, g)
            ref = get_stack(method).command([*levels[:i], *levels[i + 1:]], g)
            np.testing.assert_allclose(cmd.qdot, ref.qdot, atol=1e-12)
            np.testing.assert_allclose(cmd.projector, ref.projector, atol=1e-12)


def test_intermediate_keeps_the_dofs_of_a_level_at_activation_zero():
    """a = 0 adds nothing to the level's own rows (they get what the levels above produce)
    yet the level still holds its degrees of freedom: g and the levels below lose them."""
    rng = np.random.default_rng(9)
    top = Level(rng.standard_normal((2, N)), rng.standard_normal(2))
    off = Level(rng.standard_normal((3, N)), rng.standard_normal(3), activation=0.0)
    g = rng.standard_normal(N)
    stack = get_stack("intermediate")
    cmd, without = stack.command([top, off], g), stack.command([top], g)
    np.testing.assert_allclose(off.J @ cmd.main, off.J @ without.main, atol=1e-12)  # adds nothing
    assert np.linalg.matrix_rank(cmd.projector) == N - 5 < np.linalg.matrix_rank(without.projector) == N - 2
    np.testing.assert_allclose(off.J @ cmd.secondary, 0.0, atol=1e-12)  # g no longer moves those rows
    np.testing.assert_allclose(cmd.projector, stack.command([top, Level(off.J, off.e)], g).projector, atol=1e-12)


# --- continuity ---------------------------------------------------------------------------

def _two_levels(rng):
    """A 2-row top level, and the unit rows and error of a 3-row level below (5 <= n rows:
    the swept row is non redundant)."""
    top = Level(rng.standard_normal((2, N)), rng.standard_normal(2))
    J = rng.standard_normal((3, N))
    return top, (J / np.linalg.norm(J, axis=1, keepdims=True), rng.standard_normal(3))


def _sweep(method, values, build, **params):
    stack = get_stack(method, **params)
    return np.array([stack(build(v)) for v in values])


@pytest.mark.parametrize("what", ["h", "activation"])
def test_continuous_is_lipschitz_where_classical_jumps(what):
    """Table I's measurement on a stack: the largest ||delta qdot|| / delta along the sweep of
    1 -> 1e-12 -> 0 (SWEEP), of one row's h or of the lower level's activation, and the
    same rate on a uniform grid 100 times finer: a Lipschitz bound does not grow."""
    rng = np.random.default_rng(10)
    top, (J, e) = _two_levels(rng)

    def build(v):
        h = np.r_[1.0, 1.0, v] if what == "h" else None
        return [top, Level(J, e, h, activation=v if what == "activation" else 1.0)]

    fine = np.linspace(1.0, 0.0, 10001)
    rate = max_rate(SWEEP, _sweep("continuous", SWEEP, build))
    assert rate <= CONTINUITY_THRESHOLD and max_rate(fine, _sweep("continuous", fine, build)) <= 1.01 * rate
    classical = _sweep("classical", SWEEP, build)
    jump = np.linalg.norm(classical[-2] - classical[-1])  # h = 1e-12 against h = 0
    assert jump > 0.05 and max_rate(SWEEP, classical) > 1e10 * jump
    continuous = _sweep("continuous", SWEEP, build)
    assert np.linalg.norm(continuous[-2] - continuous[-1]) < 1e-9


def test_a_conflicting_level_stays_bounded_where_the_level_by_level_recursion_grew():
    """A level whose rows lie in the row space of the level above (a conflict), as the upper
    level's activation a -> 1: a recursion that blends level by level, J~ = J (I - a J_1^+ J_1),
    grows as 1 / (1 - a) (the continuous method of issue 14 did). The blend of the classical
    solutions is their convex combination: within the larger of the two and Lipschitz in a
    (here exactly linear: one fractional coordinate). The damped variant stays within
    gain |r| / (2 eta)."""
    top_J, e1, e2 = np.eye(3)[:2], np.array([1.0, -1.0]), np.array([2.0])
    J2 = np.array([[1.0, 1.0, 0.0]])  # in the row space of the top level, and not realised by it

    def build(a):
        return [Level(top_J, e1, activation=a), Level(J2, e2)]

    stack, grid = get_stack("continuous"), np.linspace(0.0, 1.0, 2001)
    ends = [stack(build(0.0)), stack(build(1.0))]
    blended = _sweep("continuous", grid, build)
    np.testing.assert_allclose(blended, np.outer(1.0 - grid, ends[0]) + np.outer(grid, ends[1]), atol=1e-12)
    recursive = []  # the level-by-level blend, for contrast
    for a in 1.0 - np.logspace(-1, -9, 9):
        Jt = J2 @ (np.eye(3) - a * np.linalg.pinv(top_J) @ top_J)
        recursive.append(np.linalg.norm(np.linalg.pinv(Jt) @ (-0.5 * e2 - J2 @ (a * np.linalg.pinv(top_J) @ (-0.5 * e1)))))
    assert recursive[-1] > 1e7 * recursive[0] / 10 and np.linalg.norm(blended, axis=1).max() < 2.0
    eta = 0.1
    damped = _sweep("continuous", grid, build, eta=eta)
    assert np.linalg.norm(damped, axis=1).max() <= 1.0 + 0.5 * 3.0 / (2 * eta)
    assert max_rate(grid, damped) < 1e3


def test_the_part_due_to_g_is_zero_when_the_stack_leaves_no_null_space():
    rng = np.random.default_rng(11)
    g = rng.standard_normal(N)
    # every binary subset of the fractional rows still has rank n: the continuous P is 0 too
    levels = [Level(rng.standard_normal((4, N)), rng.standard_normal(4)),
              Level(rng.standard_normal((5, N)), rng.standard_normal(5), h=np.r_[1.0, 1.0, 1.0, 0.4, 0.7])]
    for method in RECURSIVE:
        for stack in (get_stack(method), get_stack(method, "hqp", "numpy")):
            cmd = stack.command(levels, g)
            np.testing.assert_allclose(cmd.secondary, 0.0, atol=1e-12)
            np.testing.assert_allclose(cmd.projector, 0.0, atol=1e-12)


def test_a_level_below_levels_that_hold_every_direction_adds_nothing():
    """Regression: three joints held by a top level (classical holds a row at any h > 0), an
    ill-conditioned camera-like task on the four others, a posture below: the recursion
    P_{i-1} - N_i left the posture J~ with singular values ~1e-14 (eps kappa) and q̇ ~ 1e13;
    the projector onto the null space of the rows held is exactly 0 here."""
    rng = np.random.default_rng(6)
    U, _, Vt = np.linalg.svd(rng.standard_normal((8, 7)))
    camera = U[:, :6] @ np.diag([4.0, 2.7, 0.7, 0.02, 0.01, 0.005]) @ Vt[:6]
    joints = Level(np.eye(7), rng.standard_normal(7) * 1e-2, np.r_[1e-97, 1e-90, 1e-100, 0, 0, 0, 0])
    levels = [joints, Level(camera, rng.standard_normal(8))]
    posture = Level(np.eye(7), rng.standard_normal(7))
    for stack in (get_stack("classical"), get_stack("classical", "hqp", "proxsuite")):
        with_posture = stack.command([*levels, posture])
        np.testing.assert_allclose(with_posture.qdot, stack(levels), atol=1e-9)
        assert np.abs(with_posture.projector).max() < 1e-12


# --- hqp and wls -------------------------------------------------------------------------

@pytest.mark.parametrize("backend", ["proxsuite", "osqp", "qpsolvers:daqp", "numpy"])
def test_hqp_classical_holds_a_level_whose_rows_all_have_tiny_activations(backend):
    """Regression: classical holds every row with h > 0 ((H J)^+ H does not depend on a
    common scale of H); its QP had M = h J with h = 1e-97 (a joint at its buffer's edge),
    a Hessian of 1e-194 that every backend read as no task: 0.47 off the closed form."""
    rng = np.random.default_rng(7)
    levels = [Level(rng.standard_normal((3, N)), rng.standard_normal(3), np.full(3, 1e-97)),
              Level(rng.standard_normal((3, N)), rng.standard_normal(3))]
    np.testing.assert_allclose(get_stack("classical", "hqp", backend)(levels), get_stack("classical")(levels),
                               atol=HQP_TOL[backend])


@pytest.mark.parametrize("formulation", ["closed_form", "hqp"])
@pytest.mark.parametrize("method", ["classical", "continuous"])
def test_a_posture_below_a_rank_deficient_task_moves_only_in_its_null_space(method, formulation):
    """Regression: a rank-6 task on 7 joints leaves P with components of rounding size in
    the six directions it takes; the posture's J~ = P then had singular values ~1e-15 that
    passed a threshold relative to ||J~|| alone, and q̇ reached 1e13 rad/s. The lexicographic
    answer: q̇ = J^+ r_1 - gain v v^T q, v spanning null(J)."""
    rng = np.random.default_rng(5)
    J = rng.standard_normal((8, 6)) @ rng.standard_normal((6, 7))
    e, q = J @ rng.standard_normal(7), rng.standard_normal(7)
    v = null_space(J, rcond=1e-10)
    expected = np.linalg.pinv(J, rcond=1e-10) @ (-0.5 * e) - 0.5 * v @ (v.T @ q)
    stack = get_stack(method, formulation, None if formulation == "closed_form" else "proxsuite", gain=0.5)
    joints = Level(np.eye(7), np.zeros(7), np.zeros(7))  # a joint-limit level, every row inactive
    for levels in ([Level(J, e), Level(np.eye(7), q)], [joints, Level(J, e), Level(np.eye(7), q)]):
        np.testing.assert_allclose(stack(levels), expected, atol=HQP_TOL["proxsuite"] if formulation == "hqp" else 1e-10)


@pytest.mark.parametrize("backend", backend_params(ALL))
@pytest.mark.parametrize("method", RECURSIVE)
def test_hqp_equals_the_closed_form_on_every_backend(method, backend):
    rng = np.random.default_rng(12)
    for depth in (1, 3):
        levels, g = random_stack(rng, depth, binary=False, total=N + 2), rng.standard_normal(N)
        ref = get_stack(method).command(levels, g)
        cmd = get_stack(method, "hqp", backend).command(levels, g)
        tol = HQP_TOL[backend] * (1.0 + np.linalg.norm(ref.qdot))
        np.testing.assert_allclose(cmd.main, ref.main, atol=tol)
        np.testing.assert_allclose(cmd.secondary, ref.secondary, atol=tol)
        np.testing.assert_allclose(cmd.projector, ref.projector, atol=1e-10)


@pytest.mark.parametrize("method", RECURSIVE)
def test_damped_hqp_equals_the_damped_closed_form(method):
    rng = np.random.default_rng(13)
    levels, g = random_stack(rng, 3, binary=False, total=N + 2), rng.standard_normal(N)
    ref = get_stack(method, eta=0.05).command(levels, g)
    cmd = get_stack(method, "hqp", "numpy", eta=0.05).command(levels, g)
    assert rel(cmd.qdot, ref.qdot) < 1e-10 and rel(cmd.projector, ref.projector) < 1e-10
    assert rel(ref.qdot, get_stack(method).command(levels, g).qdot) > 1e-4  # the damping is felt


def test_daqp_native_equals_the_cascade():
    rng = np.random.default_rng(14)
    for depth in (1, 2, 3, 4):
        levels, g = random_stack(rng, depth, binary=False), rng.standard_normal(N)
        ref = get_stack("classical", "hqp", "numpy").command(levels, g)
        cmd = get_stack("classical", "hqp", "daqp").command(levels, g)
        assert rel(cmd.main, ref.main) < 1e-8 and rel(cmd.secondary, ref.secondary) < 1e-8
        np.testing.assert_allclose(cmd.projector, ref.projector, atol=1e-10)


def test_daqp_native_on_a_conflicting_level_minimises_unit_row_violations():
    """A level it cannot realise: daqp weighs each row's violation by 1 / |row|^2 (its own
    scaling); with unit rows that is the cascade's Euclidean least squares."""
    rng = np.random.default_rng(15)
    top = Level(rng.standard_normal((3, N)), rng.standard_normal(3))
    J = rng.standard_normal((6, N))
    unit = Level(J / np.linalg.norm(J, axis=1, keepdims=True), rng.standard_normal(6))
    scaled = Level(J * np.arange(1, 7)[:, None], unit.e)
    for levels, equal in (([top, unit], True), ([top, scaled], False)):
        native = get_stack("classical", "hqp", "daqp")(levels)
        cascade = get_stack("classical", "hqp", "numpy")(levels)
        assert (rel(native, cascade) < 1e-8) == equal
        np.testing.assert_allclose(top.J @ native, -0.5 * top.e, atol=1e-9)  # the top level holds


def test_weighted_is_one_weighted_least_squares_problem():
    rng = np.random.default_rng(16)
    levels, g = random_stack(rng, 3, binary=False, total=N + 4), rng.standard_normal(N)
    factor, damping = 1e-2, 1e-4
    W = np.concatenate([factor**i * lv.activation * lv.h for i, lv in enumerate(levels)])
    J, e = np.vstack([lv.J for lv in levels]), np.concatenate([lv.e for lv in levels])
    H = J.T @ (W[:, None] * J) + damping * np.eye(N)
    cmd = get_stack("weighted", factor=factor, damping=damping).command(levels, g)
    np.testing.assert_allclose(cmd.qdot, np.linalg.solve(H, J.T @ (W * -0.5 * e) + damping * g), atol=1e-10)
    np.testing.assert_allclose(cmd.projector, damping * np.linalg.inv(H), atol=1e-10)


@pytest.mark.parametrize("backend", backend_params(["numpy", "proxsuite", "osqp", "qpsolvers:quadprog"]))
def test_weighted_wls_equals_its_closed_form(backend):
    rng = np.random.default_rng(17)
    levels, g = random_stack(rng, 3, binary=False, total=N + 4), rng.standard_normal(N)
    ref = get_stack("weighted", factor=0.1, damping=1e-4).command(levels, g)
    cmd = get_stack("weighted", "wls", backend, factor=0.1, damping=1e-4).command(levels, g)
    tol = 100 * WLS_TOL[backend] * (1.0 + np.linalg.norm(ref.qdot))  # directions weighed down to 1e-4
    np.testing.assert_allclose(cmd.qdot, ref.qdot, atol=tol)
    np.testing.assert_allclose(cmd.projector, ref.projector, atol=1e-10)


def test_weighted_priorities_leak_where_the_hierarchy_holds():
    rng = np.random.default_rng(18)
    top = Level(rng.standard_normal((4, N)), rng.standard_normal(4))
    below = Level(rng.standard_normal((5, N)), rng.standard_normal(5))  # 9 rows > n: a conflict
    strict = get_stack("classical")([top, below])
    np.testing.assert_allclose(top.J @ strict, -0.5 * top.e, atol=1e-12)
    leaks = [np.linalg.norm(top.J @ get_stack("weighted", factor=f)([top, below]) + 0.5 * top.e)
             for f in (1e-1, 1e-2, 1e-3)]
    assert leaks[0] > leaks[1] > leaks[2] > 1e-5  # soft: the top level pays for the one below


# --- inequalities at any level ------------------------------------------------------------

def _limited(rng, qdot_max=0.05):
    """Three levels; joint speed limits on the second (so the top level is not bound)."""
    limits = JointLimits(q_min=-np.ones(N), q_max=np.ones(N), qdot_max=np.full(N, qdot_max))
    top = Level(rng.standard_normal((1, N)), 0.01 * rng.standard_normal(1))
    middle = Level(rng.standard_normal((2, N)), rng.standard_normal(2), constraints=[limits])
    low = Level(rng.standard_normal((2, N)), rng.standard_normal(2))
    return [top, middle, low], Context(q=np.zeros(N))


@pytest.mark.parametrize("method", RECURSIVE)
@pytest.mark.parametrize("backend", backend_params(["qpsolvers:quadprog", "qpsolvers:daqp", "proxsuite"]))
def test_inequalities_at_a_level_hold_below_it(method, backend):
    rng = np.random.default_rng(19)
    levels, context = _limited(rng)
    g = rng.standard_normal(N)
    cmd = get_stack(method, "hqp", backend).command(levels, g, context=context)
    assert np.abs(cmd.qdot).max() <= 0.05 * (1 + 1e-6) and np.abs(cmd.main).max() <= 0.05 * (1 + 1e-6)
    free = get_stack(method).command(levels[:1], None)
    np.testing.assert_allclose(levels[0].J @ cmd.qdot, levels[0].J @ free.qdot, atol=1e-6)  # top untouched
    unbound = get_stack(method).command([Level(lv.J, lv.e) for lv in levels], g)
    assert np.abs(unbound.qdot).max() > 0.2  # the limits bind
    exact = get_stack(method, "hqp", "qpsolvers:quadprog").command(levels, g, context=context)
    np.testing.assert_allclose(cmd.qdot, exact.qdot, atol=1e-6)  # the same lexicographic optimum
    # loose limits are inactive: the closed form
    loose, context = _limited(np.random.default_rng(19), qdot_max=1e3)
    np.testing.assert_allclose(get_stack(method, "hqp", backend)(loose, g, context=context),
                               get_stack(method)([Level(lv.J, lv.e) for lv in loose], g),
                               atol=HQP_TOL.get(backend, 1e-6) * 10)


def test_an_infeasible_level_names_itself_in_the_cascade_and_is_relaxed_by_daqp():
    limits = JointLimits(q_min=-np.ones(2), q_max=np.ones(2), qdot_max=np.full(2, 0.1))
    levels = [Level(np.eye(2)[:1], [4.0]), Level(np.eye(2)[1:], [0.0], constraints=[limits])]
    with pytest.raises(SolverError, match=r"hqp stack, levels\[1\]: hard row 0 is -2, outside \[-0.1, 0.1\], and "
                                          r"the levels above fix it \(the hard rows of this level"):
        get_stack("classical", "hqp", "qpsolvers:quadprog")(levels, context=Context(q=np.zeros(2)))
    np.testing.assert_allclose(get_stack("classical", "hqp", "daqp")(levels, context=Context(q=np.zeros(2))),
                               [-2.0, 0.0], atol=1e-9)  # the top level keeps its priority over the limits


def test_daqp_native_and_weighted_wls_keep_the_inequalities():
    rng = np.random.default_rng(20)
    levels, context = _limited(rng)
    # unit rows: the limits leave level 2 unrealised, where daqp weighs rows by 1 / |row|^2
    levels = [Level(lv.J / np.linalg.norm(lv.J, axis=1, keepdims=True), lv.e, constraints=lv.constraints)
              for lv in levels]
    g = rng.standard_normal(N)
    native = get_stack("classical", "hqp", "daqp").command(levels, g, context=context)
    cascade = get_stack("classical", "hqp", "qpsolvers:daqp").command(levels, g, context=context)
    np.testing.assert_allclose(native.qdot, cascade.qdot, atol=1e-7)
    np.testing.assert_allclose(native.projector, cascade.projector, atol=1e-7)  # active bounds included
    weighted = get_stack("weighted", "wls", "qpsolvers:quadprog")(levels, context=context)
    assert np.abs(weighted).max() <= 0.05 * (1 + 1e-9)


def test_a_visibility_constraint_reads_its_own_level():
    rng = np.random.default_rng(21)
    s = rng.uniform(-0.3, 0.3, 4)
    camera = Level(rng.standard_normal((4, N)), s, constraints=[Visibility(dt_s=0.04)])
    levels = [Level(rng.standard_normal((1, N)), rng.standard_normal(1)), camera]
    cmd = get_stack("continuous", "hqp", "qpsolvers:quadprog")(levels, context=Context(s=s))
    ahead = s + 0.04 * camera.J @ cmd
    assert np.all(np.abs(ahead) <= 0.5 + 1e-9)
    with pytest.raises(ShapeError, match=r"context.s must have length 4"):
        get_stack("continuous", "hqp", "numpy")(levels, context=Context(s=np.zeros(6)))


# --- pickling, errors, docs ---------------------------------------------------------------

@pytest.mark.parametrize("method,formulation,backend", [
    *[(m, "closed_form", None) for m in METHODS], ("classical", "hqp", "proxsuite"), ("continuous", "hqp", "osqp"),
    ("intermediate", "hqp", "numpy"), ("classical", "hqp", "daqp"), ("weighted", "wls", "proxsuite")])
def test_stacks_and_levels_pickle(method, formulation, backend):
    rng = np.random.default_rng(22)
    levels, g = random_stack(rng, 3, binary=False), rng.standard_normal(N)
    stack = get_stack(method, formulation, backend)
    before = stack(levels, g)  # its solver objects built
    clone = pickle.loads(pickle.dumps(stack))
    np.testing.assert_allclose(clone(pickle.loads(pickle.dumps(levels)), g), before, atol=1e-7)
    assert clone.name == stack.name and clone.params == stack.params


def test_every_invalid_pair_names_the_valid_ones():
    assert valid_pairs() == ("classical: closed_form, hqp; continuous: closed_form, hqp; "
                             "intermediate: closed_form, hqp; weighted: closed_form, wls")
    for method, formulation in (("classical", "wls"), ("continuous", "wls"), ("weighted", "hqp"),
                                ("classical", "lp"), ("weighted", None)):
        with pytest.raises(UnknownNameError, match=rf"method '{method}' has no formulation .*{re.escape(valid_pairs())}"):
            get_stack(method, formulation)
    with pytest.raises(UnknownNameError, match=r"unknown stack method 'lexicographic'; available methods: "
                                               r"classical, continuous, intermediate, weighted"):
        get_stack("lexicographic")
    for method, params in (("continuous", {}), ("classical", {"eta": 0.1})):
        with pytest.raises(UnknownNameError, match=r"backend 'daqp' \(daqp's native hierarchical QP\) solves the "
                                                   r"'classical' method without damping"):
            get_stack(method, "hqp", "daqp", **params)
    with pytest.raises(UnknownNameError, match=r"unknown backend 'gurobi'"):
        get_stack("classical", "hqp", "gurobi")


def test_bad_parameters_are_named_errors():
    cases = [
        (dict(method="classical", eta=-1.0), DomainError, r"eta must be >= 0; got -1.0"),
        (dict(method="continuous", max_buffer=2.5), DomainError, r"max_buffer must be an integer >= 0"),
        (dict(method="weighted", factor=2.0), DomainError, r"factor must lie in \(0, 1\]"),
        (dict(method="weighted", damping=0.0), DomainError, r"damping must be > 0"),
        (dict(method="classical", gain=0.0), DomainError, r"gain must be > 0"),
        (dict(method="classical", factor=0.1), DomainError,
         r"stack 'classical' \(closed_form\) has no parameter 'factor'; its parameters are \['eta', 'gain'\]"),
        (dict(method="classical", formulation="hqp", backend="numpy", ridge=-1.0), DomainError, r"ridge must be >= 0"),
        (dict(method="classical", backend="numpy"), DomainError, r"closed_form formulation takes no backend"),
        (dict(method="weighted", formulation="wls", backend="proxsuite", damping=1e-12), DomainError,
         r"weighted wls damps by damping = 1e-12, below what backend 'proxsuite' resolves"),
        (dict(method="continuous", formulation="hqp", backend="proxsuite", eta=1e-6), DomainError,
         r"hqp 'continuous' damps by eta\^2 = 1e-12, below what backend 'proxsuite' resolves \(100 x eps_abs"),
    ]
    for kwargs, error, message in cases:
        with pytest.raises(error, match=message):
            get_stack(**kwargs)
    with pytest.raises(DomainError, match=r"method 'continuous' has no parameter 'ridge'; its parameters are "
                                          r"\['eta', 'max_buffer'\]"):
        METHODS["continuous"](ridge=1e-9)


def test_bad_levels_and_calls_are_named_errors():
    J, e = np.ones((2, 3)), np.ones(2)
    cases = [
        (lambda: Level(J, np.ones(3)), ShapeError, r"e must have length 2; got length 3"),
        (lambda: Level(J, e, h=[0.5, 1.5]), DomainError, r"h must lie in \[0, 1\]; found 1.5 at index 1"),
        (lambda: Level(J, e, activation=np.nan), DomainError, r"activation must be finite"),
        (lambda: Level(J, e, activation=1.2), DomainError, r"activation must lie in \[0, 1\]; got 1.2"),
        (lambda: Level(J, e, gain=-1), DomainError, r"gain must be > 0; got -1"),
        (lambda: Level(J, e, constraints={"kind": "joint_limits"}), DomainError, r"constraints must be a list"),
        (lambda: Level(J, e, constraints=[{"kind": "walls"}]), UnknownNameError, r"unknown constraint kind 'walls'"),
        (lambda: Level(np.ones((2, 0)), e), ShapeError, r"J must have at least one column"),
        (lambda: get_stack("classical")([]), DomainError, r"levels must be a non-empty list"),
        (lambda: get_stack("classical")([(J, e)]), DomainError, r"levels\[0\] must be a qpvfs.hierarchy.Level"),
        (lambda: get_stack("classical")([Level(J, e), Level(np.ones((1, 4)), [1.0])]), ShapeError,
         r"every level must have the same n; levels\[0\].J has n=3 columns, levels\[1\].J has n=4"),
        (lambda: get_stack("classical")([Level(J, e)], g=np.ones(4)), ShapeError, r"g must have length 3"),
        (lambda: get_stack("classical")([Level(J, e)], context="q"), DomainError, r"context must be a qpvfs"),
        (lambda: get_stack("weighted")([Level(J, e, constraints=[{"kind": "error_decrease"}])]), DomainError,
         r"the closed_form formulation takes no constraint \(levels\[0\] has \['error_decrease'\]\); use "
         r"formulation='wls'"),
        (lambda: get_stack("continuous", max_buffer=1)([Level(J, e, h=[0.5, 0.5])]), BufferTooLargeError,
         r"continuous: the stack has 2 fractional activations \(rows with 0 < h < 1, levels with 0 < "
         r"activation < 1\), more than max_buffer=1"),
        (lambda: get_stack("classical", "hqp", "numpy")([Level(J, e, constraints=[JointLimits(
            q_min=-np.ones(3), q_max=np.ones(3), qdot_max=np.ones(3))])]), DomainError, r"needs context.q"),
    ]
    for call, error, message in cases:
        with pytest.raises(error, match=message):
            call()
    with pytest.raises(AttributeError, match=r"Level is read-only"):
        Level(J, e).activation = 0.5


def test_a_level_of_constraints_only_and_a_level_without_rows():
    rng = np.random.default_rng(23)
    limits = JointLimits(q_min=-np.ones(N), q_max=np.ones(N), qdot_max=np.full(N, 0.01))
    task = Level(rng.standard_normal((3, N)), rng.standard_normal(3))
    guard = Level(np.zeros((0, N)), np.zeros(0), constraints=[limits])
    qdot = get_stack("classical", "hqp", "qpsolvers:quadprog")([guard, task], context=Context(q=np.zeros(N)))
    assert np.abs(qdot).max() <= 0.01 * (1 + 1e-9)
    g = rng.standard_normal(N)
    np.testing.assert_allclose(get_stack("continuous")([Level(np.zeros((0, N)), np.zeros(0))], g), g)


DOCS = Path(__file__).resolve().parents[1] / "docs" / "hierarchy.md"


def test_the_documented_example_runs_and_means_what_it_says():
    namespace: dict = {}
    exec(re.findall(r"```python\n(.*?)```", DOCS.read_text(), flags=re.S)[0], namespace)
    peaks = namespace["peaks"]
    assert peaks["continuous"] < 0.2 * peaks["classical"]
    assert set(peaks) == {"classical", "continuous", "intermediate", "weighted"}


def test_the_bench_rows_give_each_method_against_its_closed_form_at_depth_one():
    from qpvfs.bench import SECTIONS
    from qpvfs.bench.hierarchy import CASES, DEPTHS, hierarchy_bench

    assert ("hierarchy", hierarchy_bench) in SECTIONS
    rows = hierarchy_bench(cases=CASES[:1] + CASES[7:8], timing={"rounds": 1, "batch_s": 1e-5})
    assert [row["name"] for row in rows] == [f"stack {name} depth={d}" for name in ("classical closed_form",
                                                                                  "classical hqp daqp") for d in DEPTHS]
    assert rows[0]["x_depth1"] == 1.0 and all(row["x_depth1"] == row["ratio"] / rows[0]["ratio"] for row in rows)
    assert {row["sweep"] for row in rows} == {"depth"} and [row["size"] for row in rows[:4]] == list(DEPTHS)


@pytest.mark.parametrize("shape, rank", [((4, 7), 4), ((9, 7), 7), ((8, 7), 6), ((5, 7), 3), ((3, 7), 0)])
def test_the_null_projector_of_the_rows_held_is_the_reference_s(shape, rank):
    """The kernels' projector onto null(A) (QR or Jacobi where certified) equals the numpy
    SVD's to 1e-12, is a projector of rank n - rank A, and A P = 0 to eps."""
    from qpvfs.compiled import numpy_reference
    from qpvfs.hierarchy.methods import null_projector

    rng = np.random.default_rng(rank)
    A = rng.standard_normal((shape[0], rank)) @ rng.standard_normal((rank, shape[1])) if rank else np.zeros(shape)
    fast = null_projector(A)
    with numpy_reference():
        reference = null_projector(A)
    np.testing.assert_allclose(fast, reference, atol=1e-12)
    np.testing.assert_allclose(fast @ fast, fast, atol=1e-13)
    assert np.abs(A @ fast).max() < 1e-13 * max(1.0, np.abs(A).max())
    assert round(np.trace(fast)) == shape[1] - rank


def test_levels_and_constraints_own_their_data():
    # the caller's arrays changed after building change nothing; the level's own are read-only
    J, e, h = np.eye(2, 7), np.array([1.0, 1.0]), np.array([1.0, 0.5])
    q_min, q_max = -np.ones(7), np.ones(7)
    limits = {"kind": "joint_limits", "q_min": q_min, "q_max": q_max, "qdot_max": np.ones(7)}
    level = Level(J, e, h, constraints=[limits])
    stack, context = get_stack("classical", "hqp", "proxsuite"), Context(q=np.zeros(7))
    before = stack([level], context=context)
    J[0, 0], e[0], h[1], q_min[:] = np.nan, np.inf, 2.0, 5.0
    np.testing.assert_array_equal(stack([level], context=context), before)
    np.testing.assert_array_equal(level.J, np.eye(2, 7))
    for array in (level.J, level.e, level.h, level.constraints[0].q_min):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0.0
