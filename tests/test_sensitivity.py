"""The sensitivity probe (qpvfs.sensitivity): its rule on known values, the committed probe
against the committed reports, and the golden comparisons re-run where rounding differs:
under OpenBLAS's Prescott kernel and under the numpy reference kernels, each in a fresh
process, whatever kernel this one uses."""

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from qpvfs.comparison import bundled_comparisons, load_comparison
from qpvfs.errors import DomainError, UnknownNameError, WorkerError
from qpvfs.metrics import tolerances
from qpvfs.sensitivity import (
    MARGIN,
    STACK_TABLE,
    VARIANTS,
    Variant,
    _entry,
    _table_entry,
    available_variants,
    committed_values,
    golden_mismatches,
    load_sensitivity,
    measure_variant,
    merge,
    nudged,
    select_variants,
    spread,
    table_mismatches,
)

REPORTS = Path(__file__).resolve().parents[1] / "reports"
SENSITIVITY = load_sensitivity(REPORTS)
NAMES = [name for name, _ in bundled_comparisons()]
#: The variants the suite re-runs every golden comparison under: a second OpenBLAS kernel
#: (x86 only) and the numpy reference kernels.
SUITE_VARIANTS = tuple(v.name for v in available_variants() if v.name in ("openblas_prescott", "numpy_kernels"))


# The rule, on known values.

def test_spread_is_the_range_and_none_where_no_range_bounds_the_values():
    assert spread([271, 305, 290]) == 34
    assert spread([True, False]) == 1.0 and spread([0.5, 0.5]) == 0.0 and spread([None, None]) == 0.0
    assert spread(["converged", "converged"]) == 0.0
    assert spread(["converged", "max_iterations"]) is None
    assert spread([None, 3.0]) is None and spread([float("nan"), 1.0]) is None


def test_an_entry_widens_to_the_margin_times_the_spread_and_marks_what_rounding_moves():
    # chattering is registered to 2 % + 2: a spread of 34 at 271 is chaotic, pinned to 340
    entry = _entry("continuity.chattering", 271, {"a": 305, "b": 290})
    assert entry["spread"] == 34 and entry["tolerance"] == MARGIN * 34 and entry["chaotic"]
    # within a tenth of the registered tolerance (0.1 % of 6.26): nothing to record
    assert _entry("continuity.peak_acceleration", 6.26, {"a": 6.26 * (1 + 1e-5)}) is None
    # above a tenth, below the registered: widened, not chaotic
    widened = _entry("continuity.peak_acceleration", 1.0, {"a": 1.0 + 5e-4})
    assert not widened["chaotic"] and widened["tolerance"] == pytest.approx(5e-3)
    # a verdict that flips is not golden
    for key, a, b in (("status", "converged", "max_iterations"), ("convergence.iterations_to_tol", 40, None)):
        assert _entry(key, a, {"v": b}) == {"reference": a, "values": {"v": b}, "spread": None,
                                            "tolerance": None, "chaotic": True}
    assert _entry("convergence.converged", True, {"v": False})["tolerance"] == MARGIN  # a boolean: 0/1 apart


def test_a_table_verdict_is_golden_only_beyond_the_margin_to_the_cut():
    near = _table_entry({"rate": 1.0e3, "verdict": "discontinuous"}, {"v": {"rate": 7.1e2, "verdict": "continuous"}},
                        1e3)
    assert not near["verdict_golden"] and near["log_spread"] == pytest.approx(np.log10(1e3 / 7.1e2))
    # the same verdict everywhere, but 0.15 decades of spread at 0.3 decades from the cut
    close = _table_entry({"rate": 2.0e3, "verdict": "discontinuous"},
                         {"v": {"rate": 1.4e3, "verdict": "discontinuous"}}, 1e3)
    assert not close["verdict_golden"]
    far = _table_entry({"rate": 1e19, "verdict": "discontinuous"}, {"v": {"rate": 5e18, "verdict": "discontinuous"}},
                       1e3)
    assert far["verdict_golden"] and far["rate_rtol"] == pytest.approx(MARGIN * 0.5)
    assert _table_entry({"rate": 0.5, "verdict": "continuous"}, {"v": {"rate": 0.5, "verdict": "continuous"}},
                        1e3) is None


def test_golden_mismatches_name_what_left_its_tolerance():
    committed = {"run": {"status": "converged", "continuity.chattering": 271, "convergence.final_error": 1e-3}}
    sensitivity = {"comparisons": {"c": {"run": {"continuity.chattering": _entry("continuity.chattering", 271,
                                                                                 {"v": 305})}}}}
    assert golden_mismatches("c", {"run": {**committed["run"], "continuity.chattering": 600}}, committed,
                             sensitivity) == []  # within 340
    lines = golden_mismatches("c", {"run": {**committed["run"], "continuity.chattering": 700}}, committed,
                              sensitivity)
    assert len(lines) == 1 and lines[0].startswith("c run continuity.chattering: 700, committed 271 (allowed +-340")
    # without the probe's entry, the registered 2 % + 2
    assert golden_mismatches("c", {"run": {**committed["run"], "continuity.chattering": 280}}, committed, {})
    assert golden_mismatches("c", {"run": {**committed["run"], "status": "diverged"}}, committed, {})
    assert golden_mismatches("c", {"other": committed["run"]}, committed, {}) == [
        "c: runs ['other'], committed ['run']"]


