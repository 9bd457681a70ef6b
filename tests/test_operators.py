"""Pseudo-inverses, the continuous inverse (000 (40)) and the projectors (003 (9), (24))."""

import contextlib
import itertools
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import activations, generators, jacobians

from qpvfs import (
    BufferTooLargeError,
    DomainError,
    QpvfsError,
    ShapeError,
    continuous_inverse,
    continuous_inverse_reference,
    coupling_matrices,
    damped_pinv,
    norm_projector,
    pinv,
    projector,
    switched_projector,
    switching_weight,
)
from qpvfs.compiled import numpy_reference


def classical(J, h):
    """(HJ)^+ H, the value the continuous inverse must take at binary H (eq. (37))."""
    return np.linalg.pinv(h[:, None] * J) * h


class TestPseudoInverses:
    @given(jacobians())
    def test_pinv_satisfies_the_penrose_conditions(self, J):
        X = pinv(J)
        np.testing.assert_allclose(J @ X @ J, J, atol=1e-9)
        np.testing.assert_allclose(X @ J @ X, X, atol=1e-9 * max(1.0, np.abs(X).max()) ** 2)
        np.testing.assert_allclose(J @ X, (J @ X).T, atol=1e-9)
        np.testing.assert_allclose(X @ J, (X @ J).T, atol=1e-9)

    def test_pinv_threshold_is_relative_to_the_largest_singular_value(self):
        J = np.diag([1.0, 1e-8])
        np.testing.assert_allclose(pinv(J), np.diag([1.0, 1e8]))
        np.testing.assert_allclose(pinv(J, rtol=1e-6), np.diag([1.0, 0.0]))
        np.testing.assert_array_equal(pinv(np.zeros((2, 3))), np.zeros((3, 2)))

    def test_damped_pinv_known_values(self):
        # sigma / (sigma^2 + eta^2), eq. (32): 2/(4+1) and 0.5/(0.25+1).
        np.testing.assert_allclose(damped_pinv(np.diag([2.0, 0.5]), 1.0), np.diag([0.4, 0.4]))
        np.testing.assert_array_equal(damped_pinv(np.zeros((2, 2)), 1e-3), np.zeros((2, 2)))

    def test_damped_pinv_tends_to_pinv(self, rng):
        J = rng.standard_normal((4, 6))
        np.testing.assert_allclose(damped_pinv(J, 1e-9), np.linalg.pinv(J), atol=1e-12)
        np.testing.assert_allclose(damped_pinv(J, 0.0), np.linalg.pinv(J), atol=1e-12)


    @pytest.mark.parametrize("kernels", [True, False])
    def test_damped_pinv_ignores_zero_rows_at_small_eta(self, kernels):
        # two points out of view: 4 of 8 rows zero. The SVD of all of J had singular values
        # of rounding size (4e-16) that s / eta^2 turned into 440x the result at eta = 1e-9
        rng = np.random.default_rng(1)
        with contextlib.ExitStack() as stack:
            if not kernels:
                stack.enter_context(numpy_reference())
            for _ in range(200):
                J = rng.standard_normal((8, 6)) * rng.uniform(0.1, 1.0, (8, 1))
                J[rng.choice(8, 4, replace=False)] = 0.0
                active = np.abs(J).sum(axis=1) > 0.0
                X = damped_pinv(J, 1e-9)
                np.testing.assert_array_equal(X[:, ~active], 0.0)
                np.testing.assert_allclose(X[:, active], np.linalg.pinv(J[active]), rtol=0.0, atol=1e-9)

