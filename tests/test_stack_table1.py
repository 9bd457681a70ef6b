"""A Table I of the stack (qpvfs.hierarchy.table_i, reports/stack_table1/): the cases' defining
properties, the verdicts theory predicts, identities between methods and formulations, the
committed report's rates (golden), and the errors of the public functions."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fuzz_settings

from qpvfs.classify import SWEEP, activation_sweep, command_sweep, max_rate
from qpvfs.errors import DomainError, QpvfsError, ShapeError, UnknownNameError
from qpvfs.hierarchy import (
    STACK_CASES,
    STACK_FORMULATIONS,
    STACK_SWEEP,
    STACK_THEORY,
    StackCase,
    case_rate,
    case_sweep,
    get_stack,
    stack_cases,
    stack_table,
)
from qpvfs.laws import get_law
from qpvfs.report.stack_table_i import CAUSES, cause, stack_table1_causes, write_stack_table1_report
from qpvfs.sensitivity import load_sensitivity, table_cells, table_mismatches

REPORT = Path(__file__).resolve().parents[1] / "reports" / "stack_table1"


@pytest.fixture(scope="module")
def measured():
    return stack_table()


def _rank(M):
    return np.linalg.matrix_rank(M, tol=1e-10)


def _projected(case):
    (J1, _), (J2, _) = case.levels
    return J2 @ (np.eye(J1.shape[1]) - np.linalg.pinv(J1) @ J1)


# The sweep.

def test_command_sweep_generalises_the_activation_sweep(rng):
    J, e = rng.standard_normal((4, 6)), rng.standard_normal(4)
    law = get_law("continuous")
    by_row = activation_sweep(law, J, e, 2)
    by_callable = command_sweep(lambda h: law(J, e, np.array([1.0, 1.0, h, 1.0])))
    np.testing.assert_array_equal(by_callable, by_row)
    assert by_row.shape == (SWEEP.size, 6)


def test_command_sweep_refuses_what_is_not_a_sweep():
    with pytest.raises(DomainError, match=r"^command must be a callable of one activation returning a command; got 3"):
        command_sweep(3)
    with pytest.raises(DomainError, match=r"^hs must lie in \[0, 1\]; found 1.5 at index 1"):
        command_sweep(np.ones, [1.0, 1.5])


def test_stack_sweep_is_geometric_at_both_ends():
    assert STACK_SWEEP[0] == 1.0 and STACK_SWEEP[-1] == 0.0 and np.all(np.diff(STACK_SWEEP) < 0.0)
    assert {1e-12, 1.0 - 1e-12} <= set(STACK_SWEEP) and set(SWEEP) <= set(STACK_SWEEP)


# The cases.

def test_cases_are_unit_rows_with_unit_errors_on_seven_joints():
    cases = stack_cases()
    assert list(cases) == list(STACK_CASES)
    for case in cases.values():
        for J, e in case.levels:
            assert J.shape[1] == 7
            np.testing.assert_allclose(np.linalg.norm(J, axis=1), 1.0)
            np.testing.assert_allclose(np.linalg.norm(e), 1.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_each_row_case_has_its_class_in_the_projected_jacobian(seed):
    cases = stack_cases(seed)
    for level, J_of in ((1, lambda c: c.levels[0][0]), (2, _projected)):
        non, red, full = (cases[f"level{level}_row.{c}"] for c in ("non_redundant", "redundant", "fully_redundant"))
        J = J_of(non)
        assert _rank(J) == J.shape[0]  # Def. 3.3: full row rank
        J = J_of(red)
        assert _rank(J) < J.shape[0]  # Def. 3.4: redundant
        assert _rank(np.delete(J, red.row, axis=0)) == _rank(J) - 1  # the swept row is the J_A of (11)
        J = J_of(full)
        assert all(_rank(np.delete(J, i, axis=0)) == _rank(J) for i in range(J.shape[0]))  # Def. 3.6
    # modulo level 1: the fully-redundant level 2 is full row rank on its own
    J2 = cases["level2_row.fully_redundant"].levels[1][0]
    assert _rank(J2) == J2.shape[0] > _rank(_projected(cases["level2_row.fully_redundant"]))


@pytest.mark.parametrize("seed", [0, 1])
def test_conflicting_cases_intersect_level_1_through_the_swept_row(seed):
    def conflict(J1, J2):
        return _rank(J1) + _rank(J2) - _rank(np.vstack([J1, J2]))

    cases = stack_cases(seed)
    for name, case in cases.items():
        (J1, _), (J2, _) = case.levels
        expected = 1 if name.endswith("conflicting") else 0
        if name.startswith("level1_row") or name.endswith("patible") or name.endswith("conflicting"):
            assert conflict(J1, J2) == expected, name
    case = cases["level1_row.conflicting"]
    (J1, _), (J2, _) = case.levels
    assert conflict(np.delete(J1, case.row, axis=0), J2) == 0  # the swept row carries the conflict


def test_a_case_places_its_activation_in_the_row_or_level_swept():
    cases = stack_cases()
    row = cases["level2_row.redundant"].at(0.25)
    assert row[1].h[3] == 0.25 and row[1].h.sum() == 3.25 and row[0].h.sum() == 2 and row[1].activation == 1.0
    level = cases["level1_inserted.compatible"].at(0.25)
    assert level[0].activation == 0.25 and level[1].activation == 1.0 and np.all(level[0].h == 1.0)


# Identities and the verdicts theory predicts.

@pytest.mark.parametrize("name", list(STACK_CASES))
def test_continuous_equals_classical_at_binary_activations(name):
    case = stack_cases()[name]
    ends = np.array([1.0, 0.0])
    continuous, classical = (case_sweep(get_stack(m), case, ends) for m in ("continuous", "classical"))
    np.testing.assert_allclose(continuous, classical, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_form_verdicts_are_what_theory_predicts(seed, measured):
    table = measured if seed == 0 else stack_table(
        {"closed_form": ("closed_form", None, tuple(STACK_THEORY))}, seed=seed)
    for label in STACK_THEORY:
        got = {case: cell["verdict"] for case, cell in table["closed_form"][label].items()}
        wrong = {case for case, v in got.items() if v != STACK_THEORY[label][case]}
        # the damped classical's only miss: level 2 fully redundant modulo level 1, where the
        # damped P_1 leaks a singular value ~ eta^2 into J~_2 (CAUSES["damped_leak"])
        damped_classical = label.startswith("classical, eta")
        expected = {"level2_row.fully_redundant"} if damped_classical else set()
        assert wrong == expected, label


def test_intermediate_is_continuous_in_every_activation_and_formulation(measured):
    for key, table in measured.items():
        for label, row in table.items():
            if label.startswith("intermediate"):
                assert all(cell["verdict"] == "continuous" for cell in row.values()), (key, label)


def test_a_conflicting_level_stays_bounded_as_the_level_above_reaches_full_activation():
    """Level 2 conflicting with level 1, level 1 inserted: the level-by-level blend of issue 14
    grew as 1 / (1 - a) (6.9e11 rad/s at a = 1 - 1e-12); the blend of classical's solutions
    is exactly linear in that one activation, between its ends."""
    case = stack_cases()["level1_inserted.conflicting"]
    sweep = case_sweep(get_stack("continuous"), case, STACK_SWEEP)
    ends = case_sweep(get_stack("classical"), case, np.array([1.0, 0.0]))
    np.testing.assert_allclose(sweep, np.outer(STACK_SWEEP, ends[0]) + np.outer(1.0 - STACK_SWEEP, ends[1]),
                               atol=1e-10)


def test_hqp_equals_the_closed_form_along_every_sweep_of_the_continuous_methods(measured):
    """To 1e-9 rad/s, except where level 2 conflicts with level 1: there the classical
    solution with the swept row off is ill-conditioned (|q̇| = 78 rad/s for unit data) and
    proxsuite's answer is off by its tolerance times that conditioning (2e-6, 2.6e-8 of it)."""
    conflicts = {"level1_row.conflicting", "level1_inserted.conflicting"}
    for label in ("continuous", "intermediate"):
        for case, cell in measured["hqp/proxsuite"][label].items():
            assert "error" not in cell and cell["deviation"] < (1e-7 * 78 if case in conflicts else 1e-9), (label, case)


