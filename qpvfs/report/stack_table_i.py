"""A Table I of the stack, measured (:mod:`qpvfs.hierarchy.table_i`), with every discontinuous
cell named and explained; ``DIR/stack_table1/`` (report.md, metrics.json)."""

from __future__ import annotations

from pathlib import Path

from qpvfs.output import inside, staged_folder
from qpvfs.report.io import json_text
from qpvfs.report.sensitivity import CHAOTIC_MARK
from qpvfs.report.tables import markdown_table, page_header
from qpvfs.sensitivity import STACK_TABLE, load_sensitivity

__all__ = ["CAUSES", "cause", "stack_table1_causes", "write_stack_table1_report"]

#: why a cell is discontinuous (or failed), one sentence each (seed 000 and docs/hierarchy.md)
CAUSES: dict[str, str] = {
    "cancel": "classical: the activation cancels inside the pseudo-inverse, (H J~)^+ H = J~^+ for a "
              "non-redundant row and any h > 0 (000 Corollary 4.1) and for a whole level's scalar activation "
              "(Theorem 4.1), so the row or level switches in one step when it leaves 0.",
    "damped_band": "classical with eta: the damped inverse (19) smooths only a band of h about eta wide "
                   "(000 Sec. IV-D, Fig. 1), so with eta = 1e-6 the same jump happens for h in [1e-9, 1e-3].",
    "damped_leak": "classical with eta, a level 2 fully redundant modulo level 1: the damped P_1 = I - X_1 M_1 "
                   "keeps about eta^2 / sigma^2 of level 1's directions, so J~_2 has a singular value of that size "
                   "(~1e-12) where the undamped one has none, and the damped inverse turns it into an O(1) term that "
                   "changes with h.",
    "daqp_unit_rows": "daqp's native hierarchy measures each violation on the row scaled to unit norm, so on a "
                      "level it cannot realise (a fully-redundant one) the weight h has no effect and the row "
                      "counts fully for every h > 0.",
    "weighted_band": "weighted: soft priorities are smooth in every activation (damping > 0), but a row of weight "
                     "factor^(i-1) h passes from ignored to felt where that weight is about the damping: h ~ 1e-6 at "
                     "level 1, the (19) band again, a jump in practice (at level 2, factor 1e-3, the band is h ~ 1e-3 "
                     "and the rate stays below the threshold).",
    "solver_floor": "the method's closed form is continuous on that case: the QP's answer is off it by the "
                    "solver's error (the cell's Δ), which changes along the sweep and reads over the grid's "
                    "steps as a rate (an error of 1e-10 over the smallest step, 1.2e-13, reads as 1e3).",
    "solver_failed": "the QP formulation failed on part of the sweep (the cell gives the solver's status).",
}


def cause(key: str, label: str, case: str, measured: dict) -> str | None:
    """The :data:`CAUSES` key of a discontinuous or failed cell (None for a continuous one),
    from its formulation ``key``, method ``label`` and ``case`` in ``measured``
    (:func:`qpvfs.hierarchy.table_i.stack_table`); "unexplained" for none of them."""
    from qpvfs.hierarchy.table_i import STACK_METHODS

    cell = measured[key][label][case]
    if "error" in cell:
        return "solver_failed"
    if cell["verdict"] == "continuous":
        return None
    method, params = STACK_METHODS[label]
    closed = measured.get("closed_form", {}).get(label, {}).get(case, {}).get("verdict")
    if key == "hqp/daqp" and closed == "continuous":
        return "daqp_unit_rows"
    if key != "closed_form" and closed == "continuous":
        return "solver_floor"
    if method == "classical" and params.get("eta"):
        return "damped_leak" if case == "level2_row.fully_redundant" else "damped_band"
    if method == "classical":
        return "cancel"
    if method == "weighted" and case.startswith("level1"):
        return "weighted_band"
    return "unexplained"


def stack_table1_causes(measured: dict) -> dict[str, dict[str, list[str]]]:
    """{cause: {"formulation method": [case, ...]}} over every discontinuous or failed cell."""
    causes: dict[str, dict[str, list[str]]] = {}
    for key, table in measured.items():
        for label, row in table.items():
            for case in row:
                found = cause(key, label, case, measured)
                if found:
                    causes.setdefault(found, {}).setdefault(f"{key} {label}", []).append(case)
    return causes