class TestContinuousInverse:
    @given(jacobians(max_rows=5), st.data())
    def test_equals_the_pseudo_inverse_at_every_binary_activation(self, J, data):
        k = J.shape[0]
        for bits in itertools.product((0.0, 1.0), repeat=k):
            h = np.array(bits)
            np.testing.assert_allclose(continuous_inverse(J, h), classical(J, h), atol=1e-10)
            np.testing.assert_allclose(continuous_inverse_reference(J, h), classical(J, h), atol=1e-10)

    @given(jacobians(max_rows=7), st.data())
    def test_fast_equals_the_literal_algorithms(self, J, data):
        h = data.draw(activations(J.shape[0]))
        np.testing.assert_allclose(continuous_inverse(J, h), continuous_inverse_reference(J, h), atol=1e-10)

    @given(jacobians(min_rows=2, max_rows=5), st.data())
    def test_is_affine_in_each_activation(self, J, data):
        # Multilinear polynomial (45): with the other rows fixed, linear in h_i.
        h = data.draw(activations(J.shape[0]))
        i = data.draw(st.integers(0, J.shape[0] - 1))
        t = data.draw(st.floats(0.0, 1.0))
        lo, hi, mid = h.copy(), h.copy(), h.copy()
        lo[i], hi[i], mid[i] = 0.0, 1.0, t
        blend = (1 - t) * continuous_inverse(J, lo) + t * continuous_inverse(J, hi)
        np.testing.assert_allclose(continuous_inverse(J, mid), blend, atol=1e-10)

    def test_two_rows_match_remark_5_2(self, rng):
        # J^(+)H = [h1 J1^+, h2 J2^+] + h1 h2 X12 with X12 = J^+ - [J1^+, J2^+] (eqs. (34), (41)).
        J = rng.standard_normal((2, 3))
        h = np.array([0.3, 0.8])
        separate = np.column_stack([np.linalg.pinv(J[:1]), np.linalg.pinv(J[1:])])
        X12 = np.linalg.pinv(J) - separate
        expected = separate * h + h[0] * h[1] * X12
        np.testing.assert_allclose(continuous_inverse(J, h), expected, atol=1e-12)
        np.testing.assert_allclose(coupling_matrices(J)[0b11], X12, atol=1e-12)

    def test_no_jump_along_a_fine_sweep(self, rng):
        # A non-redundant row entering: (HJ)^+ H jumps at h = 0, the continuous inverse does not.
        J = rng.standard_normal((4, 6))
        hs = np.concatenate([[0.0], np.logspace(-12, 0, 1201)])
        steps, jumps = [], []
        for a, b in zip(hs[:-1], hs[1:]):
            ha, hb = np.array([1, 1, 1, a]), np.array([1, 1, 1, b])
            steps.append(np.linalg.norm(continuous_inverse(J, hb) - continuous_inverse(J, ha)) / (b - a))
            jumps.append(np.linalg.norm(classical(J, hb) - classical(J, ha)))
        assert max(steps) < 10.0  # bounded slope: Lipschitz in h
        assert max(jumps) > 0.1  # the classical inverse, on the same sweep, jumps

    def test_cost_follows_the_buffer_not_the_row_count(self, rng):
        # 40 rows with 0/1 activations are a single pseudo-inverse; the literal algorithm refuses.
        J = rng.standard_normal((40, 6))
        h = (rng.random(40) > 0.5).astype(float)
        h[:2] = [0.25, 0.75]
        assert continuous_inverse(J, h).shape == (6, 40)
        with pytest.raises(BufferTooLargeError, match="max_rows=12"):
            continuous_inverse_reference(J, h)

    def test_buffer_cap(self, rng):
        J = rng.standard_normal((6, 6))
        with pytest.raises(BufferTooLargeError, match="6 rows have 0 < h < 1, more than max_buffer=5"):
            continuous_inverse(J, np.full(6, 0.5), max_buffer=5)


