"""The law registry: each law against its equation, Theorem 4.1, seed 003's identities."""

import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import generators

from qpvfs import norm_projector, projector
from qpvfs import DomainError, QpvfsError
from qpvfs.laws import LAWS, Command, get_law, guarded_command

SEED_000 = ["full_approx", "no_approx", "dls", "approx_jacobian", "approx_error", "continuous"]
SEED_003 = ["classical", "norm", "norm_switched", "large_projection", "large_projection_adaptive"]


def test_registry_holds_the_stable_names():
    assert list(LAWS) == SEED_000 + SEED_003


@pytest.mark.parametrize("name", list(LAWS))
def test_docstring_names_the_equation(name):
    law = LAWS[name]
    numbers = re.findall(r"\(\d+\)", law.equation)  # e.g. "003 (27), (24)" -> (27), (24)
    assert numbers and all(number in law.__doc__ for number in numbers)
    assert law.name == name


@pytest.mark.parametrize("name", ["full_approx", "no_approx", "approx_jacobian", "approx_error", "continuous", "classical"])
def test_fully_active_laws_are_the_classical_law(name, rng):
    # With H = I every seed 000 law reduces to (2): qdot = -gain J^+ e.
    J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
    np.testing.assert_allclose(get_law(name, gain=0.7)(J, e), -0.7 * np.linalg.pinv(J) @ e, atol=1e-12)


@given(generators(), st.lists(st.floats(0.01, 1.0), min_size=4, max_size=4), st.integers(0, 3))
def test_theorem_4_1_full_and_no_approximation_agree_on_a_non_redundant_input(rng, h, zero):
    # Active input non redundant (J full row rank): (HJ)^+ H = (H^ J)^+ H^, eq. (26).
    J, e = rng.standard_normal((4, 6)), rng.standard_normal(4)
    h = np.array(h)
    h[zero] = 0.0
    np.testing.assert_allclose(get_law("no_approx")(J, e, h), get_law("full_approx")(J, e, h), atol=1e-8)


def test_no_approximation_is_weighted_on_a_fully_redundant_input(rng):
    # Theorem 4.1 fails when the active input is redundant: the weights then matter.
    J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
    h = np.r_[np.ones(7), 0.5]
    assert np.linalg.norm(get_law("no_approx")(J, e, h) - get_law("full_approx")(J, e, h)) > 1e-3


def test_dls_matches_eq_31_32(rng):
    J, e = rng.standard_normal((4, 6)), rng.standard_normal(4)
    h = np.array([1.0, 0.4, 1.0, 0.9])
    U, s, Vt = np.linalg.svd(h[:, None] * J, full_matrices=False)
    expected = -0.5 * Vt.T @ np.diag(s / (s**2 + 0.1**2)) @ U.T @ (h * e)
    np.testing.assert_allclose(get_law("dls", eta=0.1)(J, e, h), expected, atol=1e-12)


def test_continuous_law_equals_no_approx_at_binary_activation(rng):
    J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
    h = np.array([1, 0, 1, 1, 0, 1, 1, 0], dtype=float)
    np.testing.assert_allclose(get_law("continuous")(J, e, h), get_law("no_approx")(J, e, h), atol=1e-12)


