"""The ``qpvfs`` command: ``bench``, ``run``, ``scenarios``."""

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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="qpvfs", description=__doc__)
    parser.add_argument("--version", action="version", version=f"qpvfs {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    bench = commands.add_parser("bench", help="time every operator and law; check the speed targets")
    bench.add_argument("--out", type=Path, default=Path("bench.json"), help="JSON file to write (default: %(default)s)")
    bench.set_defaults(func=_bench)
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