def _summary(label: str, row: dict) -> str:
    """'label continuous in every case' / '... discontinuous only in a, b' / '... continuous only in ...'."""
    jumps = [case for case, cell in row.items() if cell.get("verdict") != "continuous"]
    smooth = [case for case in row if case not in jumps]
    if not jumps:
        return f"{label} (closed form) continuous in every case"
    if len(jumps) <= len(smooth):
        return f"{label} (closed form) discontinuous only in {', '.join(jumps)}"
    return f"{label} (closed form) continuous only in {', '.join(smooth) or 'no case'}"


def _cell(cell: dict, undecided: bool = False) -> str:
    if "error" in cell:
        return "failed"
    mark = "" if cell["theory"] in (None, cell["verdict"]) else " **≠ theory**"
    off = "" if cell["deviation"] is None else f"; Δ {cell['deviation']:.1g}"
    return f"{cell['verdict']} ({cell['rate']:.2g}{off}){mark}" + (CHAOTIC_MARK if undecided else "")


def _tables(measured: dict, undecided: set[str]) -> list[str]:
    """One table per formulation: a row per case, a column per method; the cells of
    ``undecided`` (:func:`qpvfs.sensitivity.table_cells` keys) marked."""
    lines = []
    for key, table in measured.items():
        labels = list(table)
        cases = list(next(iter(table.values())))
        rows = [[case, *(_cell(table[label][case], f"{key} | {label} | {case}" in undecided) for label in labels)]
                for case in cases]
        lines += [f"### {key}", "", markdown_table(["case", *labels], rows, [str] * (len(labels) + 1)), ""]
    return lines


def _distances(measured: dict) -> list[list[str]]:
    """[formulation, method, largest deviation, its case, failed cases] per QP formulation's method,
    over the cases where the method's closed form is continuous (where the two must agree)."""
    rows = []
    for key, table in measured.items():
        for label, row in table.items():
            closed = measured["closed_form"][label]
            solved = {case: cell["deviation"] for case, cell in row.items()
                      if cell.get("deviation") is not None and closed[case]["verdict"] == "continuous"}
            failed = [case for case, cell in row.items() if "error" in cell]
            if key == "closed_form" or not (solved or failed):
                continue
            worst = max(solved, key=solved.get) if solved else None
            largest = f"{solved[worst]:.1g}" if worst else "–"
            rows.append([key, label, largest, worst or "–", ", ".join(failed) or "–"])
    return rows


