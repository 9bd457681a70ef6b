"""The ``qpvfs`` command: ``report``, ``classify``, ``bench``, ``run``, ``scenarios``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from qpvfs import __version__
from qpvfs.commands import add_run_parser, add_scenarios_parser
from qpvfs.errors import QpvfsError

__all__ = ["main"]


def _bench(args: argparse.Namespace) -> None:
    from qpvfs.bench import run

    run(out=args.out)


def _report(args: argparse.Namespace) -> None:
    from qpvfs.report import report

    report(args.comparisons, args.out)


def _classify(args: argparse.Namespace) -> None:
    from rich.console import Console
    from rich.table import Table

    from qpvfs.classify import JACOBIAN_CLASSES
    from qpvfs.report import table1

    console = Console()
    for key, measured in table1().items():
        table = Table(title=f"Table I measured, {key}: verdict (rate) / paper")
        table.add_column("law")
        for cls in JACOBIAN_CLASSES:
            table.add_column(cls)
        for law, row in measured.items():
            if "error" in row:
                table.add_row(law, *["not run"] * len(JACOBIAN_CLASSES))
                continue
            cells = [f"{'[red]' if c['verdict'] != c['paper'] else ''}{c['verdict'][:5]} ({c['rate']:.1e}) / "
                     f"{c['paper'][:5]}" for c in row.values()]
            table.add_row(law, *cells)
        console.print(table)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="qpvfs",
        description="Varying-feature-set control laws, their QP reformulations, and the reports comparing them.",
    )
    parser.add_argument("--version", action="version", version=f"qpvfs {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    bench = commands.add_parser("bench", help="time every operator and law; check the speed targets")
    bench.add_argument("--out", type=Path, default=Path("bench.json"), help="JSON file to write (default: %(default)s)")
    bench.set_defaults(func=_bench)
    report = commands.add_parser("report", help="run comparisons and write their reports (default: all bundled)")
    report.add_argument("comparisons", nargs="*", metavar="COMPARISON",
                        help="bundled comparison names or .toml paths (default: every bundled one, "
                             "plus the Table I and summary reports)")
    report.add_argument("--out", type=Path, default=Path("reports"), help="output folder (default: %(default)s)")
    report.set_defaults(func=_report)
    classify = commands.add_parser("classify", help="measure Table I of seed 000 in every formulation")
    classify.set_defaults(func=_classify)
    add_run_parser(commands)
    add_scenarios_parser(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 on a qpvfs error, with its message)."""
    args = _parser().parse_args(argv)
    try:
        args.func(args)
    except QpvfsError as error:
        print(f"qpvfs: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
