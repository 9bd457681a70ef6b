"""The measured Table I: every law swept across a row's activation on constructed Jacobians
of each class, for every formulation, next to the paper's verdicts; ``DIR/table1/``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qpvfs.errors import QpvfsError
from qpvfs.output import inside, staged_folder
from qpvfs.report.io import json_text
from qpvfs.report.tables import page_header

__all__ = ["TABLE_I_FORMULATIONS", "table1", "write_table1_report"]

#: Formulations and backends of the measured Table I (closed form first).
TABLE_I_FORMULATIONS = (("closed_form", None), ("wls", "numpy"), ("hqp", "numpy"), ("hqp", "proxsuite"))


def table1(formulations=TABLE_I_FORMULATIONS) -> dict:
    """Measured Table I: rate and verdict per (formulation, backend), law and Jacobian class."""
    from qpvfs.classify import TABLE_I, TABLE_I_LAWS, classify, verdict

    measured = {}
    for formulation, backend in formulations:
        key = formulation if backend is None else f"{formulation}/{backend}"
        table = {}
        for law, params in TABLE_I_LAWS.items():
            try:
                rates = classify({law: params}, formulation=formulation, backend=backend)[law]
            except QpvfsError as err:  # e.g. a damping the backend cannot resolve
                table[law] = {"error": str(err)}
                continue
            table[law] = {cls: {"rate": rate, "verdict": verdict(rate), "paper": TABLE_I[law][cls]}
                          for cls, rate in rates.items()}
        measured[key] = table
    return measured


def _table1_markdown(measured: dict) -> list[str]:
    from qpvfs.classify import JACOBIAN_CLASSES

    classes = list(JACOBIAN_CLASSES)
    lines = []
    for key, table in measured.items():
        lines += [f"### {key}", "", "| law | " + " | ".join(classes) + " |", "|---|" + "---|" * len(classes)]
        for law, row in table.items():
            if "error" in row:
                lines.append(f"| {law} | " + " | ".join(["not run"] * len(classes)) + " |")
                continue
            cells = []
            for cls in classes:
                cell = row[cls]
                mark = "" if cell["verdict"] == cell["paper"] else " **≠ paper**"
                cells.append(f"{cell['verdict']} ({cell['rate']:.2g}){mark}")
            lines.append(f"| {law} | " + " | ".join(cells) + " |")
        notes = [f"- {law}: {row['error']}" for law, row in table.items() if "error" in row]
        lines += [""] + notes + ([""] if notes else [])
    return lines


def write_table1_report(out: Path, env: dict) -> dict:
    """``out/table1/``: the measured Table I next to the paper's, and the sweep figure (Fig. 1)."""
    from qpvfs.classify import CONTINUITY_THRESHOLD, TABLE_I, activation_sweep, non_redundant, redundant
    from qpvfs.laws import get_law
    from qpvfs.report.figures import save, sweep_figure

    measured = table1()
    agree = sum(cell["verdict"] == cell["paper"] for table in measured.values() for row in table.values()
                if "error" not in row for cell in row.values())
    total = sum(len(row) for table in measured.values() for row in table.values() if "error" not in row)
    closed = measured["closed_form"]
    closed_agree = all(cell["verdict"] == cell["paper"] for row in closed.values() for cell in row.values())
    document = {"comparison": "table1", "description": "Seed 000 Table I measured on constructed Jacobians, every formulation",
                "versions": env["versions"], "measured": measured,
                "finding": (f"closed form reproduces Table I {'exactly' if closed_agree else 'with differences'}; "
                            f"{agree}/{total} verdicts agree with the paper over all formulations")}
    rng = np.random.default_rng(0)
    with staged_folder(inside(out, "table1")) as folder:
        for name, make in (("non_redundant", non_redundant), ("redundant", redundant)):
            J, row = make(rng)
            e = rng.standard_normal(J.shape[0])
            sweeps = {}
            for law, params in (("no_approx", {}), ("dls", {"eta": 1e-6}), ("continuous", {})):
                hs = np.concatenate([np.logspace(0, -12, 400), [0.0]])
                named = ", ".join(f"{k}={v:g}" for k, v in params.items())
                sweeps[f"{law} ({named})" if named else law] = (hs, activation_sweep(get_law(law, **params), J, e, row, hs))
            save(sweep_figure(sweeps, f"adding a {name.replace('_', '-')} feature"), inside(folder, f"sweep_{name}.png"))
        inside(folder, "metrics.json").write_text(json_text(document))
        paper = ["| law | " + " | ".join(TABLE_I["no_approx"]) + " |", "|---|" + "---|" * 4]
        paper += [f"| {law} | " + " | ".join(row.values()) + " |" for law, row in TABLE_I.items()]
        lines = page_header("Table I, measured", env) + [
            "Each law is swept by moving one row's activation h from 1 to 0 (geometric grid to 1e-12, then 0) "
            "with the other rows active, on unit-row Jacobians of each class (`qpvfs.classify`). The rate is the "
            f"largest ‖Δq̇‖/Δh; a rate above {CONTINUITY_THRESHOLD:g} is called discontinuous. Cells give the "
            "verdict and the rate; (19) uses eta = 1e-6 as in the paper.", "",
            f"**Finding.** {document['finding']}.", "",
            "## The paper's Table I (with (43) continuous everywhere, Theorem 5.1)", "", *paper, "",
            "## Measured", "", *_table1_markdown(measured),
            "## Fig. 1: the sweeps behind the verdicts", "",
            "![non-redundant](sweep_non_redundant.png)", "",
            "*Figure 1. Adding a non-redundant feature (a 4 x 6 Jacobian of full row rank): ‖q̇(h) − q̇(1)‖ as the "
            "swept row's h goes from 1 to 0, left against log h (h > 0), right against linear h with the value "
            "at h = 0 as a circle; both log in the gap. (18) holds its h = 1 value down to h ≈ 1e-12 and jumps "
            "at 0; (19) moves where h is about eta; (43) goes linearly to its h = 0 value.*", "",
            "![redundant](sweep_redundant.png)", "",
            "*Figure 2. The same sweep on a redundant Jacobian (eq. (11)): the swept row J_A is independent of "
            "the others, which combine among themselves.*", "",
        ]
        inside(folder, "report.md").write_text("\n".join(lines))
    return document