def test_daqp_native_ignores_the_weights_of_a_level_it_cannot_realise(measured):
    cells = measured["hqp/daqp"]["classical"]
    for case in ("level1_row.fully_redundant", "level2_row.fully_redundant"):
        assert cells[case]["verdict"] == "discontinuous" and cells[case]["deviation"] > 1e-2
    for case in ("level1_row.non_redundant", "level2_row.non_redundant", "level2_inserted.compatible"):
        assert cells[case]["deviation"] < 1e-9


def test_every_discontinuous_or_failed_cell_is_named_with_a_cause(measured):
    causes = stack_table1_causes(measured)
    assert "unexplained" not in causes and set(causes) <= set(CAUSES)
    named = sum(len(cases) for where in causes.values() for cases in where.values())
    assert named == sum(cell.get("verdict") != "continuous" for t in measured.values() for r in t.values()
                        for cell in r.values())
    assert cause("closed_form", "continuous", "level1_row.non_redundant", measured) is None
    assert cause("closed_form", "continuous", "level1_inserted.conflicting", measured) is None
    assert cause("closed_form", "classical, eta=1e-06", "level2_row.fully_redundant", measured) == "damped_leak"
    assert cause("closed_form", "classical", "level2_inserted.compatible", measured) == "cancel"


# The committed report (golden data).

