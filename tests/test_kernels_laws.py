"""The compiled laws and operators (qpvfs.kernels) against their numpy reference.

Every closed-form law and public operator is run on both paths, per call, on seeded random
inputs and on the inputs the closed loop passes to the law in every bundled scenario; they
agree to 1e-12 of the size of each result (the projector's size is 1, the secondary part's
that of g), and raise the same errors.
"""

import re
import zlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import activations, fuzz_settings, jacobians

from qpvfs import (
    continuous_inverse,
    damped_pinv,
    norm_projector,
    pinv,
    projector,
    switched_projector,
)
from qpvfs.compiled import compiled, numpy_reference
from qpvfs.errors import BufferTooLargeError, QpvfsError
from qpvfs.kernels import linalg
from qpvfs.laws import LAWS, get_law
from qpvfs.scenario import bundled_scenarios, load_scenario
from qpvfs.simulate import ClosedLoop

TOL = 1e-12
#: iterations recorded per closed-form run of each bundled scenario
RECORDED = 200


def _close(fast, ref, scale=None):
    """|fast - ref| <= TOL * scale, scale the size of ``ref`` by default."""
    fast, ref = np.asarray(fast), np.asarray(ref)
    assert fast.shape == ref.shape
    scale = np.abs(ref).max(initial=0.0) if scale is None else scale
    assert np.abs(fast - ref).max(initial=0.0) <= TOL * scale, (fast, ref)


def _laws(name, **params):
    """(compiled, reference) instances of the law ``name``."""
    with numpy_reference():
        reference = get_law(name, **params)
    return get_law(name, **params), reference


def assert_same_command(fast_law, ref_law, J, e, h, g):
    fast, ref = fast_law.command_unchecked(J, e, h, g), ref_law.command_unchecked(J, e, h, g)
    _close(fast.main, ref.main)
    _close(fast.projector, ref.projector, 1.0)
    _close(fast.secondary, ref.secondary, 0.0 if g is None else np.abs(g).max(initial=0.0))
    np.testing.assert_array_equal(fast.qdot, fast.main + fast.secondary)


