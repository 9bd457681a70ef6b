"""Activation buffer (000 eq. (48)), switching weight (003 (25)-(26)), adaptive gain (003 (30))."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from qpvfs import DomainError, ShapeError, adaptive_gain, border_activation, switching_weight, transient

BOUNDS = (-0.4, 0.4, -0.3, 0.3)


class TestTransient:
    def test_known_values(self):
        # f(0) = 1, f(eps) = 0, and at eps/2 the tanh argument is 2 - 2 = 0.
        assert transient(0.0, 0.1) == 1.0
        assert transient(0.1, 0.1) == 0.0
        assert transient(0.05, 0.1) == pytest.approx(0.5, abs=1e-15)

    def test_extension_outside_the_buffer(self):
        np.testing.assert_array_equal(transient(np.array([-1.0, -1e-9, 0.1, 3.0]), 0.1), [1, 1, 0, 0])

    @given(st.floats(0.0, 1.0), st.floats(1e-3, 10.0))
    def test_antisymmetry(self, u, eps):
        # eps/x - 1/(1 - x/eps) changes sign under x -> eps - x, and tanh is odd.
        x = u * eps
        assert transient(x, eps) + transient(eps - x, eps) == pytest.approx(1.0, abs=1e-12)

    def test_monotone_and_flat_at_both_ends(self):
        x = np.linspace(0.0, 0.1, 10001)
        f = transient(x, 0.1)
        assert np.all(np.diff(f) <= 1e-15)
        # C-infinity junction: the first step away from each end moves f by far less than a linear ramp.
        assert 1.0 - f[1] < 1e-20 and f[-2] < 1e-20

    def test_full_relative_precision_near_the_outer_edge(self):
        # 1/2 (1 + tanh a) rounds to multiples of 2^-54 there: h flickered between 0 and
        # 5.5e-17 (seed000_exp2). f = e^(2a) / (1 + e^(2a)) ~ e^(2a) for a << 0, with
        # 2a = 2 eps/x - 2/(1 - x/eps) computed here in exact fractions before the exp.
        from fractions import Fraction
        from math import exp

        eps = 0.1
        for x in (0.095, 0.097, 0.099):
            two_a = float(2 * Fraction(eps) / Fraction(x) - 2 / (1 - Fraction(x) / Fraction(eps)))
            exact = exp(two_a) / (1.0 + exp(two_a))
            assert 0.0 < exact < 1e-16
            assert transient(x, eps) == pytest.approx(exact, rel=1e-12)
        f = transient(np.linspace(0.09, 0.099, 200), eps)  # f(0.099) ~ 1e-86
        assert np.all(f > 0) and np.all(np.diff(f) < 0)  # strictly decreasing, no plateau at 0 before underflow

    def test_rejects_a_nonpositive_width(self):
        with pytest.raises(DomainError, match="eps must be > 0"):
            transient(0.1, 0.0)

    def test_rejects_nan_and_non_numbers_but_follows_the_extension_at_infinity(self):
        with pytest.raises(DomainError, match="x must not be NaN; found nan$"):
            transient(np.nan, 1.0)
        with pytest.raises(DomainError, match=r"x must not be NaN; found nan at index \(1,\)"):
            transient(np.array([0.5, np.nan]), 1.0)
        with pytest.raises(DomainError, match="x must be a real number or an array of real numbers; got 'a'"):
            transient("a", 1.0)
        np.testing.assert_array_equal(transient(np.array([-np.inf, np.inf]), 1.0), [1.0, 0.0])


class TestBorderActivation:
    def test_inside_outside_and_both_rows_equal(self):
        s = np.array([0.0, 0.0, 0.5, 0.0, 0.0, -0.35, 0.39, 0.0])
        h = border_activation(s, BOUNDS, 0.05)
        np.testing.assert_array_equal(h[0::2], h[1::2])
        np.testing.assert_array_equal(h[0::2][:3], [1.0, 0.0, 0.0])
        assert 0.0 < h[6] < 1.0

    def test_buffer_value_is_the_transient(self):
        # x at x_max - eps/2: depth eps/2 into the buffer, h = f_eps(eps/2) = 1/2.
        h = border_activation([0.4 - 0.025, 0.0], BOUNDS, 0.05)
        np.testing.assert_allclose(h, [0.5, 0.5], atol=1e-15)
        # Same on the left border.
        np.testing.assert_allclose(border_activation([-0.4 + 0.025, 0.0], BOUNDS, 0.05), [0.5, 0.5], atol=1e-15)

    def test_min_of_the_two_axes(self):
        x, y = 0.4 - 0.01, 0.3 - 0.03
        h = border_activation([x, y], BOUNDS, (0.05, 0.04))
        assert h[0] == pytest.approx(min(transient(0.04, 0.05), transient(0.02, 0.04)))

    def test_rejects_odd_length_and_wide_buffers(self):
        with pytest.raises(ShapeError, match="even length"):
            border_activation([0.0, 0.0, 0.1], BOUNDS, 0.05)
        with pytest.raises(DomainError, match="eps_y must be at most half"):
            border_activation([0.0, 0.0], BOUNDS, (0.05, 0.5))
        with pytest.raises(ShapeError, match="bounds must have length 4"):
            border_activation([0.0, 0.0], (0, 1), 0.05)

    def test_rejects_unordered_bounds_before_the_widths(self):
        with pytest.raises(DomainError, match=r"bounds must satisfy x_min < x_max and y_min < y_max; "
                                              r"got \(0\.4, -0\.4, -0\.3, 0\.3\)"):
            border_activation([0.0, 0.0], (0.4, -0.4, -0.3, 0.3), 0.05)
        with pytest.raises(DomainError, match="bounds must satisfy"):
            border_activation([0.0, 0.0], (-0.4, 0.4, 0.3, 0.3), 0.05)

    def test_eps_is_one_width_or_two(self):
        np.testing.assert_array_equal(border_activation([0.39, 0.0], BOUNDS, [0.05]),
                                      border_activation([0.39, 0.0], BOUNDS, 0.05))
        with pytest.raises(ShapeError, match="eps must have length 2; got length 3"):
            border_activation([0.0, 0.0], BOUNDS, (0.05, 0.05, 0.05))
        with pytest.raises(DomainError, match="eps must be a real number or an array of real numbers; got 'a'"):
            border_activation([0.0, 0.0], BOUNDS, "a")


class TestSwitchingWeight:
    def test_exact_at_the_thresholds_and_half_at_the_midpoint(self):
        assert switching_weight(0.1, 0.1, 0.5) == 0.0
        assert switching_weight(0.5, 0.1, 0.5) == 1.0
        # sigmoid(mid) = 1/2 and lambda_0 = 1 - lambda_1, so the normalised weight is 1/2.
        assert switching_weight(0.3, 0.1, 0.5) == pytest.approx(0.5, abs=1e-15)

    @pytest.mark.parametrize("threshold", [0.1, 0.5])
    def test_continuous_at_each_threshold(self, threshold):
        d = 1e-9
        jump = abs(switching_weight(threshold + d, 0.1, 0.5) - switching_weight(threshold - d, 0.1, 0.5))
        assert jump < 1e-6  # the unnormalised sigmoid (26) jumps by 1/(1 + e^6) = 2.5e-3

    def test_monotone(self):
        values = [switching_weight(x, 0.1, 0.5) for x in np.linspace(0.0, 1.0, 1001)]
        assert np.all(np.diff(values) >= 0.0)

    def test_rejects_bad_thresholds(self):
        with pytest.raises(DomainError, match="e0 must be smaller than e1"):
            switching_weight(0.2, 0.5, 0.5)
        with pytest.raises(DomainError, match="norm_e must be >= 0"):
            switching_weight(-0.1, 0.1, 0.5)


class TestAdaptiveGain:
    def test_limits(self):
        # beta = 1 - lambda + ||e|| lambda: 1 below e0, ||e|| above e1 (003 eq. (30)).
        assert adaptive_gain(0.05, 0.1, 0.5) == 1.0
        assert adaptive_gain(0.8, 0.1, 0.5) == 0.8
        assert adaptive_gain(0.3, 0.1, 0.5) == pytest.approx(1.0 - 0.5 + 0.3 * 0.5)

    def test_rejects_a_norm_that_is_not_a_number(self):
        with pytest.raises(DomainError, match="norm_e must be a real number; got 'x'"):
            adaptive_gain("x", 0.1, 0.5)


@pytest.mark.parametrize("call, match", [
    (lambda: transient(0.5j, 1.0), "x must be a real number or an array of real numbers; got 0.5j"),
    (lambda: transient([0.1, 0.2 + 0j], 1.0), "x must be a real number or an array of real numbers"),
    (lambda: transient(0.5, 1 + 0j), "eps must be a real number"),
    (lambda: border_activation([0.1j, 0.0], (-1, 1, -1, 1), 0.1), "s must be a real number"),
    (lambda: border_activation([0.1, 0.0], (-1j, 1, -1, 1), 0.1), "bounds must be a real number"),
    (lambda: border_activation([0.1, 0.0], (-1, 1, -1, 1), [0.1j]), "eps must be a real number"),
    (lambda: switching_weight(0.2 + 0j, 0.1, 0.3), "norm_e must be a real number"),
    (lambda: switching_weight(True, 0.1, 0.3), "norm_e must be a real number; got True"),
    (lambda: adaptive_gain("0.2", 0.1, 0.3), "norm_e must be a real number; got '0.2'"),
    (lambda: adaptive_gain(1e60, 0.1, 0.3), r"norm_e must be of magnitude at most 1e\+50 \(MAX_MAGNITUDE\)"),
])
def test_complex_strings_bools_and_huge_values_are_refused(call, match):
    with pytest.raises(DomainError, match=match):
        call()