class TestProjectors:
    @given(jacobians())
    def test_classical_projector(self, J):
        P = projector(J)
        np.testing.assert_allclose(P, P.T, atol=1e-10)
        np.testing.assert_allclose(P @ P, P, atol=1e-10)
        np.testing.assert_allclose(J @ P, 0.0, atol=1e-9)
        assert np.linalg.matrix_rank(P, tol=1e-8) == J.shape[1] - np.linalg.matrix_rank(J)

    @given(jacobians(), generators())
    def test_norm_projector(self, J, rng):
        e = rng.standard_normal(J.shape[0])
        P = norm_projector(J, e)
        n = J.shape[1]
        np.testing.assert_allclose(P, P.T, atol=1e-12)
        np.testing.assert_allclose(P @ P, P, atol=1e-10)
        assert np.linalg.matrix_rank(P, tol=1e-8) >= n - 1
        J_norm = e @ J / np.linalg.norm(e)  # eq. (5)
        np.testing.assert_allclose(J_norm @ P, 0.0, atol=1e-9 * max(1.0, np.linalg.norm(J_norm)))

    def test_norm_projector_is_rank_n_minus_1_when_the_task_is_full_rank(self, rng):
        J = rng.standard_normal((8, 6))
        assert np.linalg.matrix_rank(norm_projector(J, rng.standard_normal(8))) == 5
        assert np.linalg.matrix_rank(projector(J), tol=1e-10) == 0

    def test_singular_set_returns_the_identity(self, rng):
        J = rng.standard_normal((8, 6))
        np.testing.assert_array_equal(norm_projector(J, np.zeros(8)), np.eye(6))
        e = np.linalg.svd(J)[0][:, -1]  # left null space: J^T e = 0
        np.testing.assert_array_equal(norm_projector(J, e), np.eye(6))

    def test_switched_projector_blends(self, rng):
        J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
        e_unit = e / np.linalg.norm(e)
        np.testing.assert_allclose(switched_projector(J, 2.0 * e_unit, 0.1, 1.0), norm_projector(J, e_unit))
        np.testing.assert_allclose(switched_projector(J, 0.05 * e_unit, 0.1, 1.0), projector(J), atol=1e-12)
        lam = switching_weight(0.4, 0.1, 1.0)
        expected = lam * norm_projector(J, e_unit) + (1 - lam) * projector(J)
        np.testing.assert_allclose(switched_projector(J, 0.4 * e_unit, 0.1, 1.0), expected, atol=1e-12)


RTOL_CALLS = {
    "continuous_inverse": lambda J, rtol: continuous_inverse(J, rtol=rtol),
    "continuous_inverse_reference": lambda J, rtol: continuous_inverse_reference(J, rtol=rtol),
    "coupling_matrices": lambda J, rtol: coupling_matrices(J, rtol),
    "projector": lambda J, rtol: projector(J, rtol),
    "switched_projector": lambda J, rtol: switched_projector(J, np.ones(J.shape[0]), 0.1, 0.3, rtol),
}


class TestArguments:
    @pytest.mark.parametrize("call", RTOL_CALLS.values(), ids=RTOL_CALLS)
    @pytest.mark.parametrize(
        ("rtol", "match"),
        [(-1.0, r"rtol must be >= 0; got -1\.0"), ("a", "rtol must be a real number; got 'a'"),
         (np.nan, "rtol must be finite; got nan")],
    )
    def test_every_public_rtol_is_checked_as_pinv_does(self, call, rtol, match, rng):
        J = rng.standard_normal((3, 6))
        with pytest.raises(DomainError, match=match):
            call(J, rtol)
        with pytest.raises(DomainError, match=match):
            pinv(J, rtol)

    @pytest.mark.parametrize("value", ["a", 2.7, 3.0, True, -1, None])
    def test_max_buffer_is_an_integer_at_least_0(self, value, rng):
        J = rng.standard_normal((3, 6))
        with pytest.raises(DomainError, match=re.escape(f"max_buffer must be an integer >= 0; got {value!r}")):
            continuous_inverse(J, [1.0, 0.5, 0.5], max_buffer=value)

    def test_max_buffer_takes_numpy_integers_but_not_integral_floats(self, rng):
        J, h = rng.standard_normal((3, 6)), np.array([1.0, 0.5, 0.5])
        np.testing.assert_array_equal(continuous_inverse(J, h, max_buffer=np.int64(2)), continuous_inverse(J, h))
        with pytest.raises(DomainError, match=r"max_buffer must be an integer >= 0; got 2\.0"):
            continuous_inverse(J, h, max_buffer=2.0)

    def test_max_rows_is_an_integer(self, rng):
        with pytest.raises(DomainError, match="max_rows must be an integer >= 0; got 'a'"):
            continuous_inverse_reference(rng.standard_normal((3, 6)), max_rows="a")


ALL_OPERATORS = {
    "pinv": lambda J, e, h: pinv(J),
    "damped_pinv": lambda J, e, h: damped_pinv(J, 1e-3),
    "continuous_inverse": lambda J, e, h: continuous_inverse(J, h),
    "continuous_inverse_reference": lambda J, e, h: continuous_inverse_reference(J, h),
    "coupling_matrices": lambda J, e, h: coupling_matrices(J),
    "projector": lambda J, e, h: projector(J),
    "norm_projector": lambda J, e, h: norm_projector(J, e),
    "switched_projector": lambda J, e, h: switched_projector(J, e, 0.1, 0.3),
}