def _random_case(rng, k, n, kind):
    """(J, e, h, g): J well conditioned, rank deficient or with zero rows; h with exact 0 and 1
    and buffer values."""
    J = rng.standard_normal((k, n))
    if kind == "rank_deficient" and min(k, n) > 1:
        r = int(rng.integers(1, min(k, n)))
        J = rng.standard_normal((k, r)) @ rng.standard_normal((r, n))
    elif kind == "zero_rows" and k:
        J[rng.integers(0, k, size=max(1, k // 3))] = 0.0
    h = rng.choice([0.0, 1.0, 1.0, 1.0, rng.uniform(0.05, 0.95)], size=k)
    return J, rng.standard_normal(k), h, rng.standard_normal(n)


SHAPES = [(8, 6), (4, 6), (16, 7), (6, 6), (12, 6), (3, 7), (5, 1), (1, 1), (0, 6), (2, 2)]
PARAMS = {"dls": [{"eta": 1e-6}, {"eta": 0.3}], "classical": [{}, {"gain_schedule": "norm"}],
          "continuous": [{"gain": 0.8}], "norm_switched": [{"e0": 0.5, "e1": 3.0}],
          "large_projection": [{"e0": 0.5, "e1": 3.0}, {"e0": 10.0, "e1": 20.0}],
          "large_projection_adaptive": [{"e0": 0.5, "e1": 3.0}]}


@pytest.mark.parametrize("name", list(LAWS))
@pytest.mark.parametrize("kind", ["well_conditioned", "rank_deficient", "zero_rows"])
def test_each_law_equals_its_reference_on_random_inputs(name, kind):
    rng = np.random.default_rng(zlib.crc32(f"{name} {kind}".encode()))
    for params in PARAMS.get(name, [{}]):
        fast, ref = _laws(name, **params)
        for k, n in SHAPES:
            for _ in range(6):
                J, e, h, g = _random_case(rng, k, n, kind)
                assert_same_command(fast, ref, J, e, h, g)
                assert_same_command(fast, ref, J, e, np.ones(k), None)


@pytest.mark.parametrize("name", list(LAWS))
def test_each_law_equals_its_reference_at_binary_and_zero_activation(name, rng):
    fast, ref = _laws(name)
    J, e, g = rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)
    for h in (np.zeros(8), np.ones(8), np.r_[np.ones(4), np.zeros(4)], np.r_[np.zeros(7), 1.0]):
        assert_same_command(fast, ref, J, e, h, g)
    assert_same_command(fast, ref, np.zeros((8, 6)), e, np.ones(8), g)  # a zero task
    assert_same_command(fast, ref, J, np.zeros(8), np.ones(8), g)  # e = 0


def _recorded_inputs():
    """(scenario, run, law, [(J, e, h, g), ...]) for every closed-form run of every bundled
    scenario: the first RECORDED iterations of its closed loop."""
    out = []
    for name, _ in bundled_scenarios():
        scenario = load_scenario(name)
        for run in () if scenario.levels else scenario.runs:  # a stack's levels call no single-task law
            if run.formulation != "closed_form":
                continue
            with numpy_reference():  # its step reads loop.law.command_unchecked at every call
                loop = ClosedLoop(scenario, run, min(scenario.iterations, RECORDED))
            calls, inner = [], loop.law.command_unchecked

            def spy(J, e, h, g, context=None, calls=calls, inner=inner):
                calls.append((J.copy(), e.copy(), h.copy(), None if g is None else g.copy()))
                return inner(J, e, h, g, context)

            loop.law.command_unchecked = spy
            try:
                for i in range(loop.iterations):
                    loop.step(i)
            except QpvfsError:
                pass
            assert calls, f"{name}/{run.label}: no call recorded"
            out.append((name, run, calls))
    return out


@pytest.fixture(scope="module")
def recorded():
    return _recorded_inputs()


def test_the_recording_covers_every_law_and_the_buffer(recorded):
    assert {run.law for _, run, _ in recorded} >= set(LAWS) - {"approx_error", "approx_jacobian"}
    h = np.concatenate([call[2] for _, _, calls in recorded for call in calls])
    assert ((h > 0) & (h < 1)).any() and (h == 0).any() and (h < 1e-100).any()


def test_every_run_law_equals_its_reference_on_its_recorded_inputs(recorded):
    for name, run, calls in recorded:
        fast, ref = _laws(run.law, **run.params)
        for J, e, h, g in calls:
            assert_same_command(fast, ref, J, e, h, g)


@pytest.mark.parametrize("name", list(LAWS))
def test_every_law_equals_its_reference_on_inputs_recorded_from_other_runs(recorded, name):
    fast, ref = _laws(name)
    for _, _, calls in recorded:
        for J, e, h, g in calls[::10]:
            assert_same_command(fast, ref, J, e, h, g)


def test_the_norm_law_is_its_reference_to_the_last_bit(recorded):
    # (8) is unstable at e = 0: a run amplifies any rounding difference (the committed
    # reports of seed 003 hold its metrics), so its kernel takes numpy's BLAS products.
    fast, ref = _laws("norm")
    for _, run, calls in recorded:
        for J, e, h, g in calls:
            a, b = fast.command_unchecked(J, e, h, g), ref.command_unchecked(J, e, h, g)
            np.testing.assert_array_equal(a.qdot, b.qdot)
            np.testing.assert_array_equal(a.projector, b.projector)


class TestOperators:
    @pytest.mark.parametrize(("k", "n"), SHAPES)
    @pytest.mark.parametrize("kind", ["well_conditioned", "rank_deficient", "zero_rows"])
    def test_the_public_operators_equal_their_reference(self, k, n, kind):
        rng = np.random.default_rng(k * 31 + n)
        for _ in range(5):
            J, e, h, _ = _random_case(rng, k, n, kind)
            fast = [pinv(J), damped_pinv(J, 0.1), damped_pinv(J, 0.0), continuous_inverse(J, h),
                    projector(J), norm_projector(J, e), switched_projector(J, e, 0.5, 3.0),
                    pinv(J, rtol=0.01)]
            with numpy_reference():
                ref = [pinv(J), damped_pinv(J, 0.1), damped_pinv(J, 0.0), continuous_inverse(J, h),
                       projector(J), norm_projector(J, e), switched_projector(J, e, 0.5, 3.0),
                       pinv(J, rtol=0.01)]
            for a, b, scale in zip(fast, ref, [None] * 4 + [1.0] * 3 + [None]):
                _close(a, b, scale)

    def test_each_factorisation_is_taken_only_where_it_is_certified(self, rng):
        def paths(A, rtol=None):
            """(QR certified, QR or Jacobi SVD certified), and the latter's A^+ and projector."""
            k, n = A.shape
            p, q = max(k, n), min(k, n)
            rtol = linalg.default_rtol(k, n) if rtol is None else rtol
            T, tau = np.empty((q, p)), np.empty(q)
            linalg._householder(A, np.arange(k), k, T, tau)
            by_qr = linalg._r_inverse(T, q, rtol, np.zeros((q, p)))
            out, P = np.zeros((n, k)), np.zeros((n, n))
            return by_qr, linalg.factored_pinv_into(A, np.arange(k), k, rtol, 1.0, out, P), out, P

        U, _ = np.linalg.qr(rng.standard_normal((8, 6)))
        V, _ = np.linalg.qr(rng.standard_normal((6, 6)))
        eps = np.finfo(float).eps
        cases = [  # singular values, QR certified, QR or Jacobi certified
            (np.geomspace(1.0, 1e-1, 6), True, True), (np.geomspace(1.0, 1 / 300, 6), True, True),
            (np.geomspace(1.0, 1 / 3e3, 6), False, False),  # kappa beyond KAPPA_QR: gesdd
            (np.r_[np.geomspace(1.0, 1e-2, 5), eps / 10], False, True),  # rank 5, clearly cut
            (np.r_[np.geomspace(1.0, 1e-2, 5), 0.0], False, True),
            (np.r_[np.geomspace(1.0, 1e-2, 5), 3 * 8 * eps], False, False),  # near the cut: gesdd
            (np.r_[np.geomspace(1.0, 1e-2, 4), 1e-30, 0.0], False, True),  # rank 4
            (np.geomspace(1.0, 1e-20, 6), False, False),
        ]
        for s, qr, factored in cases:
            for A in ((U * s) @ V.T, ((U * s) @ V.T).T.copy()):
                by_qr, certified, X, P = paths(A)
                assert (by_qr, certified) == (qr, factored), s
                if certified:  # the reference's A^+ and P = A^+ A to 1e-12
                    with numpy_reference():
                        _close(X, pinv(A))
                        _close(P, np.eye(A.shape[1]) - projector(A), 1.0)
        A = (U * np.geomspace(1.0, 0.1, 6)) @ V.T
        assert paths(A, 0.01)[0] and not paths(A, 0.2)[1]  # rtol kappa_F <= 1/2 certifies the rank
        A[:, 2] = 0.0  # a zero column: no QR, the Jacobi SVD of rank 5
        assert paths(A)[:2] == (False, True)

    @pytest.mark.parametrize("scale", [1e-200, 1e-15])
    def test_rows_near_the_cut_take_the_references_svd_to_the_last_bit(self, rng, scale):
        # rows of h near 0 (the buffer's outer edge) put singular values near the rank cut,
        # where the reference's gesdd rounding decides the rank: its gesdd and BLAS products;
        # rows far below the cut (1e-200) are cut by the Jacobi SVD too: the same rank
        J = rng.standard_normal((4, 6)) * np.array([[1.0], [1.0], [scale], [scale]])
        e, h = rng.standard_normal(4), np.array([1.0, 0.5, scale, 1.0])
        with numpy_reference():
            ref = [pinv(J), projector(J), get_law("no_approx").command(J, e, h).projector]
        fast = [pinv(J), projector(J), get_law("no_approx").command(J, e, h).projector]
        for a, b in zip(fast, ref):
            if scale == 1e-15:
                np.testing.assert_array_equal(a, b)
            else:
                _close(a, b, None if a.shape == (6, 4) else 1.0)

    def test_the_same_errors(self, rng):
        J, h = rng.standard_normal((8, 6)), np.r_[np.full(4, 0.5), np.ones(4)]
        for call in (lambda: continuous_inverse(J, h, max_buffer=3),
                     lambda: get_law("continuous", max_buffer=3)(J, np.ones(8), h)):
            with pytest.raises(BufferTooLargeError, match="4 rows have 0 < h < 1, more than max_buffer=3"):
                call()
        for kernels in (True, False):  # a kept singular value 1e-320 overflows its inverse
            with pytest.raises(QpvfsError, match=r"pinv\(J\) is not finite in float64: J has a singular value kept by rtol=0.0"):
                if kernels:
                    pinv(np.diag([1.0, 1e-320]), rtol=0.0)
                else:
                    with numpy_reference():
                        pinv(np.diag([1.0, 1e-320]), rtol=0.0)


@pytest.mark.parametrize("name", ["norm", "norm_switched", "large_projection"])
def test_an_overflowing_norm_task_raises_the_references_error(name):
    # unchecked inputs beyond MAX_MAGNITUDE: the kernel declines, the reference raises
    fast, ref = _laws(name, e0=0.0, e1=1e-3) if name != "norm" else _laws(name)
    J, e = np.full((2, 2), 1e200), np.array([1e10, 1.0])
    with pytest.raises(QpvfsError) as expected:
        ref.command_unchecked(J, e, np.ones(2), None)
    with pytest.raises(type(expected.value), match=re.escape(str(expected.value))):
        fast.command_unchecked(J, e, np.ones(2), None)


EPS = np.finfo(float).eps


def _kappa(A):
    """sigma_1 / sigma_r of A over its numerical rank r (1 for a zero A)."""
    s = np.linalg.svd(A, compute_uv=False)
    s = s[s > 1e-13 * s.max(initial=0.0)]
    return s[0] / s[-1] if s.size else 1.0


def _conditioned(rng, k, n, kappa, rank):
    """J (k, n) of singular values from 1 down to 1 / kappa (the first ``rank`` of them), scaled."""
    q = min(k, n)
    U, _ = np.linalg.qr(rng.standard_normal((k, q)))
    V, _ = np.linalg.qr(rng.standard_normal((n, q)))
    s = np.geomspace(1.0, 1.0 / kappa, q) * 10.0 ** rng.uniform(-3, 3)
    s[rank:] = 0.0
    return (U * s) @ V.T


@pytest.mark.parametrize(("k", "n"), [(8, 6), (4, 6), (8, 7), (6, 6), (3, 7), (12, 6)])
def test_the_agreement_with_the_reference_grows_as_kappa_eps(k, n):
    # where the kernels factorise on their own (QR, Jacobi SVD: certified, kappa_F <= KAPPA_QR)
    # they agree with the reference's gesdd to (64 + 8 kappa) eps of each result's size (of
    # gain |X| |e|_1 for a main part -gain X e), kappa
    # = sigma_1 / sigma_r of the matrix factorised (the worst subset of (43)); the damped
    # inverse to 64 (1 + kappa_eta) eps, kappa_eta = sigma_1 / sqrt(sigma_min^2 + eta^2) <=
    # KAPPA_DAMPED; elsewhere they are the reference. 1e-12 holds up to kappa ~ 550 by this
    # bound, and up to KAPPA_QR as measured (at most 4.3 kappa eps beyond kappa = 100).
    rng = np.random.default_rng(k * 100 + n)
    laws = {name: _laws(name) for name in ("classical", "continuous", "no_approx")}
    for _ in range(150):
        kappa = 10.0 ** rng.uniform(0.0, 4.0)
        rank = min(k, n) if rng.uniform() < 0.6 else int(rng.integers(1, min(k, n) + 1))
        J, e = _conditioned(rng, k, n, kappa, rank), rng.standard_normal(k)
        h = np.ones(k)
        h[rng.choice(k, 2, replace=False)] = rng.uniform(0.05, 0.95, 2)
        subsets = [J[(h >= 1.0) | np.isin(np.arange(k), np.flatnonzero(h < 1.0)[list(bits)])]
                   for bits in ([], [0], [1], [0, 1])]
        kappas = {"J": _kappa(J), "HJ": _kappa(h[:, None] * J), "subsets": max(map(_kappa, subsets))}
        eta = float(np.linalg.norm(J, 2)) * 10.0 ** rng.uniform(-2.0, 0.0)
        s = np.linalg.svd(J, compute_uv=False)
        kappa_eta = s[0] / np.hypot(s[-1], eta)

        def check(fast, ref, bound, scale=None):
            scale = np.abs(ref).max(initial=0.0) if scale is None else scale
            assert np.abs(fast - ref).max(initial=0.0) <= bound * EPS * scale

        with numpy_reference():
            ref = [pinv(J), projector(J), continuous_inverse(J, h), damped_pinv(J, eta)]
        fast = [pinv(J), projector(J), continuous_inverse(J, h), damped_pinv(J, eta)]
        check(fast[0], ref[0], 64 + 8 * kappas["J"])
        check(fast[1], ref[1], 64 + 8 * kappas["J"], 1.0)
        check(fast[2], ref[2], 64 + 8 * kappas["subsets"])
        check(fast[3], ref[3], 64 * (1 + kappa_eta))
        with numpy_reference():  # the main part -gain X e errs by about |delta X| |e|
            inverses = {"classical": pinv(h[:, None] * J), "no_approx": pinv(h[:, None] * J), "continuous": ref[2]}
        for name, (fast_law, ref_law) in laws.items():
            a, b = fast_law.command_unchecked(J, e, h, None), ref_law.command_unchecked(J, e, h, None)
            kappa_law = kappas["subsets" if name == "continuous" else "HJ"]
            size = ref_law.gain * np.abs(inverses[name]).max() * np.abs(e).sum()
            check(a.main, b.main, 64 + 8 * kappa_law, size)
            check(a.projector, b.projector, 64 + 8 * kappa_law, 1.0)


@pytest.mark.skipif(not compiled(), reason="QPVFS_KERNELS=numpy: no kernels to compare with")
def test_command_into_writes_the_kernels_command_or_declines(rng):
    # the closed loop's call: the kernel into its buffers; False for a law on the reference
    # or a declining kernel (then command_unchecked decides, with the reference's error)
    fast, ref = _laws("classical")
    J, e, h, g = rng.standard_normal((8, 6)), rng.standard_normal(8), np.full(8, 0.5), rng.standard_normal(6)
    qdot, secondary, P = np.empty(6), np.empty(6), np.empty((6, 6))
    assert fast.command_into(J, e, h, g, qdot, secondary, P)
    cmd = fast.command_unchecked(J, e, h, g)
    for a, b in zip((qdot, secondary, P), (cmd.qdot, cmd.secondary, cmd.projector)):
        np.testing.assert_array_equal(a, b)
    assert not ref.command_into(J, e, h, g, qdot, secondary, P)
    norm = get_law("norm")  # J beyond MAX_MAGNITUDE (unchecked): e^T J J^T e overflows
    big, n2 = np.full((2, 2), 1e200), np.empty(2)
    assert not norm.command_into(big, np.array([1e10, 1.0]), np.ones(2), None, n2, np.empty(2), np.empty((2, 2)))


@pytest.mark.skipif(not compiled(), reason="QPVFS_KERNELS=numpy: no kernels to compare with")
def test_a_law_built_on_the_reference_keeps_it(monkeypatch, rng):
    from qpvfs.kernels import laws as kernels

    with numpy_reference():
        law = get_law("classical")

    def refuse(*args):
        raise AssertionError("the kernel was called")

    monkeypatch.setattr(type(law), "kernel", staticmethod(refuse))
    law.command(rng.standard_normal((4, 6)), rng.standard_normal(4))
    assert get_law("classical")._compiled[0] is refuse and kernels.classical is not refuse


@pytest.mark.fuzz
@fuzz_settings
@given(jacobians(min_rows=1, max_rows=8), st.data(), st.sampled_from(list(LAWS)))
def test_fuzz_both_paths_finite_or_the_same_error(J, data, name):
    k, n = J.shape
    J = J * data.draw(st.sampled_from([1.0, 1e-40, 1e40]))
    e = np.asarray(data.draw(st.lists(st.floats(-1e3, 1e3), min_size=k, max_size=k)), dtype=float).reshape(k)
    h = data.draw(activations(k)).reshape(k)
    fast, ref = _laws(name)
    try:
        expected = ref(J, e, h)
    except QpvfsError as err:
        with pytest.raises(type(err), match=re.escape(str(err))):
            fast(J, e, h)
        return
    qdot = fast(J, e, h)
    assert np.isfinite(qdot).all() and qdot.shape == expected.shape


@pytest.mark.fuzz
@fuzz_settings
@given(st.integers(1, 9), st.integers(1, 8), st.data())
def test_fuzz_low_rank_tasks_agree_with_the_reference_within_the_kappa_bound(k, n, data):
    # J = A B of any rank r (the redundant arm's case: rank < n), any scale; the kernels'
    # pinv, projector and damped inverse against the reference, within the bound stated in
    # kernels.linalg ((64 + 8 kappa) eps; 64 (1 + kappa_eta) eps)
    r = data.draw(st.integers(0, min(k, n)))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    J = rng.standard_normal((k, r)) @ rng.standard_normal((r, n)) * 10.0 ** data.draw(st.integers(-20, 20))
    J[rng.uniform(size=k) < 0.2] = 0.0
    eta = float(np.abs(J).max(initial=0.0)) * data.draw(st.sampled_from([0.01, 0.3, 3.0])) or 1.0
    with numpy_reference():
        ref = [pinv(J), projector(J), damped_pinv(J, eta)]
    fast = [pinv(J), projector(J), damped_pinv(J, eta)]
    s = np.linalg.svd(J, compute_uv=False) if J.size else np.zeros(1)
    kappa, kappa_eta = _kappa(J), s.max(initial=0.0) / np.hypot(s.min(initial=0.0), eta)
    for a, b, bound, scale in zip(fast, ref, (64 + 8 * kappa, 64 + 8 * kappa, 64 * (1 + kappa_eta)),
                                  (None, 1.0, None)):
        scale = np.abs(b).max(initial=0.0) if scale is None else scale
        assert np.abs(a - b).max(initial=0.0) <= bound * EPS * scale


@pytest.mark.parametrize("bad", ["nan_J", "huge_e", "inf_g", "h_above", "h_nan", "tiny_J", "e_shape", "J_int"])
def test_check_task_fast_path_keeps_the_errors(bad, rng):
    from qpvfs.validation import check_task

    J, e, h, g = rng.standard_normal((4, 3)), rng.standard_normal(4), np.full(4, 0.5), rng.standard_normal(3)
    if bad == "nan_J":
        J[1, 2] = np.nan
    elif bad == "huge_e":
        e[3] = 1e60
    elif bad == "inf_g":
        g[0] = -np.inf
    elif bad == "h_above":
        h[2] = 1.0 + 2**-52
    elif bad == "h_nan":
        h[0] = np.nan
    elif bad == "tiny_J":
        J = J * 1e-60
    elif bad == "e_shape":
        e = e[:3]
    else:
        J = np.ones((4, 3), dtype=int)
    if bad == "J_int":  # valid: converted, through the named checks
        out = check_task(J, e, h, g)
        assert out[0].dtype == float and np.array_equal(out[0], J)
        return
    with numpy_reference(), pytest.raises(QpvfsError) as expected:
        check_task(J, e, h, g)
    with pytest.raises(type(expected.value), match=re.escape(str(expected.value))):
        check_task(J, e, h, g)


def test_switched_projector_checks_its_thresholds_first(rng):
    J, e = rng.standard_normal((4, 6)), rng.standard_normal(4)
    for kernels in (True, False):
        with pytest.raises(QpvfsError, match=r"e0 must be smaller than e1; got e0=0.5, e1=0.2"):
            if kernels:
                switched_projector(J, e, 0.5, 0.2, rtol=-1.0)
            else:
                with numpy_reference():
                    switched_projector(J, e, 0.5, 0.2, rtol=-1.0)