def test_the_measured_table_matches_the_committed_report(measured):
    # verdicts exactly and rates to 1e-6, but where the sensitivity probe measured rounding
    # moving a rate (reports/sensitivity.json): a verdict near the cut is not compared
    golden = table_cells(json.loads((REPORT / "metrics.json").read_text())["measured"])
    assert table_mismatches(table_cells(measured), golden, load_sensitivity(REPORT.parent)) == []


def test_the_report_names_the_cases_and_every_cause(measured, tmp_path, monkeypatch):
    import qpvfs.hierarchy.table_i as table_i

    monkeypatch.setattr(table_i, "stack_table", lambda: measured)
    env = {"versions": {"qpvfs": "test"}}
    document = write_stack_table1_report(tmp_path, env)
    text = (tmp_path / "stack_table1" / "report.md").read_text()
    assert document["comparison"] == "stack_table1" and document["finding"] in text
    assert "intermediate (closed form) continuous in every case" in document["finding"]
    assert all(f"| {case} |" in text for case in STACK_CASES)
    assert all(f"**{key}**: {CAUSES[key]}" in text for key in document["causes"])
    assert json.loads((tmp_path / "stack_table1" / "metrics.json").read_text())["measured"] == json.loads(
        json.dumps(measured))


# Errors of the public functions.

def test_bad_inputs_are_named_errors():
    stack, case = get_stack("continuous"), stack_cases()["level1_row.redundant"]
    with pytest.raises(DomainError, match=r"^n must be an integer >= 6; got 5"):
        stack_cases(n=5)
    with pytest.raises(DomainError, match=r"^seed must be"):
        stack_cases(seed=-1)
    with pytest.raises(DomainError, match=r"^stack must be a qpvfs.hierarchy.Stack \(get_stack\(...\)\); got "
                                          r"'continuous'"):
        case_sweep("continuous", case)
    with pytest.raises(DomainError, match=r"^case must be a qpvfs.hierarchy.StackCase \(stack_cases\(\)\[name\]\); "
                                          r"got 'x'"):
        case_rate(stack, "x")
    with pytest.raises(DomainError, match=r"^hs must lie in \[0, 1\]; found -0.5 at index 0"):
        case_sweep(stack, case, [-0.5, 0.0])
    with pytest.raises(DomainError, match=r"^h must lie in \[0, 1\]"):
        case.at(2.0)
    mixed = StackCase(((np.ones((2, 3)), np.ones(2)), (np.ones((1, 4)), np.ones(1))), 0, None)
    with pytest.raises(ShapeError, match=r"^every level must have the same n; levels\[0\].J has n=3"):
        case_sweep(stack, mixed)
    J, e = case.levels[0]
    with pytest.raises(DomainError, match=r"^level must index a level \(0 <= level < 1\); got 1"):
        StackCase(((J, e),), 1, None)
    with pytest.raises(DomainError, match=r"^row must index a row of level 0 \(0 <= row < 4\) or be None; got 4"):
        StackCase(((J, e),), 0, 4)
    with pytest.raises(DomainError, match=r"^levels must be a non-empty tuple of \(J, e\) pairs; got \[\]"):
        StackCase([], 0, None)
    with pytest.raises(ShapeError):
        StackCase(((J, e[:2]),), 0, None)
    with pytest.raises(DomainError, match=r"^formulations must be a dict key -> \(formulation, backend, method "
                                          r"labels\); got \[\]"):
        stack_table([])
    with pytest.raises(DomainError, match=r"^formulations\['k'\] must be a tuple \(formulation, backend, method "
                                          r"labels\); got \('closed_form', None, 'classical'\)"):
        stack_table({"k": ("closed_form", None, "classical")})
    with pytest.raises(UnknownNameError, match=r"^formulations\['k'\] names an unknown method label 'dls'; the "
                                               r"labels are \['classical', "):
        stack_table({"k": ("closed_form", None, ("dls",))})
    with pytest.raises(UnknownNameError, match=r"^method 'continuous' has no formulation 'wls'; the valid pairs"):
        stack_table({"k": ("wls", "numpy", ("continuous",))})