class TestSecondaryTask:
    def test_classical_projects_g_into_the_null_space(self, rng):
        J, e, g = rng.standard_normal((4, 6)), rng.standard_normal(4), rng.standard_normal(6)
        cmd = get_law("classical", gain=0.5).command(J, e, g=g)
        np.testing.assert_allclose(J @ cmd.qdot, -0.5 * e, atol=1e-12)  # exponential decrease kept
        np.testing.assert_allclose(cmd.secondary, projector(J) @ g, atol=1e-12)
        np.testing.assert_allclose(cmd.main + cmd.secondary, cmd.qdot)

    def test_classical_leaves_no_freedom_to_a_full_rank_task(self, rng):
        # Eight features of rank 6: P_e = 0, nothing of g survives (003 Sec. I).
        J, e, g = rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)
        assert np.linalg.norm(get_law("classical").command(J, e, g=g).secondary) < 1e-12

    def test_norm_law_decreases_the_norm_exponentially_whatever_g(self, rng):
        # (8) with (10): e^T J qdot = -gain ||e||^2, i.e. d||e||/dt = -gain ||e|| (eq. (12)).
        J, e, g = rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)
        cmd = get_law("norm", gain=0.3).command(J, e, g=g)
        assert e @ J @ cmd.qdot == pytest.approx(-0.3 * e @ e, rel=1e-10)
        np.testing.assert_allclose(cmd.secondary, norm_projector(J, e) @ g, atol=1e-12)
        assert np.linalg.norm(cmd.secondary) > 0.1 * np.linalg.norm(g)

    def test_seed_000_laws_use_the_active_task_projector_at_binary_h(self, rng):
        J, e, g = rng.standard_normal((5, 6)), rng.standard_normal(5), rng.standard_normal(6)
        h = np.array([1, 1, 0, 1, 0], dtype=float)
        expected = projector(h[:, None] * J) @ g
        for name in SEED_000:
            np.testing.assert_allclose(get_law(name).command(J, e, h, g).secondary, expected, atol=1e-9)


class TestSwitching:
    @pytest.fixture
    def task(self, rng):
        J, e, g = rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)
        return J, e / np.linalg.norm(e), g

    def test_large_projection_tends_to_classical_as_the_error_vanishes(self, task):
        J, u, g = task
        classical = get_law("classical")
        lp = get_law("large_projection", e0=0.1, e1=0.5)
        gaps = [np.linalg.norm(lp(J, r * u, g=g) - classical(J, r * u, g=g)) for r in (0.4, 0.2, 0.12, 0.1, 0.01)]
        assert all(a > b for a, b in zip(gaps[:3], gaps[1:4]))
        assert gaps[3] < 1e-12 and gaps[4] < 1e-12
        assert gaps[0] > 0.1

    def test_norm_switched_is_the_norm_law_above_e1_and_classical_below_e0(self, task):
        J, u, g = task
        ns = get_law("norm_switched", gain=0.4, e0=0.1, e1=0.5)
        np.testing.assert_allclose(ns(J, 0.8 * u, g=g), get_law("norm", gain=0.4)(J, 0.8 * u, g=g), atol=1e-12)
        np.testing.assert_allclose(ns(J, 0.05 * u, g=g), get_law("classical", gain=0.4)(J, 0.05 * u, g=g), atol=1e-12)

    def test_adaptive_gain_scales_the_main_task(self, task):
        J, u, g = task
        lpa = get_law("large_projection_adaptive", gain=2.0, e0=0.1, e1=0.5)
        slow = get_law("classical", gain=2.0, gain_schedule="norm")
        # Above e1, beta = ||e||: the main task is the slow classical law lambda_0 ||e||.
        assert lpa.command(J, 0.8 * u).main == pytest.approx(slow(J, 0.8 * u))
        np.testing.assert_allclose(slow(J, 0.8 * u), get_law("classical", gain=1.6)(J, 0.8 * u), atol=1e-12)
        # Below e0, beta = 1.
        np.testing.assert_allclose(lpa(J, 0.05 * u, g=g), get_law("large_projection", gain=2.0, e0=0.1, e1=0.5)(J, 0.05 * u, g=g), atol=1e-12)


