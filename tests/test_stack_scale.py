"""A stack's answer does not depend on the scale of its rows (issue 23): levels of rows at
1e-8 or 1e15 are solved as those at 1, by every formulation, and a level whose activation
and h underflow together is the same level."""

import numpy as np
import pytest
from scipy.linalg import null_space
from test_backends import backend_params

from qpvfs.hierarchy import Level, get_stack

N = 7
SCALES = [1e-8, 1e-5, 1.0, 1e8, 1e15]
QP_BACKENDS = backend_params(["proxsuite", "qpsolvers:quadprog", "qpsolvers:daqp"])


def lexicographic(levels, g, gain=0.5):
    """The lexicographic least-squares solution at binary activations, independently and
    without weights: each level's own rows (h = 1) min-norm on the null-space basis left by
    the levels above (rank cuts relative to each level's own largest singular value), then
    g projected on the last basis; returns (main, secondary)."""
    x, basis = np.zeros(N), np.eye(N)
    for level in levels:
        rows = level.h > 0.0 if level.activation > 0.0 else np.zeros(len(level.h), bool)
        A, b = level.J[rows] @ basis, -gain * level.e[rows] - level.J[rows] @ x
        if A.shape[0] and basis.shape[1]:
            x = x + basis @ np.linalg.lstsq(A, b, rcond=None)[0]
            basis = basis @ null_space(A)
    return x, basis @ (basis.T @ g)


def scaled_stack(seed, scales, h=None):
    """Levels of random rows (3, 2 and 1 rows: 6 of 7 DOF), level i's rows multiplied by
    scales[i] (and its error too: the same motion is asked of it). ``h``: "binary" (a row
    removed now and then), "fractional" (h and activations in (0, 1]) or None (every row
    and level fully active)."""
    rng = np.random.default_rng(seed)
    levels = []
    for k, s in zip([3, 2, 1], scales):
        w, a = np.ones(k), 1.0
        if h == "binary":
            w[rng.integers(0, k)] = float(rng.integers(0, 2))
        elif h == "fractional":
            w, a = rng.choice([1.0, 0.7, 0.3, 0.0], k), float(rng.choice([1.0, 0.6]))
        levels.append(Level(s * rng.standard_normal((k, N)), s * rng.standard_normal(k), w, activation=a))
    return levels, rng.standard_normal(N)


def rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def scale_cases():
    """(scales of the three levels): each level alone at every scale, then mixed."""
    return ([(s, 1.0, 1.0) for s in SCALES] + [(1.0, s, 1.0) for s in SCALES]
            + [(1e15, 1.0, 1e-8), (1e-8, 1e15, 1.0), (1e-8, 1e-8, 1e-8), (1e15, 1e15, 1e15)])


@pytest.mark.parametrize("scales", scale_cases(), ids=str)
@pytest.mark.parametrize("method", ["classical", "continuous", "intermediate"])
def test_the_closed_form_stack_is_the_lexicographic_solution_at_any_row_scale(method, scales):
    """(b): one SVD of every held row cut a level at 1 below one at 1e15; the part due to g
    then broke level 2. (intermediate is lexicographic at full activation only.)"""
    for seed in range(5):
        levels, g = scaled_stack(seed, scales, None if method == "intermediate" else "binary")
        cmd = get_stack(method).command(levels, g)
        main, secondary = lexicographic(levels, g)
        assert rel(cmd.qdot - cmd.secondary, main) < 1e-9
        assert rel(cmd.secondary, secondary) < 1e-9
        for level in levels[:2]:  # the rows held by levels 1 and 2 take the part due to g nowhere
            J = level.J[level.h > 0.0]
            assert np.linalg.norm(J @ cmd.secondary) <= 1e-9 * np.linalg.norm(J, 2) * np.linalg.norm(g)


@pytest.mark.parametrize("backend", QP_BACKENDS)
@pytest.mark.parametrize("scales", scale_cases(), ids=str)
@pytest.mark.parametrize("method", ["classical", "continuous", "intermediate"])
def test_the_hqp_cascade_is_the_closed_form_at_any_row_scale(method, scales, backend):
    """(a): a level of rows at 1e-8 left half its error (the cascade's absolute ridge and
    the solvers' absolute tolerances at a problem of scale 1e-16), at 1e8 or 1e15 a
    SolverError or a wrong answer."""
    for seed in range(3):
        levels, g = scaled_stack(seed, scales, "binary")
        cmd = get_stack(method, "hqp", backend).command(levels, g)
        ref = get_stack(method).command(levels, g)
        assert rel(cmd.qdot, ref.qdot) < 1e-6
        top = levels[0]
        held = top.h > 0.0
        residual = np.linalg.norm(top.J[held] @ cmd.qdot + 0.5 * top.e[held]) / np.linalg.norm(top.e[held])
        assert residual < 1e-6  # 3 rows of 7 DOF: the top level holds exactly


@pytest.mark.parametrize("scales", scale_cases(), ids=str)
def test_daqp_native_hierarchy_is_the_closed_form_at_any_row_scale(scales):
    for seed in range(3):
        levels, g = scaled_stack(seed, scales, "binary")
        cmd = get_stack("classical", "hqp", "daqp").command(levels, g)
        ref = get_stack("classical").command(levels, g)
        assert rel(cmd.qdot, ref.qdot) < 1e-8
        assert rel(cmd.secondary, ref.secondary) < 1e-8


@pytest.mark.parametrize("scales", scale_cases(), ids=str)
@pytest.mark.parametrize("method, formulation, backend", [
    (method, formulation, backend) for method in ("classical", "continuous", "intermediate")
    for formulation, backend in (("closed_form", None), ("hqp", "proxsuite"), ("hqp", "qpsolvers:quadprog"),
                                 ("hqp", "daqp")) if backend != "daqp" or method == "classical"])