def test_the_default_formulations_are_every_valid_pair_run():
    assert {key: (f, b) for key, (f, b, _) in STACK_FORMULATIONS.items()} == {
        "closed_form": ("closed_form", None), "hqp/proxsuite": ("hqp", "proxsuite"), "hqp/daqp": ("hqp", "daqp"),
        "wls/numpy": ("wls", "numpy"), "wls/proxsuite": ("wls", "proxsuite")}
    assert max_rate(STACK_SWEEP, np.outer(STACK_SWEEP, np.ones(2))) == pytest.approx(np.sqrt(2.0))


def test_distances_are_taken_where_the_closed_form_is_continuous(measured):
    from qpvfs.report.stack_table_i import _distances

    rows = {(key, label): rest for key, label, *rest in _distances(measured)}
    assert rows[("hqp/daqp", "classical")][1] == "level1_row.fully_redundant"  # h has no effect in daqp
    assert float(rows[("hqp/daqp", "classical")][0]) > 1e-2
    assert float(rows[("hqp/proxsuite", "intermediate")][0]) < 1e-9
    assert rows[("hqp/proxsuite", "continuous")][2] == "–"  # no case fails (two did before the blend)


def test_classify_stack_prints_every_cell_and_counts_what_differs_from_theory(capsys, monkeypatch):
    import qpvfs.hierarchy
    from qpvfs.cli import EXIT_OK, main

    cell = {"rate": 2.5e11, "verdict": "discontinuous", "theory": "discontinuous", "deviation": None}
    measured = {"closed_form": {"classical": {"level1_row.fully_redundant": {**cell, "theory": "continuous"},
                                              "level2_inserted.compatible": cell},
                                "weighted": {"level1_row.redundant": {**cell, "theory": None}}},
                "hqp/proxsuite": {"continuous": {"level1_row.conflicting": {"error": "dual infeasible",
                                                                            "theory": "discontinuous"}}}}
    monkeypatch.setattr(qpvfs.hierarchy, "stack_table", lambda: measured)
    assert main(["classify", "--stack"]) == EXIT_OK
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "Table I of the stack measured, closed_form"
    assert re.fullmatch(r"classical +level1_row\.fully_redundant +discontinuous +2\.50e\+11 +continuous +DIFFERS",
                        lines[2])
    assert re.fullmatch(r"classical +level2_inserted\.compatible +discontinuous +2\.50e\+11 +discontinuous +same",
                        lines[3])
    assert re.fullmatch(r"weighted +level1_row\.redundant +discontinuous +2\.50e\+11 +- +-", lines[4])
    assert re.fullmatch(r"continuous +level1_row\.conflicting +failed +- +discontinuous +-", lines[8])
    assert "continuous, level1_row.conflicting: failed on hqp/proxsuite: dual infeasible" in lines
    assert lines[-1].startswith("1 verdicts differ from theory (marked DIFFERS)")


_GARBAGE = st.one_of(st.none(), st.booleans(), st.integers(-3, 12), st.floats(allow_nan=True), st.text(max_size=3),
                     st.lists(st.floats(-2, 2), max_size=3), st.tuples(st.integers(-1, 3), st.integers(-1, 3)))


@pytest.mark.fuzz
@fuzz_settings
@given(seed=_GARBAGE, n=_GARBAGE, level=_GARBAGE, row=_GARBAGE, value=_GARBAGE)
def test_garbage_to_the_public_functions_is_a_qpvfs_error_or_a_finite_sweep(seed, n, level, row, value):
    try:
        cases = stack_cases(seed, n)
    except QpvfsError:
        cases = stack_cases()
    J, e = cases["level2_row.redundant"].levels[1]
    try:
        case = StackCase(((J, e), (J, e)), level, row)
        qdots = case_sweep(get_stack("continuous"), case, [1.0, value])
    except QpvfsError:
        return
    assert qdots.shape == (2, 7) and np.all(np.isfinite(qdots))