class TestSingularSet:
    def test_norm_law_at_zero_error_and_in_the_kernel_of_J_transpose(self, rng):
        J, g = rng.standard_normal((8, 6)), rng.standard_normal(6)
        for name in ("norm", "norm_switched", "large_projection", "large_projection_adaptive"):
            law = get_law(name)
            cmd = law.command(J, np.zeros(8), g=g)
            assert np.all(np.isfinite(cmd.qdot))
        e = np.linalg.svd(J)[0][:, -1] * 0.7  # J^T e = 0: a local minimum of (2)
        cmd = get_law("norm").command(J, e, g=g)
        np.testing.assert_array_equal(cmd.main, np.zeros(6))
        np.testing.assert_allclose(cmd.secondary, g)

    def test_a_projector_given_as_a_function_is_computed_once_on_first_access(self):
        calls = []
        cmd = Command(np.ones(2), np.zeros(2), lambda: calls.append(1) or np.eye(2))
        assert calls == []
        np.testing.assert_array_equal(cmd.projector, np.eye(2))
        assert cmd.projector is cmd.projector and calls == [1]

    def test_a_non_finite_command_raises_naming_the_law(self):
        with pytest.raises(QpvfsError, match="law 'mine' produced a non-finite command"):
            guarded_command("mine", np.array([1.0, np.inf]), None, np.eye(2))
        cmd = guarded_command("mine", np.array([1.0, 2.0]), None, np.eye(2))
        np.testing.assert_array_equal(cmd.secondary, [0.0, 0.0])
        for main, secondary in (([1.0, np.nan], [0.0, 0.0]), ([1.0, 2.0], [-np.inf, 0.0]),
                                ([1e308, 0.0], [1e308, 0.0])):  # the last: a sum that overflows
            with pytest.raises(QpvfsError, match="law 'mine' produced a non-finite command"):
                guarded_command("mine", np.array(main), np.array(secondary), np.eye(2))
        cmd = guarded_command("mine", np.array([1e308, -2.0]), np.array([-1e308, 0.5]), np.eye(2))
        np.testing.assert_array_equal(cmd.qdot, [0.0, -1.5])

    def test_command_is_read_only(self, rng):
        cmd = get_law("classical").command(rng.standard_normal((2, 6)), np.ones(2))
        assert isinstance(cmd, Command)
        for name in ("qdot", "secondary", "projector"):
            with pytest.raises(AttributeError):
                setattr(cmd, name, None)


@pytest.mark.parametrize("name", list(LAWS))
def test_the_unchecked_path_gives_the_same_command(name, rng):
    J, e, g = rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)
    h = np.r_[np.ones(6), 0.4, 0.0]
    law = get_law(name)
    checked, unchecked = law.command(J, e, h, g), law.command_unchecked(J, e, h, g)
    np.testing.assert_array_equal(checked.qdot, unchecked.qdot)
    np.testing.assert_array_equal(checked.secondary, unchecked.secondary)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning",
                            "ignore:invalid value encountered:RuntimeWarning")
def test_the_unchecked_path_still_guards_its_output():
    J, e = 1e-300 * np.eye(2, 6), np.array([1e10, 0.0])  # finite data whose command overflows
    with pytest.raises(QpvfsError, match="produced a non-finite command"):
        get_law("classical").command_unchecked(J, e, np.ones(2), None)


NORM_LAWS = ["norm", "norm_switched", "large_projection", "large_projection_adaptive"]


@pytest.mark.parametrize("name", NORM_LAWS[:-1])  # (31) scales with ||e||: not homogeneous
@pytest.mark.parametrize("a, b", [(-160, -900), (160, 160), (0, -1000)])
def test_the_norm_direction_is_scale_invariant_in_fact(name, a, b, rng):
    # qdot_||e|| (10) is homogeneous: (2^a J, 2^b e) gives 2^(b - a) qdot, and P_||e|| (9) is
    # invariant; a power of two is exact in floating point, so the bits are the same where
    # e^T J J^T e under- or overflows (it returned P = I at e = 1e-200 e).
    J, e, g = rng.standard_normal((8, 6)), rng.standard_normal(8), rng.standard_normal(6)
    law = get_law(name) if name == "norm" else get_law(name, e0=0.0, e1=1e-305)
    reference, scaled = law.command(J, e, g=g), law.command(np.ldexp(J, a), np.ldexp(e, b), g=g)
    np.testing.assert_array_equal(scaled.projector, reference.projector)
    qdot, qdot_scaled = law(J, e), law(np.ldexp(J, a), np.ldexp(e, b))
    if name == "large_projection":  # -gain J^+ e: LAPACK rescales J its own way
        np.testing.assert_allclose(qdot_scaled, np.ldexp(qdot, b - a), rtol=1e-13)
    else:
        np.testing.assert_array_equal(qdot_scaled, np.ldexp(qdot, b - a))
    assert np.linalg.matrix_rank(reference.projector) == 5