def write_stack_table1_report(out: Path, env: dict) -> dict:
    """``out/stack_table1/``: the measured Table I of the stack, its definitions, the predicted
    verdicts and every discontinuity named with its cause."""
    from qpvfs.classify import CONTINUITY_THRESHOLD
    from qpvfs.hierarchy.table_i import STACK_CASES, STACK_ETA, STACK_SWEEP, STACK_THEORY, stack_table

    measured = stack_table()
    sensitivity = load_sensitivity(out).get(STACK_TABLE, {})
    undecided = {cell for cell, entry in sensitivity.items() if not entry["verdict_golden"]}
    causes = stack_table1_causes(measured)
    cells = [(label, cell) for table in measured.values() for label, row in table.items() for cell in row.values()]
    checked = [(label, cell) for label, cell in cells if cell["theory"] and "error" not in cell]
    agree = sum(cell["verdict"] == cell["theory"] for _, cell in checked)
    closed = measured["closed_form"]
    finding = "; ".join([*(_summary(label, closed[label]) for label in ("classical", "continuous", "intermediate",
                                                                        "weighted") if label in closed),
                         f"{agree}/{len(checked)} verdicts as theory predicts"])
    document = {"comparison": "stack_table1",
                "description": "Table I of a two-level stack: each method and formulation of qpvfs.hierarchy "
                               "as a row of level 1 or 2, or a whole level, is activated",
                "versions": env["versions"],
                "protocol": {"n": 7, "gain": 0.5, "seed": 0, "eta": STACK_ETA, "threshold": CONTINUITY_THRESHOLD,
                             "sweep_points": int(STACK_SWEEP.size)},
                "cases": STACK_CASES, "measured": measured, "causes": causes, "finding": finding}
    theory = [[case, *(STACK_THEORY[label][case] for label in STACK_THEORY)] for case in STACK_CASES]
    named = []
    for key in [*CAUSES, "unexplained"]:
        if key in causes:
            named += [f"- **{key}**: {CAUSES.get(key, 'no cause found.')}"]
            named += [f"  - `{where}`: {', '.join(cases)}" for where, cases in causes[key].items()]
    lines = page_header("Table I of the stack, measured", env) + [
        "Each method of `qpvfs.hierarchy` resolves a two-level stack (n = 7 joints, unit-norm rows, a unit-norm "
        "error per level, gain 0.5, no g) while one activation moves from 1 to 0 on a grid geometric to 1e-12 at "
        f"both ends ({STACK_SWEEP.size} points), every other activation at 1 (`qpvfs.hierarchy.table_i`). As "
        "`qpvfs classify` does for seed 000's Table I, the rate is the largest ‖Δq̇‖/Δa between grid points and "
        f"a rate above {CONTINUITY_THRESHOLD:g} is called discontinuous. The damped variants use eta = "
        f"{STACK_ETA:g}, Table I's value for (19). Cells give the verdict and the rate; for a QP formulation, Δ is "
        "its largest distance from the same method's closed form along the sweep, ‖q̇ − q̇_closed‖ "
        "(rad/s).", "",
        f"**Finding.** {finding}.", "",
        "## Definitions", "",
        "- The class of a swept row is the class (seed 000 Defs. 3.3-3.6) of that row in its level's projected "
        "Jacobian J~_i = J_i P_{i-1}, the level above fully active: *non-redundant* when J~_i is full row rank "
        "(Def. 3.3); *redundant* when it is not (Def. 3.4) but the swept row is outside the span of the others, "
        "the J_A of (11); *fully redundant* when every row, the swept one included, combines the others "
        "(Def. 3.6, Corollary 3.1). At level 1, J~_1 = J_1: the paper's classes. At level 2 the combinations are "
        "taken modulo the row space of level 1: the redundant case's dependent row is a combination of level "
        "2's rows *plus* a combination of level 1's, and the fully-redundant level 2 is full row rank on its "
        "own (non-redundant by the paper's test on J_2 alone), but rank 2 in level 1's null space.",
        "- Level 2 *conflicts* with level 1 when their row spaces intersect (rank [J_1; J_2] < rank J_1 + "
        "rank J_2: a direction level 2 asks for is one level 1 fixes); else it is *compatible*. In the "
        "conflicting cases one row of J_2 is a combination of J_1's rows, the swept one included.",
        "- A level is *inserted* by its `activation` from 0 to 1 (the grid run backwards).", "",
        markdown_table(["case", "what is swept"], list(STACK_CASES.items()), [str, str]), "",
        "## Predicted verdicts", "",
        "classical is law (18) on J~_i (Table I's verdicts) and jumps at every level insertion (the activation "
        "is a scalar); continuous, the multilinear blend of classical's solutions at the binary activations "
        "((40) over the stack), is continuous in every activation; intermediate has no activation in J~_i. The damped variants are predicted as their undamped method (seed 000 Sec. "
        "IV-D: the damping only smooths a band of width about eta); weighted has no prediction.", "",
        markdown_table(["case", *STACK_THEORY], theory, [str] * (len(STACK_THEORY) + 1)), "",
        "## Measured", "", *_tables(measured, undecided),
        *([f"Verdicts marked{CHAOTIC_MARK} sit at the cut: under the sensitivity probe's variants (other BLAS "
           "kernels, the numpy reference kernels; [../sensitivity.md](../sensitivity.md)) their rate moves by more "
           "than a tenth of its distance to the cut, so the verdict depends on the CPU and is not golden "
           "(a refined grid decides it).", ""] if undecided else []),
        "## Distance from the closed form", "",
        "The largest Δ of each QP formulation over the cases where the method's closed form is continuous (where "
        "the two must agree; the case named), and the cases where the formulation fails.", "",
        markdown_table(["formulation", "method", "largest Δ (rad/s)", "at", "failed"], _distances(measured),
                       [str] * 5), "",
        "## The discontinuities, named", "",
        "Every discontinuous or failed cell above, by cause (`qpvfs.report.stack_table_i.cause`).", "",
        *named, "",
    ]
    with staged_folder(inside(out, "stack_table1")) as folder:
        inside(folder, "metrics.json").write_text(json_text(document))
        inside(folder, "report.md").write_text("\n".join(lines))
    return document
