"""The ``qpvfs sweep`` subcommand (wired in :mod:`qpvfs.cli`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.progress import Progress
from rich.table import Table

from qpvfs.comparison import Comparison, find_comparison, load_comparison
from qpvfs.errors import ScenarioError
from qpvfs.scenario.toml import read_toml
from qpvfs.sweep.engine import SweepResult, plan_sweep, run_sweep
from qpvfs.sweep.spec import SweepSpec, parse_sweep
from qpvfs.sweep.tables import SMOOTHNESS

_PEAK = SMOOTHNESS[0]

__all__ = ["add_sweep_parser", "load_sweep", "sweep_command"]


def _count(minimum: int):
    def parse(text: str) -> int:
        if not text.isdigit() or int(text) < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}; got {text!r}")
        return int(text)
    return parse


def add_sweep_parser(subparsers, **kwargs) -> argparse.ArgumentParser:
    """``qpvfs sweep COMPARISON [--samples N] [--seed S] [--jobs J | --scheduler ADDRESS]
    [--out DIR]`` (``kwargs`` go to ``add_parser``)."""
    parser = subparsers.add_parser("sweep", help="run a comparison on perturbed copies of its scenario "
                                                 "(its [sweep] table) and write their statistics", **kwargs)
    parser.add_argument("comparison", help="a bundled comparison name (comparisons/) or a .toml path")
    parser.add_argument("--samples", type=_count(1), metavar="N", help="samples (default: the [sweep] table's)")
    parser.add_argument("--seed", type=_count(0), metavar="S",
                        help="seed; sample i is drawn from (S, i) alone (default: the [sweep] table's)")
    engine = parser.add_mutually_exclusive_group()
    engine.add_argument("--jobs", type=_count(1), metavar="J", help="joblib worker processes (default: every core)")
    engine.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on this Dask distributed scheduler (tcp://host:port) instead")
    parser.add_argument("--out", type=Path, default=Path("sweeps"),
                        help="output folder, the sweep in OUT/<comparison>/ (default: %(default)s); "
                             "a rerun with the same arguments resumes it")
    parser.set_defaults(func=sweep_command)
    return parser


def load_sweep(source) -> tuple[Comparison, SweepSpec]:
    """The comparison ``source`` (a bundled name or a ``.toml`` path) and its ``[sweep]`` table."""
    path = find_comparison(source)
    data = read_toml(path)
    if "sweep" not in data:
        raise ScenarioError(f"{path.name}: key 'sweep': expected a [sweep] table (what the sweep perturbs); "
                            "found nothing (missing key)")
    spec = parse_sweep(data["sweep"], path.name)
    return load_comparison(path), spec


def _interval(value, low, high, percent: bool = False) -> str:
    if value is None:
        return "–"
    if percent:
        return f"{100 * value:.0f} % [{100 * low:.0f}, {100 * high:.0f}]"
    return f"{value:.3g} [{low:.3g}, {high:.3g}]"


def sweep_command(args: argparse.Namespace, console: Console | None = None) -> SweepResult:
    """Run (or resume) the sweep into ``OUT/<comparison>/`` and print each run's success
    rate and median peak acceleration with their 95 % intervals."""
    console = console or Console()
    comparison, spec = load_sweep(args.comparison)
    plan = plan_sweep(comparison, spec, args.samples, args.seed)
    with Progress(console=console, transient=True) as progress:
        task = progress.add_task(escape(comparison.name), total=plan.samples)
        result = run_sweep(plan, args.out / comparison.name, args.jobs, args.scheduler,
                           lambda done, total: progress.update(task, completed=done))
    table = Table(title=escape(f"{comparison.name}: {plan.samples} samples, seed {plan.seed}"), title_justify="left")
    for column in ("run", "errors", "converged [95 %]", f"median {_PEAK.split('.')[-1]} [95 %]"):
        table.add_column(column, overflow="fold")
    for row in result.summary:
        table.add_row(escape(row["run"]), str(row["errors"]),
                      _interval(row["success_rate"], row["success_low"], row["success_high"], percent=True),
                      _interval(row[f"{_PEAK}.median"], row[f"{_PEAK}.median_low"], row[f"{_PEAK}.median_high"]))
    console.print(table)
    console.print(escape(f"report: {result.folder}/report.md (tables: samples.csv, summary.csv, pairs.csv, "
                         "timings.csv)"))
    return result