@pytest.mark.parametrize("name", NORM_LAWS)
def test_a_tiny_error_keeps_the_norm_direction(name, rng):
    # e = 1e-200 e1: ||J^T e||^2 underflowed to 0 and the law took e for the singular set.
    J, e = rng.standard_normal((8, 6)), rng.standard_normal(8)
    law = get_law("norm") if name == "norm" else get_law(name, e0=0.0, e1=1e-300)
    P = law.command(J, 1e-200 * e, g=np.zeros(6)).projector
    np.testing.assert_allclose(P, norm_projector(J, e), atol=1e-15)
    if name != "large_projection_adaptive":  # (31) is quadratic in e above e1: it underflows
        np.testing.assert_allclose(law(J, 1e-200 * e), 1e-200 * law(J, e), rtol=1e-13)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_an_overflowing_norm_task_on_the_unchecked_path_is_an_error_not_p_equal_i():
    J, e = np.full((2, 6), 1e200), np.array([1.0, 1.0])  # beyond MAX_MAGNITUDE: not checked here
    with pytest.raises(DomainError, match="e\\^T J J\\^T e overflows float64 .*beyond MAX_MAGNITUDE"):
        get_law("norm").command_unchecked(J, e, np.ones(2), None)


def test_data_beyond_max_magnitude_is_refused_naming_the_constant():
    J, e = np.full((2, 6), 1e200), np.array([1e200, 1e200])
    with pytest.raises(DomainError, match=r"J must have entries of magnitude at most 1e\+50 \(MAX_MAGNITUDE\); "
                                          r"found 1e\+200 at index \(0, 0\)"):
        get_law("norm")(J, e)


# --- the hand-written closed forms against the closed form derived from the law's terms ---

def _derived(law):
    from qpvfs.formulations import ClosedForm, FormulatedLaw

    return FormulatedLaw(law, ClosedForm())


def _assert_fast_is_derived(law, J, e, h, g, what):
    fast, slow = law.command_unchecked(J, e, h, g), _derived(law).command_unchecked(J, e, h, g)
    scale = 1.0 + np.abs(fast.qdot).max()
    for part in ("qdot", "secondary", "projector"):
        np.testing.assert_allclose(getattr(fast, part), getattr(slow, part), rtol=0, atol=1e-9 * scale,
                                   err_msg=f"{law.name} {part} at {what}")


def _random_inputs(rng, count):
    """(J, e, h, g) with h of 0s, 1s and buffer values, ||e|| below, between and above the
    switching thresholds (0.1, 0.3), rank-deficient J included."""
    for i in range(count):
        k, n = int(rng.integers(1, 9)), int(rng.integers(1, 8))
        J = rng.normal(size=(k, n)) * 10.0 ** rng.uniform(-2, 2)
        if i % 5 == 0 and k > 1:
            J[-1] = J[0]  # a repeated row: rank deficient
        h = rng.choice([0.0, 1.0, 0.5], size=k, p=[0.25, 0.5, 0.25])
        buffer = rng.permutation(k)[: int(rng.integers(0, min(k, 4) + 1))]
        h[buffer] = rng.uniform(0.0, 1.0, buffer.size)
        e = rng.normal(size=k)
        e *= rng.choice([0.05, 0.2, 1.0]) / np.linalg.norm(e)
        yield J, e, h, (rng.normal(size=n) if i % 3 else None)


@pytest.mark.parametrize("name", list(LAWS))
def test_fast_path_is_the_derived_closed_form_on_random_inputs(name):
    rng = np.random.default_rng(10)
    params = {"gain_schedule": "norm"} if name == "classical" else {}
    for law in (get_law(name), get_law(name, **params)):
        assert law.closed_form is not None  # every paper law keeps its fast path
        for J, e, h, g in _random_inputs(rng, 150):
            _assert_fast_is_derived(law, J, e, h, g, f"J={J!r}, e={e!r}, h={h!r}")


