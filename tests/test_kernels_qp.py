"""The compiled QP kernels (qpvfs/kernels/qp.py) against their numpy references: the data
statistics of a built QP, and the verification of a result."""

import numpy as np
import pytest

from qpvfs.backends import QP, get_backend
from qpvfs.backends.base import _built_stats, _kernel_verified
from qpvfs.backends.problem import row_stats
from qpvfs.backends.verification import verify
from qpvfs.compiled import numpy_reference
from qpvfs.errors import SolverError
from test_backends import known_qp

SHAPES = [(6, 0, 0), (6, 2, 0), (6, 0, 4), (7, 6, 0), (4, 2, 5), (1, 0, 1)]


def qps(seed: int, count: int = 20):
    rng = np.random.default_rng(seed)
    for i in range(count):
        n, n_eq, n_in = SHAPES[i % len(SHAPES)]
        qp, x, y, z = known_qp(rng, n, n_eq, n_in, active=range(0, n_in, 2))
        yield qp, x, y, z


@pytest.mark.parametrize("seed", [0, 1])
def test_stats_equal_the_reference(seed):
    for qp, *_ in qps(seed):
        norms, rows, packed = _built_stats(qp)
        np.testing.assert_allclose(norms, qp.norms_quiet(True), rtol=1e-12, atol=0)
        np.testing.assert_allclose(rows, row_stats(qp), rtol=1e-12, atol=0)
        np.testing.assert_array_equal(packed[:5], norms)


@pytest.mark.parametrize("change", [
    {"l": np.array([0.0]), "u": np.array([-1.0])},          # crossed
    {"l": np.array([np.nan]), "u": np.array([1.0])},        # NaN bound
    {"l": np.array([-1e151]), "u": np.array([1.0])},        # beyond the range, not -inf
    {"l": np.array([np.inf]), "u": np.array([np.inf])},     # +inf as a lower bound
    {"P": np.array([[1e-160]])},                            # an underflowed square
    {"q": np.array([np.inf])},
    {"C": np.array([[1e151]])},
])
def test_stats_refuse_what_the_reference_refuses(change):
    """Where the compiled check fails, the reference decides (here: it refuses too)."""
    qp = QP(np.eye(1), np.ones(1), C=np.ones((1, 1)), l=-np.ones(1), u=np.ones(1))._replace(**change)
    assert _built_stats(qp) is None and qp._built_squares() is None


def _perturbed(qp, x, y, z, rng):
    """Solutions that fail each check, and the exact one."""
    yield x, y, z
    yield x + 1e-3 * rng.standard_normal(x.size), y, z      # off the equalities, not stationary
    yield x, y + 1e-3, z
    if z.size:
        yield x, y, z + 1e-3                                # a multiplier on inactive rows
        yield x, y, -z
    yield np.full(x.size, np.nan), y, z


@pytest.mark.parametrize("gap", [True, False])
def test_verification_agrees_with_the_reference(gap):
    rng = np.random.default_rng(2)
    count = 0
    for qp, x, y, z in qps(3, 30):
        norms, _, packed = _built_stats(qp)
        for xs, ys, zs in _perturbed(qp, x, y, z, rng):
            from qpvfs.backends import Solution

            sol = Solution(xs, ys, zs)
            expected = verify(qp, sol, norms, 1e-8, gap) is None
            assert _kernel_verified(qp, sol, packed, 1e-8, gap) == expected
            count += expected
    assert count >= 30  # the exact solutions pass


@pytest.mark.parametrize("name", ["proxsuite", "osqp", "numpy", "qpsolvers:quadprog"])
def test_solves_equal_the_numpy_reference_path(name):
    """The compiled checks change no answer and no error: the same x, bit for bit, and the
    same message on a failure."""
    from qpvfs.formulations.qp import task_qp
    from qpvfs.task import Task

    rng = np.random.default_rng(4)
    fast, slow = get_backend(name), get_backend(name)
    for i in range(20):
        M = rng.standard_normal((8, 6))
        hard = None if i % 2 else (rng.standard_normal((3, 6)), -np.ones(3), np.ones(3))
        if name == "numpy":
            hard = None
        qp = task_qp(Task(M, rng.standard_normal(8)), 1e-6, None, hard)
        x = fast.solve(qp, built=True).x
        with numpy_reference():
            np.testing.assert_array_equal(slow.solve(qp, built=True).x, x)
    bad = QP(np.eye(2), np.zeros(2), C=np.array([[1.0, 0.0], [1.0, 0.0]]), l=np.array([1.0, -np.inf]),
             u=np.array([np.inf, 0.0]))
    with pytest.raises(SolverError) as compiled_error:
        get_backend(name).solve(bad, built=True)
    with numpy_reference(), pytest.raises(SolverError) as reference_error:
        get_backend(name).solve(bad, built=True)
    assert str(compiled_error.value) == str(reference_error.value)
