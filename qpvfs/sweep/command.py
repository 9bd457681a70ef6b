"""The ``qpvfs sweep`` subcommand (wired in :mod:`qpvfs.cli`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.progress import Progress
from rich.table import Table

from qpvfs.comparison import Comparison, find_comparison, load_comparison
from qpvfs.errors import ScenarioError, UnknownNameError
from qpvfs.scenario.files import COMPARISONS_DIR, SWEEPS_DIR
from qpvfs.scenario.toml import read_toml
from qpvfs.sweep.engine import SweepResult, plan_sweep, run_sweep
from qpvfs.sweep.report import write_index
from qpvfs.sweep.spec import SweepSpec, parse_sweep
from qpvfs.sweep.tables import SMOOTHNESS

_PEAK = SMOOTHNESS[0]

__all__ = ["add_sweep_parser", "bundled_sweeps", "find_sweep", "load_sweep", "sweep_command"]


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
    parser.add_argument("comparison", help="a bundled comparison with a [sweep] table (comparisons/, "
                                           "comparisons/sweeps/) or a .toml path")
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


def bundled_sweeps() -> list[str]:
    """The names of the bundled comparisons with a ``[sweep]`` table (``comparisons/``) and
    of the sweep-only ones (``comparisons/sweeps/``), sorted."""
    main = [p.stem for p in COMPARISONS_DIR.glob("*.toml") if "sweep" in read_toml(p)]
    return sorted(main + [p.stem for p in SWEEPS_DIR.glob("*.toml")])


def find_sweep(source) -> Path:
    """The path of a sweep's comparison file: ``source`` itself if it is a file, else the
    bundled comparison of that name, else the bundled sweep-only one (``comparisons/sweeps/``)."""
    try:
        return find_comparison(source)
    except UnknownNameError:
        if (SWEEPS_DIR / f"{Path(source).stem}.toml").is_file():
            return SWEEPS_DIR / f"{Path(source).stem}.toml"
        raise UnknownNameError(f"no comparison file {str(source)!r}; bundled sweeps: {', '.join(bundled_sweeps())}") \
            from None


def load_sweep(source) -> tuple[Comparison, SweepSpec]:
    """The comparison ``source`` (:func:`find_sweep`) and its ``[sweep]`` table."""
    path = find_sweep(source)
    data = read_toml(path)
    if "sweep" not in data:
        raise ScenarioError(f"{path.name}: key 'sweep': expected a [sweep] table (what the sweep perturbs); "
                            "found nothing (missing key)")
    spec = parse_sweep(data["sweep"], path.name)
    comparison = load_comparison(path)
    if comparison.scenario.levels:
        raise ScenarioError(f"{path.name}: key 'sweep': expected the comparison of a single-task scenario (a "
                            f"sweep perturbs one law's view of the target); scenario {comparison.scenario.name!r} "
                            f"is a stack of tasks ([[levels]])")
    return comparison, spec


def _interval(value, low, high, percent: bool = False) -> str:
    if value is None:
        return "–"
    if percent:
        return f"{100 * value:.0f} % [{100 * low:.0f}, {100 * high:.0f}]"
    return f"{value:.3g} [{low:.3g}, {high:.3g}]"


def sweep_command(args: argparse.Namespace, console: Console | None = None) -> SweepResult:
    """Run (or resume) the sweep into ``OUT/<comparison>/``, print each run's success rate
    and median peak acceleration with their 95 % intervals, and rewrite ``OUT/README.md``,
    the index of every sweep in ``OUT``."""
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
    index = write_index(args.out)
    console.print(escape(f"report: {result.folder}/report.md (tables: samples.csv, summary.csv, pairs.csv, "
                         f"timings.csv); index of the sweeps in {args.out}: {index}"))
    return result