def test_table_mismatches_skip_the_verdicts_at_the_cut_only():
    cell = "wls/numpy | weighted | level2_row.fully_redundant"

    def table(rate, verdict):
        return {cell: {"rate": rate, "verdict": verdict}}

    entry = _table_entry({"rate": 1.0e3, "verdict": "discontinuous"}, {"v": {"rate": 7.1e2, "verdict": "continuous"}},
                         1e3)
    assert table_mismatches(table(7.1e2, "continuous"), table(1.0e3, "discontinuous"), {STACK_TABLE: {cell: entry}}) == []
    lines = table_mismatches(table(7.1e2, "continuous"), table(1.0e3, "discontinuous"), {})
    assert lines[0] == f"{STACK_TABLE} {cell}: verdict continuous, committed discontinuous" and len(lines) == 2


def test_nudged_moves_the_initial_pose_by_exactly_one_ulp():
    comparison = load_comparison("seed000_exp1")
    moved = nudged(comparison, 1).scenario.initial
    before = comparison.scenario.initial
    assert moved.translation[0] == np.nextafter(before.translation[0], np.inf)
    np.testing.assert_array_equal(moved.translation[1:], before.translation[1:])
    np.testing.assert_array_equal(moved.rotation, before.rotation)
    assert nudged(comparison, 0) is comparison
    assert nudged(comparison, -2).scenario.initial.translation[0] < before.translation[0]


def test_variants_are_chosen_by_name_and_by_the_cpu():
    assert {v.name for v in available_variants({"pni", "avx2"})} == {v.name for v in VARIANTS} - {"openblas_skylakex"}
    assert {v.name for v in available_variants({"pni", "avx2", "avx512f"})} == {v.name for v in VARIANTS}
    assert {v.name for v in available_variants(set())} == {"numpy_kernels", "initial_ulp"}  # ARM
    with pytest.raises(UnknownNameError, match=r"^variant 'fast': expected one of \["):
        select_variants(["fast"])


def test_a_variant_whose_process_fails_is_a_worker_error():
    with pytest.raises(WorkerError, match=r"^variant 'broken': its process exited with status [1-9]"):
        measure_variant(Variant("broken", "a comparison that does not exist"), ["no_such_comparison"])


def test_merge_replaces_the_named_comparisons_and_refuses_other_variants():
    old = {"variants": {"a": "x"}, "comparisons": {"c1": {"r": {}}, "c2": {}}}
    assert merge(old, {"variants": {"a": "x"}, "comparisons": {"c2": {"s": {}}}})["comparisons"] == {
        "c1": {"r": {}}, "c2": {"s": {}}}
    with pytest.raises(DomainError, match=r"^variants \['b'\]: the committed probe ran \['a'\]"):
        merge(old, {"variants": {"b": "y"}, "comparisons": {}})


# The committed probe.

def test_the_committed_probe_covers_every_comparison_under_the_suites_variants():
    assert set(SENSITIVITY["comparisons"]) == set(NAMES) and STACK_TABLE in SENSITIVITY
    assert {"numpy_kernels", "openblas_prescott", "openblas_haswell", "initial_ulp"} <= set(SENSITIVITY["variants"])


@pytest.mark.parametrize("name", NAMES)
def test_the_committed_probe_belongs_to_the_committed_report(name):
    # each widened quantity names a run and a golden key of the report, and its reference
    # is the committed value within what it pins
    committed = committed_values(REPORTS, name)
    keys = {"status"} | {f"{group}.{key}" for group, key in tolerances()}
    for label, entries in SENSITIVITY["comparisons"][name].items():
        assert label in committed and set(entries) <= keys
        for key, entry in entries.items():
            assert golden_mismatches(name, {label: {key: entry["reference"]}}, {label: {key: committed[label][key]}},
                                     SENSITIVITY) == []


def test_the_committed_table_probe_names_cells_of_the_committed_table():
    cells = committed_values(REPORTS, STACK_TABLE)
    assert set(SENSITIVITY[STACK_TABLE]) <= set(cells)
    for cell, entry in SENSITIVITY[STACK_TABLE].items():
        assert entry["reference"] == cells[cell]


def test_every_chaotic_quantity_is_marked_in_its_report():
    for name, runs in SENSITIVITY["comparisons"].items():
        text = (REPORTS / name / "report.md").read_text()
        chaotic = [(label, key) for label, keys in runs.items() for key, e in keys.items() if e["chaotic"]]
        assert ("## What rounding moves" in text) == bool(chaotic)
        for label, key in chaotic:
            assert f"| {label} | {key} |" in text


# The golden comparisons where rounding differs.

@pytest.fixture(scope="module")
def rerun():
    """Every golden comparison and the stack's Table I re-run under each suite variant, both at once."""
    variants = {v.name: v for v in VARIANTS}
    with ThreadPoolExecutor(max_workers=len(SUITE_VARIANTS)) as pool:
        done = pool.map(lambda name: measure_variant(variants[name], [*NAMES, STACK_TABLE]), SUITE_VARIANTS)
        return dict(zip(SUITE_VARIANTS, done))


@pytest.mark.parametrize("variant", SUITE_VARIANTS)
def test_the_golden_comparisons_hold_under_another_kernel(rerun, variant):
    mismatches = [line for name in NAMES
                  for line in golden_mismatches(name, rerun[variant][name], committed_values(REPORTS, name),
                                                SENSITIVITY)]
    table = table_mismatches(rerun[variant][STACK_TABLE], committed_values(REPORTS, STACK_TABLE), SENSITIVITY)
    assert mismatches + table == []