def test_rows_and_errors_scaled_together_ask_the_same_motion(method, formulation, backend, scales):
    """At fractional activations too: level i's J and e multiplied by s_i leave every
    method's command unchanged: (H_i s_i J_i)^+ H_i s_i e_i = (H_i J_i)^+ H_i e_i, level by level."""
    stack = get_stack(method, formulation, backend)
    tol = 1e-9 if formulation == "closed_form" else 1e-6
    for seed in range(3):
        levels, g = scaled_stack(seed, scales, "fractional")
        unit = stack.command(scaled_stack(seed, (1.0, 1.0, 1.0), "fractional")[0], g)
        cmd = stack.command(levels, g)
        assert rel(cmd.qdot, unit.qdot) < tol
        assert rel(cmd.secondary, unit.secondary) < tol


@pytest.mark.parametrize("backend", [None, *backend_params(["qpsolvers:quadprog", "qpsolvers:daqp"])])
@pytest.mark.parametrize("scale", SCALES)
def test_the_damped_stack_at_any_row_scale_is_the_one_at_unit_scale(scale, backend):
    """The damped variant's eta is in the rows' unit: rows, errors and eta multiplied by s
    ask the same motion, (s^2 J^T J + s^2 eta^2)^-1 s J^T s e, on every formulation (on the
    exact backends: get_stack refuses an eta^2 below 100 eps_abs of an iterative one)."""
    stack = get_stack("classical", "closed_form" if backend is None else "hqp", backend, eta=1e-2 * scale)
    unit = get_stack("classical", eta=1e-2)
    for seed in range(3):
        levels, g = scaled_stack(seed, (scale, scale, scale), "binary")
        ref = unit.command(scaled_stack(seed, (1.0, 1.0, 1.0), "binary")[0], g)
        cmd = stack.command(levels, g)
        assert rel(cmd.qdot, ref.qdot) < (1e-9 if backend is None else 1e-6)


@pytest.mark.parametrize("formulation, backend", [("closed_form", None), ("hqp", "proxsuite"),
                                                  ("hqp", "qpsolvers:quadprog"), ("hqp", "daqp")])
@pytest.mark.parametrize("tiny", [1e-200, 1e-160, 1e-100])
def test_a_level_whose_activation_and_h_underflow_together_is_the_same_level(tiny, formulation, backend):
    """(c): a h = 1e-200 * 1e-200 is 0, yet classical's H_i is defined up to a positive
    factor (Theorem 4.1 of seed 000): the level is the one at a = h = 1."""
    rng = np.random.default_rng(3)
    J1, e1, J2, e2 = rng.standard_normal((2, N)), rng.standard_normal(2), rng.standard_normal((3, N)), rng.standard_normal(3)
    g = rng.standard_normal(N)
    stack = get_stack("classical", formulation, backend)
    h = np.array([1.0, 0.5, 0.25])
    unit = stack.command([Level(J1, e1), Level(J2, e2, h)], g)
    small = stack.command([Level(J1, e1), Level(J2, e2, tiny * h, activation=tiny)], g)
    assert np.linalg.norm(unit.qdot) > 0.1  # level 2 moves the robot
    assert rel(small.qdot, unit.qdot) < 1e-8
    assert rel(small.secondary, unit.secondary) < 1e-8


@pytest.mark.parametrize("backend", [*QP_BACKENDS, "daqp"])
@pytest.mark.parametrize("scale", SCALES)
def test_a_level_of_small_or_large_rows_is_realised_whatever_the_motion_it_asks(scale, backend):
    """The issue's reproducer: rows at s and an error at 1 ask a motion of 1/s (1e8 at rows
    of 1e-8, where the cascade left ||J qdot + 0.5 e|| / ||e|| = 0.50)."""
    rng = np.random.default_rng(0)
    level = Level(scale * rng.standard_normal((3, N)), rng.standard_normal(3))
    methods = ["classical"] if backend == "daqp" else ["classical", "continuous", "intermediate"]
    for method in methods:
        qdot = get_stack(method, "hqp", backend)([level])
        assert np.linalg.norm(level.J @ qdot + 0.5 * level.e) / np.linalg.norm(level.e) < 1e-8


@pytest.mark.parametrize("backend", [*QP_BACKENDS, "daqp"])
@pytest.mark.parametrize("scale", SCALES)
def test_binding_joint_limits_give_the_same_command_at_any_row_scale(scale, backend):
    """Hard rows (speed limits of 0.05 rad/s that bind on level 2): rows and errors at s
    ask the same motion within the same bounds, on the cascade and daqp's hierarchy."""
    from qpvfs.command import Context
    from qpvfs.constraints import JointLimits

    limits = JointLimits(q_min=-np.ones(N), q_max=np.ones(N), qdot_max=np.full(N, 0.05))
    rng = np.random.default_rng(19)
    rows = [(rng.standard_normal((1, N)), 0.01 * rng.standard_normal(1)), (rng.standard_normal((2, N)),
            rng.standard_normal(2)), (rng.standard_normal((2, N)), rng.standard_normal(2))]

    def stack(s):
        return [Level(s * J, s * e, constraints=[limits] if i == 1 else ()) for i, (J, e) in enumerate(rows)]

    solve = get_stack("classical", "hqp", backend)
    context = Context(q=np.zeros(N))
    unit, scaled = solve(stack(1.0), context=context), solve(stack(scale), context=context)
    tol = 1e-5 if backend == "proxsuite" else 1e-6  # proxsuite: 1.6e-7 off a bound at s = 1 (eps_abs 1e-9)
    assert np.abs(unit).max() == pytest.approx(0.05, rel=tol)  # a limit binds
    assert rel(scaled, unit) < tol
