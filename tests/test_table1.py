"""Seed 000 Table I reproduced by measurement, and the behaviour of (19) and (21) behind it."""

import numpy as np
import pytest

from qpvfs.classify import (
    JACOBIAN_CLASSES,
    TABLE_I,
    TABLE_I_LAWS,
    activation_sweep,
    classify,
    decoupled,
    redundant,
    verdict,
)
from qpvfs.laws import get_law


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_measured_verdicts_equal_table_1(seed):
    measured = classify(seed=seed)
    for law in TABLE_I_LAWS:
        got = {cls: verdict(rate) for cls, rate in measured[law].items()}
        assert got == TABLE_I[law], law


def test_jacobian_classes_have_their_defining_property(rng):
    J, row = decoupled(rng)
    others = np.delete(J, row, axis=0)
    np.testing.assert_allclose(J[row] @ np.linalg.pinv(others), 0.0, atol=1e-12)  # (13a)
    np.testing.assert_allclose(others @ np.linalg.pinv(J[row : row + 1]), 0.0, atol=1e-12)  # (13b)
    J, row = redundant(rng)
    assert np.linalg.matrix_rank(J) == 4 < J.shape[0]  # redundant input
    assert np.linalg.matrix_rank(np.delete(J, row, axis=0)) == 3  # the swept row is not redundant
    for make in JACOBIAN_CLASSES.values():
        J, _ = make(rng)
        np.testing.assert_allclose(np.linalg.norm(J, axis=1), 1.0)


def test_damping_smooths_only_a_narrow_band_of_h(rng):
    # 000 Sec. IV-D and Fig. 1: with eta = 1e-6, (19) equals (18) outside h in ~[1e-9, 1e-3].
    J, row = rng.standard_normal((4, 6)), 3
    e = rng.standard_normal(4)
    hs = np.array([1.0, 1e-2, 1e-9 * 1e-3, 0.0])
    dls = activation_sweep(get_law("dls", eta=1e-6), J, e, row, hs)
    no = activation_sweep(get_law("no_approx"), J, e, row, hs)
    np.testing.assert_allclose(dls[:2], no[:2], atol=1e-6)  # above the band: the plain inverse
    np.testing.assert_allclose(dls[2], dls[3], atol=1e-6)  # below it: already the h = 0 law
    assert np.linalg.norm(dls[1] - dls[2]) > 0.1  # the whole jump happens inside the band


def test_approx_error_is_ill_conditioned(rng):
    # (21): (HJ)^+ grows as 1/h and H^ does not compensate it.
    J, e = rng.standard_normal((4, 6)), rng.standard_normal(4)
    law = get_law("approx_error")
    small = law(J, e, np.array([1.0, 1.0, 1.0, 1e-9]))
    assert np.linalg.norm(small) > 1e6 * np.linalg.norm(law(J, e))