def test_fast_path_is_the_derived_closed_form_along_the_bundled_scenarios(monkeypatch):
    """The inputs every closed-form run of every bundled scenario gives its law (the first
    40 iterations), given to every law, fast and derived."""
    from qpvfs.scenario import RunSpec, bundled_scenarios, load_scenario
    from qpvfs.simulate import simulate

    seen, real = [], RunSpec.build_law

    class Recorder:
        def __init__(self, law):
            self.law = law

        def command_unchecked(self, J, e, h, g, *rest):
            seen.append((self.law, J.copy(), e.copy(), h.copy(), None if g is None else g.copy()))
            return self.law.command_unchecked(J, e, h, g)

        def __getattr__(self, name):
            return getattr(self.law, name)

    monkeypatch.setattr(RunSpec, "build_law", lambda run: Recorder(real(run)))
    for name, _ in bundled_scenarios():
        scenario = load_scenario(name)
        for run in scenario.runs:
            if run.formulation == "closed_form":
                simulate(scenario, run, iterations=40)
    assert {law.name for law, *_ in seen} >= set(SEED_003) | {"no_approx", "continuous", "dls"}
    assert any(((0.0 < h) & (h < 1.0)).any() for _, _, _, h, _ in seen)  # buffer rows reached
    laws = [get_law(name) for name in LAWS]
    for _, J, e, h, g in seen[::7]:
        for law in laws:
            _assert_fast_is_derived(law, J, e, h, g, "a scenario state")


def test_a_law_without_fast_path_commands_its_derived_closed_form():
    from qpvfs.laws import Law
    from qpvfs.task import Task, Term

    class Half(Law):
        name, equation = "half", "test"

        def terms(self, J, e, h):
            return [Term(Task(h[:, None] * J, -self.gain * (h * e)))]

    J, e, g = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]]), np.array([1.0, -1.0, 0.5]), np.array([1.0, 2.0])
    h = np.array([1.0, 0.0, 1.0])
    cmd = Half(gain=0.3).command(J, e, h, g)
    ref = get_law("classical", gain=0.3).command(J, e, h, g)
    np.testing.assert_allclose(cmd.qdot, ref.qdot, atol=1e-14)
    np.testing.assert_allclose(cmd.projector, ref.projector, atol=1e-14)


class TestClosedFormTakesNoConstraint:
    def test_constraints_refused(self):
        with pytest.raises(DomainError, match=r"closed_form formulation takes no constraint .*'wls' or 'hqp'"):
            get_law("classical", constraints=[{"kind": "visibility"}])

    def test_shorthand_refused(self):
        with pytest.raises(DomainError, match=r"law 'visibility' has constraints"):
            get_law("visibility")

    def test_constraints_of_the_wrong_type_refused(self):
        with pytest.raises(DomainError, match=r"takes no constraint \(constraints='visibility' given\)"):
            get_law("classical", constraints="visibility")


@pytest.mark.parametrize("name", list(LAWS))
def test_laws_pickle(name):
    import pickle

    rng = np.random.default_rng(3)
    J, e, h, g = rng.normal(size=(4, 5)), rng.normal(size=4), np.array([1.0, 0.4, 0.0, 1.0]), rng.normal(size=5)
    law = get_law(name)
    again = pickle.loads(pickle.dumps(law))
    assert type(again) is type(law) and again.params == law.params
    np.testing.assert_array_equal(again(J, e, h, g), law(J, e, h, g))


@pytest.mark.parametrize("name", list(LAWS))
def test_a_law_defines_task_exactly_when_its_terms_are_that_one_task(name):
    """Law.task is the formulations' path without the list of terms: where a law has it, its
    terms are [Term(task)] at every input; where it has none (a law of several terms, also
    one that inherits from a law of one task: continuous), some input gives several terms
    or weights other than 1 (else it should define task)."""
    law, rng = get_law(name), np.random.default_rng(3)
    unit = []
    for scale in (1e-3, 0.05, 0.3, 1.0, 10.0):
        J, e, h = rng.standard_normal((8, 6)), scale * rng.standard_normal(8), np.ones(8)
        h[:2] = (0.3, 0.6)
        terms = law.terms(J, e, h)
        unit.append(len(terms) == 1 and terms[0].main == terms[0].secondary == 1.0)
        if law.task is not None:
            task = law.task(J, e, h)
            assert unit[-1] and terms[0].task.damping == task.damping
            np.testing.assert_array_equal(terms[0].task.M, task.M)
            np.testing.assert_array_equal(terms[0].task.r, task.r)
    assert all(unit) == (law.task is not None)
