"""The ``qpvfs`` command: ``report``, ``sensitivity``, ``refine``, ``classify``, ``bench``, ``run``, ``scenarios``, ``sweep``.

Conventions (also in ``qpvfs --help``): exit status 0 on success, 1 when a run failed (a
closed loop ended "diverged", a solver failed) or on an internal error, 2 on a usage or
input error, 130 when interrupted (Ctrl-C); every error is one line on stderr, without a
traceback unless ``--traceback`` or ``QPVFS_TRACEBACK=1`` asks for it. Every file is
written to a temporary name and renamed into place, so an interrupted command leaves no
partial output file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from pathlib import Path

from qpvfs import __version__
from qpvfs.commands import add_run_parser, add_scenarios_parser, positive_int
from qpvfs.errors import DomainError, QpvfsError, SolverError, WorkerError
from qpvfs.sweep.command import add_sweep_parser

__all__ = ["EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_USAGE", "main"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
"""Exit statuses: success; a run failed (or an internal error); a usage or input error; Ctrl-C."""
TRACEBACK_ENV = "QPVFS_TRACEBACK"

EPILOG = f"""\
exit status: {EXIT_OK} success; {EXIT_FAILED} a run failed (a closed loop diverged, a solver failed) or an
internal error; {EXIT_USAGE} a usage or input error (an option, a scenario or comparison file, an --out
that is not a writable folder); {EXIT_INTERRUPTED} interrupted (Ctrl-C). Files are written to a temporary
name and renamed into place: an interrupted command leaves no partial output file.
Every error is one line on stderr; --traceback (or {TRACEBACK_ENV}=1) also prints the Python
traceback, for bug reports."""


BENCH_DESCRIPTION = """\
Every row is timed in short batches interleaved with batches of numpy.linalg.svd of an 8x6
matrix on one core; its ratio (median over the interleaved calibration's median) is what the
speed targets of issue 11 read. The calibration is printed with numpy's BLAS configuration."""


class _UsageError(Exception):
    """A command line argparse refused (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors raised (one line, printed by :func:`main`), not printed
    with the usage and exited."""

    def error(self, message):
        raise _UsageError(f"{self.prog}: error: {message} (see '{self.prog} --help')")


def _bench(args: argparse.Namespace) -> None:
    from qpvfs.bench import format_check, missed, run
    from qpvfs.output import out_folder, write_atomic

    if args.out.is_dir():
        raise DomainError(f"out {str(args.out)!r}: expected a file name; found a folder")
    out_folder(args.out.parent)
    if args.report is not None:
        from qpvfs.bench.report import write_report

        result = write_report(args.report)
    else:
        result = run()
    write_atomic(args.out, json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    failed = missed(result["targets"])
    if args.check and failed:
        print(f"qpvfs bench --check: {len(failed)} target(s) missed: "
              + "; ".join(format_check(c) for c in failed), file=sys.stderr)
        sys.exit(EXIT_FAILED)


def _report(args: argparse.Namespace) -> list[dict]:
    from qpvfs.report import report

    return report(args.comparisons, args.out)


def _sensitivity(args: argparse.Namespace) -> dict:
    """Probe the comparisons under every variant; merge into ``out/sensitivity.json``, write its table."""
    from rich.console import Console

    from qpvfs.comparison import bundled_comparisons
    from qpvfs.output import out_folder, write_atomic
    from qpvfs.report.sensitivity import sensitivity_markdown
    from qpvfs.sensitivity import SENSITIVITY_FILE, STACK_TABLE, load_sensitivity, merge, probe, select_variants

    console = Console(stderr=True)
    out = out_folder(args.out)
    names = args.comparisons or [name for name, _ in bundled_comparisons()] + [STACK_TABLE]
    variants = select_variants(args.variants.split(",") if args.variants else None)
    console.print(f"probing {len(names)} comparisons under {len(variants)} variants "
                  f"({', '.join(v.name for v in variants)}), {args.jobs} at once", soft_wrap=True)
    document = probe(names, out, [v.name for v in variants], args.jobs,
                     on_variant=lambda name, s: console.print(f"{name}: done in {s:.0f} s", soft_wrap=True))
    document = merge(load_sensitivity(out) if args.comparisons else None, document)
    write_atomic(out / SENSITIVITY_FILE, json.dumps(document, indent=2) + "\n")
    write_atomic(out / "sensitivity.md", sensitivity_markdown(document))
    chaotic = sum(e["chaotic"] for runs in document["comparisons"].values() for keys in runs.values()
                  for e in keys.values())
    print(f"wrote {out / SENSITIVITY_FILE} and {out / 'sensitivity.md'}: {chaotic} chaotic quantities, "
          f"{sum(not e['verdict_golden'] for e in document.get(STACK_TABLE, {}).values())} Table I verdicts "
          "not golden")
    return document


def _refine(args: argparse.Namespace) -> list:
    """Re-run each comparison at dt / f for every factor; write OUT/<name>/refinement.csv and .md."""
    from rich.console import Console
    from rich.progress import Progress

    from qpvfs.comparison import load_comparison
    from qpvfs.refinement import refine, verdicts
    from qpvfs.report.io import environment
    from qpvfs.report.refinement import write_refinement_report

    console, env, every = Console(stderr=True), environment(), []
    comparisons = [load_comparison(name) for name in args.comparisons]  # every file checked before a run
    factors = _factors(args.factors)
    with Progress(console=console, transient=True, disable=not console.is_terminal) as progress:
        for comparison in comparisons:
            task = progress.add_task(comparison.name, total=len(comparison.runs) * len(factors))

            def on_run(factor, label, task=task, name=comparison.name):
                progress.update(task, description=f"{name}: {label} at dt/{factor}")
                progress.advance(task)

            rows = refine(comparison, factors, on_run)
            folder = write_refinement_report(comparison, rows, args.out, env)
            console.print(f"{comparison.name}: " + ", ".join(f"{label} {v}" for label, (v, _) in verdicts(rows).items())
                          + f"; wrote {folder / 'refinement.csv'} and refinement.md", soft_wrap=True, markup=False)
            every += rows
    return every


def _factors(text: str) -> tuple[int, ...]:
    """'1,2,4' -> (1, 2, 4); anything else a usage error."""
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise _UsageError(f"qpvfs refine: error: --factors must be comma-separated integers (e.g. 1,2,4); "
                          f"got {text!r}") from None


def _print_columns(console, title: str, header: list[str], rows: list[list[str]]) -> None:
    """A bold title, then plain columns never truncated whatever the width; a row whose last
    column is "DIFFERS" in red (the text says it too)."""
    from rich.markup import escape

    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    console.print(title, style="bold", soft_wrap=True)
    for row in [header, *rows]:
        line = escape("  ".join(text.ljust(width) for text, width in zip(row, widths)).rstrip())
        console.print(f"[red]{line}[/]" if row[-1] == "DIFFERS" else line, soft_wrap=True)


def _classify(args: argparse.Namespace) -> dict:
    """Print the measured Table I: per formulation, one line per law and Jacobian class with
    the verdict, the rate and the paper's verdict in full (plain columns, never truncated
    whatever the width); a differing verdict says so in text ("DIFFERS"), not only in colour.
    ``--stack``: the Table I of a stack (:func:`_classify_stack`)."""
    from rich.console import Console
    from rich.markup import escape

    from qpvfs.report import table1

    console = Console(highlight=False)
    if args.stack:
        return _classify_stack(console)
    measured = table1()
    header = ["law", "Jacobian class", "measured", "rate ‖Δq̇‖/Δh", "paper", "vs paper"]
    for key, table_data in measured.items():
        rows = [[law, cls, cell["verdict"], f"{cell['rate']:.2e}", cell["paper"],
                 "same" if cell["verdict"] == cell["paper"] else "DIFFERS"]
                for law, row in table_data.items() if "error" not in row for cls, cell in row.items()]
        _print_columns(console, f"Table I measured, {key}", header, rows)
        for law, row in table_data.items():
            if "error" in row:
                console.print(escape(f"{law}: not run on {key}: {row['error']}"), soft_wrap=True)
        console.print()
    mismatches = sum(c["verdict"] != c["paper"] for t in measured.values() for row in t.values()
                     if "error" not in row for c in row.values())
    console.print(f"{mismatches} verdicts differ from the paper's Table I (marked DIFFERS)", soft_wrap=True)
    return measured


def _classify_stack(console) -> dict:
    """Print the Table I of a stack (:func:`qpvfs.hierarchy.stack_table`): per formulation,
    one line per method and case with the verdict, the rate and the predicted verdict."""
    from rich.markup import escape

    from qpvfs.hierarchy import stack_table

    measured = stack_table()
    header = ["method", "case", "measured", "rate ‖Δq̇‖/Δa", "theory", "vs theory"]
    for key, table_data in measured.items():
        rows = [[label, case, cell.get("verdict", "failed"), f"{cell['rate']:.2e}" if "rate" in cell else "-",
                 cell["theory"] or "-", "-" if not cell["theory"] or "error" in cell
                 else "same" if cell["verdict"] == cell["theory"] else "DIFFERS"]
                for label, row in table_data.items() for case, cell in row.items()]
        _print_columns(console, f"Table I of the stack measured, {key}", header, rows)
        for label, row in table_data.items():
            for case, cell in row.items():
                if "error" in cell:
                    console.print(escape(f"{label}, {case}: failed on {key}: {cell['error']}"), soft_wrap=True)
        console.print()
    mismatches = sum(c.get("verdict") != c["theory"] for t in measured.values() for row in t.values()
                     for c in row.values() if c["theory"] and "error" not in c)
    console.print(f"{mismatches} verdicts differ from theory (marked DIFFERS); reports/stack_table1/report.md "
                  "names the cause of each discontinuity", soft_wrap=True)
    return measured


def _parser() -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    common.add_argument("--traceback", action="store_true", default=argparse.SUPPRESS,
                        help=f"print the Python traceback of an error (or set {TRACEBACK_ENV}=1)")
    parser = _Parser(
        prog="qpvfs", parents=[common], epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Varying-feature-set control laws, their QP reformulations, and the reports comparing them.",
    )
    parser.add_argument("--version", action="version", version=f"qpvfs {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)

    def add(name, **kwargs):
        return commands.add_parser(name, parents=[common], epilog=EPILOG,
                                   formatter_class=argparse.RawDescriptionHelpFormatter, **kwargs)

    bench = add("bench", help="time every operator, law, solver path and closed-loop iteration against a "
                              "calibration call; check the speed targets",
                description=BENCH_DESCRIPTION)
    bench.add_argument("--out", type=Path, default=Path("bench.json"), help="JSON file to write (default: %(default)s)")
    bench.add_argument("--check", action="store_true",
                       help=f"exit with status {EXIT_FAILED} when a speed target is missed (stretch goals aside), "
                            "listing the missed ones on stderr; 0 when every one is met")
    bench.add_argument("--report", type=Path, nargs="?", const=Path("reports/performance"), metavar="DIR",
                       help="also run the scaling sweeps and write DIR/report.md, its figures and results.json "
                            "(default DIR: %(const)s; a few minutes on a 2-core machine)")
    bench.set_defaults(func=_bench)
    report = add("report", help="run comparisons and write their reports (default: all bundled)")
    report.add_argument("comparisons", nargs="*", metavar="COMPARISON",
                        help="bundled comparison names or .toml paths of comparison files "
                             "(docs/comparisons.md), or of scenario files (their runs, default figures); "
                             "default: every bundled comparison, plus the Table I and summary reports")
    report.add_argument("--out", type=Path, default=Path("reports"), help="output folder (default: %(default)s)")
    report.set_defaults(func=_report)
    sensitivity = add("sensitivity", help="re-run committed comparisons under other kernels and rounding; "
                                          "write which quantities rounding moves and their golden tolerances")
    sensitivity.add_argument("comparisons", nargs="*", metavar="COMPARISON",
                             help="bundled comparison names, or stack_table1 (default: every one; those named "
                                  "replace their entries in OUT/sensitivity.json)")
    sensitivity.add_argument("--variants", metavar="NAME,...",
                             help="comma-separated variants of qpvfs.sensitivity.VARIANTS (default: every one "
                                  "this CPU can run)")
    sensitivity.add_argument("--jobs", type=positive_int, default=2, help="variants run at once (default: %(default)s)")
    sensitivity.add_argument("--out", type=Path, default=Path("reports"),
                             help="the reports folder holding the committed metrics.json files; "
                                  "OUT/sensitivity.json and OUT/sensitivity.md are written (default: %(default)s)")
    sensitivity.set_defaults(func=_sensitivity)
    refine = add("refine", help="re-run comparisons at dt, dt/2, dt/4 (same horizon) and classify each run's "
                                "events as jumps or continuous from how their peak grows")
    refine.add_argument("comparisons", nargs="+", metavar="COMPARISON",
                        help="bundled comparison names or .toml paths of comparison files")
    refine.add_argument("--factors", default="1,2,4",
                        help="comma-separated integers f: each run at dt / f (default: %(default)s)")
    refine.add_argument("--out", type=Path, default=Path("reports"),
                        help="reports folder: OUT/<comparison>/refinement.csv and refinement.md are written "
                             "(default: %(default)s)")
    refine.set_defaults(func=_refine)
    classify = add("classify", help="measure Table I of seed 000 in every formulation")
    classify.add_argument("--stack", action="store_true",
                          help="measure the Table I of a two-level stack of tasks instead (qpvfs.hierarchy)")
    classify.set_defaults(func=_classify)
    add_run_parser(commands, parents=[common], epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenarios_parser(commands, parents=[common])
    add_sweep_parser(commands, parents=[common], epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    return parser


def _failed(outcome) -> bool:
    """True if a closed loop ended "diverged": ``run`` returns its results, ``report`` its
    documents (whose runs hold their status)."""
    if not isinstance(outcome, list):
        return False
    statuses = [getattr(item, "status", None) for item in outcome]
    statuses += [m.get("status") for d in outcome if isinstance(d, dict) for m in d.get("runs", {}).values()]
    return "diverged" in statuses


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split()) or type(error).__name__


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (:data:`EXIT_OK`, :data:`EXIT_FAILED`,
    :data:`EXIT_USAGE`, :data:`EXIT_INTERRUPTED`), printing any error as one line on stderr."""
    show = os.environ.get(TRACEBACK_ENV, "") not in ("", "0")
    try:
        args = _parser().parse_args(argv)
        show = show or getattr(args, "traceback", False)
        return EXIT_FAILED if _failed(args.func(args)) else EXIT_OK
    except SystemExit as done:  # --help, --version
        return done.code if isinstance(done.code, int) else EXIT_OK
    except (KeyboardInterrupt, Exception) as error:  # every error ends here, as one line
        status, line = _status(error)
        if show:
            traceback.print_exception(error)
        print(line, file=sys.stderr)
        return status


def _status(error: BaseException) -> tuple[int, str]:
    """The exit status and the one-line message of ``error``."""
    if isinstance(error, KeyboardInterrupt):
        return EXIT_INTERRUPTED, "qpvfs: interrupted (Ctrl-C)"
    if isinstance(error, _UsageError):
        return EXIT_USAGE, _one_line(error)
    if isinstance(error, QpvfsError) and not isinstance(error, (SolverError, WorkerError)):
        return EXIT_USAGE, f"qpvfs: error: {_one_line(error)}"
    if isinstance(error, (SolverError, WorkerError, OSError)):  # a solve failed; a worker died; the disk filled up...
        return EXIT_FAILED, f"qpvfs: error: {_one_line(error)}"
    return EXIT_FAILED, (f"qpvfs: internal error: {type(error).__name__}: {_one_line(error)} "
                         "(please report it with the output of --traceback)")


if __name__ == "__main__":
    sys.exit(main())
