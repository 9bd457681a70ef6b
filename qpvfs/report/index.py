"""``qpvfs report``: run the comparisons, write their reports (with Table I, the stack's Table I and
the summary when all are run, the peers report when the four peer comparisons are) and ``DIR/README.md``,
the index with one line of findings per report.

Writing is atomic per report: files go to a hidden staging folder that replaces the
previous report only once complete, so an interrupted run leaves the old one intact.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

from qpvfs.comparison import bundled_comparisons, load_comparison, run_comparison
from qpvfs.output import inside, out_folder, write_atomic
from qpvfs.report.comparison import write_comparison_report
from qpvfs.report.io import environment
from qpvfs.report.peers import PEER_COMPARISONS, write_peers_report
from qpvfs.report.stack_table_i import write_stack_table1_report
from qpvfs.report.summary import write_summary_report
from qpvfs.report.table_i import write_table1_report
from qpvfs.report.tables import markdown_table, page_header, timings_header

__all__ = ["report"]


def report(names: Sequence[str] | None = None, out: Path = Path("reports"), console=None) -> list[dict]:
    """Run the comparisons ``names`` (default: every bundled one) and write their reports.

    Prints one line per step (each comparison, Table I, the summary) with its elapsed time
    and finding, on a terminal or not (a terminal also shows a progress bar of the runs);
    the steps' times, the date and the CPU go to ``out/timings.md``.
    """
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import Progress

    console = console or Console()
    every = not names
    names = list(names) if names else [name for name, _ in bundled_comparisons()]
    comparisons = [load_comparison(name) for name in names]
    out = out_folder(out)
    for comparison in comparisons:  # its folder's name, checked before any run
        inside(out, comparison.name)
    env = environment()
    documents, elapsed = [], {}
    runs = sum(len(c.runs) for c in comparisons)
    peers = set(PEER_COMPARISONS) <= {c.name for c in comparisons}  # the peers report needs the four
    steps = ["Table I", "the summary"] * every + ["the peers report"] * peers
    then = f", then {', '.join(steps[:-1])} and {steps[-1]}" if len(steps) > 1 else "".join(f", then {s}" for s in steps)
    console.print(escape(f"{len(comparisons)} comparisons, {runs} runs{then}"))

    def step(name: str, write) -> dict:
        start = time.perf_counter()
        document = write()
        elapsed[name] = time.perf_counter() - start
        console.print(escape(f"{name} ({elapsed[name]:.1f} s): {document['finding']}"))
        return document

    with Progress(console=console, transient=True, disable=not console.is_terminal) as progress:
        task = progress.add_task("comparisons", total=runs)
        for comparison in comparisons:
            def on_run(label, comparison=comparison):
                progress.update(task, description=f"{comparison.name}: {label}")
                progress.advance(task)

            documents.append(step(comparison.name, lambda c=comparison, f=on_run: write_comparison_report(
                c, run_comparison(c, f), out, env)))
            for label, m in documents[-1]["runs"].items():
                if m.get("message"):
                    console.print(f"  [red]{escape(label)}[/]: {escape(m['message'])}")
    if every:
        documents.append(step("table1", lambda: write_table1_report(out, env)))
        documents.append(step("stack_table1", lambda: write_stack_table1_report(out, env)))
        compared = [d for d in documents if "runs" in d]
        documents.append(step("summary", lambda: write_summary_report(compared, out, env)))
    if peers:
        compared = [d for d in documents if d["comparison"] in PEER_COMPARISONS]
        documents.append(step("peers", lambda: write_peers_report(compared, out, env)))
    entries = _merge_index(out, [(d["comparison"], d["description"], d["finding"]) for d in documents])
    _index(out, entries, env)
    if every:
        _timings(out, env, elapsed)
    console.print(escape(f"wrote {len(documents)} reports and {out / 'README.md'} "
                         f"({sum(elapsed.values()):.0f} s)"))
    return documents


def _timings(out: Path, env: dict, elapsed: dict[str, float]) -> None:
    """``out/timings.md``: when and where the main job ran, and how long each step took."""
    lines = timings_header("qpvfs report: elapsed time", env) + [
        "Wall time of each step of `qpvfs report` on this machine (s).", "",
        markdown_table(["step", "s"], [[name, f"{s:.1f}"] for name, s in elapsed.items()] +
                       [["total", f"{sum(elapsed.values()):.1f}"]]), ""]
    write_atomic(inside(out, "timings.md"), "\n".join(lines))


def _merge_index(out: Path, entries: list[tuple[str, str, str]]) -> list[tuple[str, str, str]]:
    """The new entries plus those of the other reports already in ``out``."""
    fresh = {name for name, _, _ in entries}
    for path in sorted(out.glob("*/metrics.json")):
        try:
            document = json.loads(path.read_text())
        except (OSError, ValueError):  # not a report of ours: not indexed
            continue
        if isinstance(document, dict) and document.get("comparison") not in fresh and "finding" in document:
            entries.append((document["comparison"], document.get("description", ""), document["finding"]))
    return sorted(entries)


def _index(out: Path, entries: list[tuple[str, str, str]], env: dict) -> None:
    """``out/README.md``: one line per report (name, what it compares, finding), and links
    to the sensitivity probe's table and to the index of the sweeps in ``out/sweeps`` where
    they are."""
    lines = page_header("qpvfs reports", env) + [
        "Generated by `qpvfs report`; each folder holds report.md, metrics.json, metrics.csv and figures, "
        "and the machine-dependent part (law's µs per iteration, date, CPU) in timings.md and timings.json; "
        "the main job's elapsed time per step is in [timings.md](timings.md).", "",
        "| report | what it compares | finding |", "|---|---|---|",
    ] + [f"| [{name}]({name}/report.md) | {desc} | {text} |" for name, desc, text in entries]
    if (out / "sensitivity.md").is_file():  # written by `qpvfs sensitivity --out DIR`
        lines += ["", "What rounding moves (other BLAS kernels, the numpy reference kernels, an initial pose one ulp "
                  "away; `qpvfs sensitivity`), and what the regression tests pin: "
                  "[sensitivity.md](sensitivity.md); cells marked ~ in a report are chaotic."]
    if (out / "sweeps" / "README.md").is_file():  # written by `qpvfs sweep ... --out DIR/sweeps`
        lines += ["", "Monte-Carlo sweeps of the comparisons (perturbed initial poses, image noise, calibration "
                  "errors, delay; `qpvfs sweep`): [sweeps/README.md](sweeps/README.md)."]
    write_atomic(inside(out, "README.md"), "\n".join(lines) + "\n")
