"""What the sensitivity probe found (:mod:`qpvfs.sensitivity`), as the reports show it:
``reports/sensitivity.md``, and each comparison report's marks on its chaotic cells."""

from __future__ import annotations

from collections.abc import Mapping

from qpvfs.report.tables import format_cell, markdown_table
from qpvfs.sensitivity import MARGIN, STACK_TABLE

__all__ = ["CHAOTIC_MARK", "chaotic_keys", "chaotic_lines", "sensitivity_markdown"]

#: Appended to a report's cell whose value rounding moves beyond its registered tolerance.
CHAOTIC_MARK = " ~"


def chaotic_keys(document: Mapping, name: str) -> dict[str, dict[str, dict]]:
    """label -> ``metric.key`` -> entry of the chaotic quantities of comparison ``name``."""
    runs = document.get("comparisons", {}).get(name, {})
    return {label: {key: e for key, e in keys.items() if e["chaotic"]} for label, keys in runs.items()
            if any(e["chaotic"] for e in keys.values())}


def _range(entry: Mapping) -> str:
    values = [entry["reference"], *entry["values"].values()]
    if entry["spread"] is None:
        return ", ".join(sorted({format_cell(v) for v in values}))
    numbers = [float(v) for v in values]
    return f"{format_cell(min(numbers))} to {format_cell(max(numbers))}"


def _pinned(entry: Mapping) -> str:
    return "not golden" if entry["tolerance"] is None else f"±{entry['tolerance']:.3g}"


def chaotic_lines(document: Mapping, name: str) -> list[str]:
    """The Markdown section of a comparison report listing its chaotic quantities ([] for none)."""
    chaotic = chaotic_keys(document, name)
    if not chaotic:
        return []
    rows = [[label, key, format_cell(e["reference"]), _range(e), _pinned(e)]
            for label, keys in chaotic.items() for key, e in keys.items()]
    return ["## What rounding moves", "",
            f"Cells marked{CHAOTIC_MARK} are chaotic: re-run under the sensitivity probe's variants (other "
            "BLAS kernels, the numpy reference kernels, an initial pose one ulp away; "
            "[../sensitivity.md](../sensitivity.md)) they move beyond their registered tolerance. They differ "
            "from CPU to CPU; read them as the range below, not as the digits above. The regression tests pin "
            f"each to {MARGIN:g} times its measured spread (a verdict that flips: not at all).", "",
            markdown_table(["run", "quantity", "committed", "over the variants", "golden"], rows), ""]


def _variant_rows(document: Mapping) -> list[list[str]]:
    return [[name, description] for name, description in document["variants"].items()]


def sensitivity_markdown(document: Mapping) -> str:
    """``reports/sensitivity.md``: the variants, the rule, every widened quantity and Table I cell."""
    rows = [[name, label, key, format_cell(e["reference"]), _range(e), format_cell(e["spread"]), _pinned(e),
             "yes" if e["chaotic"] else "no"]
            for name, runs in document["comparisons"].items() for label, keys in runs.items()
            for key, e in keys.items()]
    cells = [[cell, e["reference"]["verdict"], format_cell(e["reference"]["rate"]),
              ", ".join(f"{v}: {format_cell(x['rate'])}" for v, x in e["values"].items()),
              "yes" if e["verdict_golden"] else "no (within the margin of the cut)",
              "not golden" if e["rate_rtol"] is None else f"rtol {e['rate_rtol']:.3g}"]
             for cell, e in document.get(STACK_TABLE, {}).items()]
    probed = sorted(document["comparisons"]) + ([STACK_TABLE] if STACK_TABLE in document else [])
    lines = ["# What rounding moves: the sensitivity probe", "",
             "Written by `qpvfs sensitivity` (qpvfs.sensitivity; the rule is in docs/golden.md). Each committed "
             "comparison was re-run once under each variant below, each in a fresh process, and every golden "
             "quantity's spread measured: max - min over the committed value and the variants'. A quantity whose "
             "spread exceeds its registered tolerance is *chaotic* (its report marks it); every quantity is pinned "
             f"to the larger of its registered tolerance and {MARGIN:g} x its spread, and one that rounding turns "
             "into another verdict (a status, a boolean, None beside a number) is not golden.", "",
             markdown_table(["variant", "what differs"], _variant_rows(document)), "",
             f"Probed: {', '.join(probed)}.", "",
             "## Widened quantities", "",
             (markdown_table(["comparison", "run", "quantity", "committed", "over the variants", "spread", "golden",
                              "chaotic"], rows) if rows else "None."), "",
             "Quantities not listed reproduce within a tenth of their registered tolerance under every variant.", ""]
    if STACK_TABLE in document:
        lines += ["## The stack's Table I", "",
                  "A verdict at the fixed rate cut (1e3) is golden only when every variant gives it and its rate "
                  f"lies more than {MARGIN:g} times the rate's spread (in decades) from the cut; a rate is pinned "
                  f"to the larger of 1e-6 and {MARGIN:g} times its relative spread. Cells not listed keep both.", "",
                  (markdown_table(["cell", "verdict", "rate", "over the variants", "verdict golden", "rate golden"],
                                  cells) if cells else "None."), ""]
    return "\n".join(lines)