class TestAcceptedData:
    """Every operator inherits the checks of qpvfs.validation: real, finite, in range."""

    @pytest.mark.parametrize("call", ALL_OPERATORS.values(), ids=ALL_OPERATORS)
    def test_complex_input_is_refused_not_truncated(self, call, rng):
        J, e, h = rng.standard_normal((3, 6)), rng.standard_normal(3), np.array([1.0, 0.5, 0.0])
        with pytest.raises(DomainError, match=r"J must be a real number or an array of real numbers; got array\(\[\[.*j"):
            call(J + 0.5j, e, h)
        with pytest.raises(DomainError, match="J must be a real number or an array of real numbers"):
            call(J.astype(complex), e, h)  # a zero imaginary part is refused too: the type is wrong
        if call in (ALL_OPERATORS["norm_projector"], ALL_OPERATORS["switched_projector"]):
            with pytest.raises(DomainError, match="e must be a real number"):
                call(J, e * 1j, h)
        if call in (ALL_OPERATORS["continuous_inverse"], ALL_OPERATORS["continuous_inverse_reference"]):
            with pytest.raises(DomainError, match="h must be a real number"):
                call(J, e, h + 0j)

    @pytest.mark.parametrize("call", ALL_OPERATORS.values(), ids=ALL_OPERATORS)
    def test_a_jacobian_without_columns_is_a_shape_error(self, call):
        with pytest.raises(ShapeError, match=r"J must have at least one column \(n >= 1 degrees of freedom\); "
                                             r"got shape \(3, 0\)"):
            call(np.zeros((3, 0)), np.zeros(3), np.ones(3))

    @pytest.mark.parametrize("call", ALL_OPERATORS.values(), ids=ALL_OPERATORS)
    @pytest.mark.parametrize("value, match", [
        ([[True, False]], "J must be a real number or an array of real numbers; got \\[\\[True, False\\]\\]"),
        ([["1", "2"]], "J must be a real number or an array of real numbers; got \\[\\['1', '2'\\]\\]"),
        ([[1.0, None]], "J must be a real number"),
        ([[1.0, 2.0], [3.0]], "J must be a real number"),
        ([[1e51, 0.0]], r"J must have entries of magnitude at most 1e\+50 \(MAX_MAGNITUDE\); found 1e\+51 at index \(0, 0\)"),
        ([[1e-310, 0.0]], r"J must be zero or have its largest entry at least 1e-50 in magnitude \(MIN_SCALE\); "
                          r"its largest is 1e-310"),
    ])
    def test_bools_strings_objects_and_out_of_range_magnitudes_are_refused(self, call, value, match):
        with pytest.raises(DomainError, match=match):
            call(value, np.ones(1), np.ones(1))

    @pytest.mark.parametrize("call", [pinv, projector, continuous_inverse, continuous_inverse_reference])
    def test_a_subnormal_jacobian_is_refused_not_nan(self, call, rng):
        # J * 1e-310 gave NaN: LAPACK's SVD of a subnormal matrix, then 1/sigma overflowing.
        with pytest.raises(DomainError, match=r"\(MIN_SCALE\); its largest is"):
            call(1e-310 * rng.standard_normal((4, 6)))

    def test_the_range_ends_are_accepted_and_exact_where_scaling_is(self, rng):
        J = rng.standard_normal((4, 6))
        J /= np.abs(J).max()
        for c in (2.0**-166, 2.0**166):  # about 1e-50 and 1e50: pinv(cJ) = pinv(J) / c
            np.testing.assert_allclose(pinv(c * J) * c, pinv(J), rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(projector(c * J), projector(J), atol=1e-14)
            np.testing.assert_allclose(continuous_inverse(c * J, [1, 0.5, 0.2, 0]) * c,
                                       continuous_inverse(J, [1, 0.5, 0.2, 0]), rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(pinv(np.zeros((2, 3))), np.zeros((3, 2)))

    def test_a_damping_below_min_scale_is_refused(self, rng):
        with pytest.raises(DomainError, match=r"eta must be 0 or at least 1e-50 \(MIN_SCALE\); got 1e-200"):
            damped_pinv(rng.standard_normal((2, 3)), 1e-200)
        J = np.diag([1.0, 0.0])  # a zero singular value: 0 / (0 + eta^2) stays 0 down to MIN_SCALE
        np.testing.assert_array_equal(damped_pinv(J, 1e-50), np.diag([1.0, 0.0]))

    @pytest.mark.filterwarnings("ignore::RuntimeWarning")
    def test_a_kept_singular_value_whose_inverse_overflows_raises(self):
        with pytest.raises(QpvfsError, match=r"pinv\(J\) is not finite in float64: .* rtol=0.0 .*raise rtol"):
            pinv(np.diag([1.0, 1e-320]), rtol=0.0)

    def test_no_rows_is_a_task_with_nothing_to_invert(self):
        np.testing.assert_array_equal(pinv(np.zeros((0, 3))), np.zeros((3, 0)))
        np.testing.assert_array_equal(continuous_inverse(np.zeros((0, 3))), np.zeros((3, 0)))
        for P in (projector(np.zeros((0, 3))), norm_projector(np.zeros((0, 3)), []),
                  switched_projector(np.zeros((0, 3)), [], 0.1, 0.3)):
            np.testing.assert_array_equal(P, np.eye(3))


class TestNormProjectorScale:
    """The zero test ||J^T e|| <= NORM_RTOL ||J||_F ||e|| is scale-invariant, in fact too."""

    @pytest.mark.parametrize("scale", [1e-200, 1e-300, 5e-324, 1e50])
    def test_a_tiny_or_huge_error_keeps_rank_n_minus_1(self, scale, rng):
        # 1e-200 e: e^T J J^T e underflowed to 0 <= floor = 0, and P_||e|| was I (rank n).
        J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
        e /= np.abs(e).max()
        P = norm_projector(J, scale * e)
        if scale == 5e-324:  # the smallest subnormal: e is rounded to 0 or +-5e-324
            e = (scale * e) / 5e-324
        np.testing.assert_allclose(P, norm_projector(J, e), atol=1e-15)
        assert np.linalg.matrix_rank(P) == 5

    def test_power_of_two_scales_give_the_same_bits(self, rng):
        J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
        P = norm_projector(J, e)
        for a, b in [(-160, -900), (160, 160), (-166, 1)]:
            np.testing.assert_array_equal(norm_projector(np.ldexp(J, a), np.ldexp(e, b)), P)

    def test_only_a_truly_zero_j_transpose_e_is_zero(self, rng):
        J = rng.standard_normal((8, 6))
        e = np.linalg.svd(J)[0][:, -1]  # J^T e = 0 up to rounding, at every scale
        for scale in (1.0, 1e-200, 1e40):
            np.testing.assert_array_equal(norm_projector(J, scale * e), np.eye(6))
        for scale in (1e-45, 1e45):
            np.testing.assert_array_equal(norm_projector(scale * J, e), np.eye(6))


@pytest.mark.parametrize("reference", [False, True], ids=["kernels", "numpy"])
@pytest.mark.parametrize("eta", [1e-9, 1e-6, 1e-2])
def test_the_damped_inverse_of_a_rank_deficient_task_is_the_exact_one(reference, eta):
    """Regression: a 5 x 7 task of rank 3 has two singular values of rounding size; as
    s / (s^2 + eta^2) they added up to 7.5e-5 (eta = 1e-6) of noise to (31)-(32). The exact
    damped inverse of J = U_3 S V_3^T is V_3 diag(s / (s^2 + eta^2)) U_3^T."""
    rng = np.random.default_rng(12)
    U, _ = np.linalg.qr(rng.standard_normal((5, 3)))
    V, _ = np.linalg.qr(rng.standard_normal((7, 3)))
    s = np.array([2.0, 1.0, 0.3])
    exact = V @ np.diag(s / (s * s + eta * eta)) @ U.T
    with numpy_reference() if reference else contextlib.nullcontext():
        np.testing.assert_allclose(damped_pinv(U @ np.diag(s) @ V.T, eta), exact, atol=1e-12 * np.abs(exact).max())
