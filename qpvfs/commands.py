"""The ``qpvfs run`` and ``qpvfs scenarios`` subcommands (wired in :mod:`qpvfs.cli`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.progress import Progress
from rich.table import Table

from qpvfs.metrics import convergence
from qpvfs.scenario import bundled_scenarios, load_scenario
from qpvfs.simulate import run_scenario

__all__ = ["add_run_parser", "add_scenarios_parser", "positive_int", "run_command", "scenarios_command"]

#: Runs with more iterations than this (all laws together) show a progress bar.
PROGRESS_ITERATIONS = 5000


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1; got {text!r}")
    return int(text)


def add_run_parser(subparsers, **kwargs) -> argparse.ArgumentParser:
    """``qpvfs run SCENARIO [--law NAME ...] [--out DIR] [--iterations N]`` (``kwargs`` go
    to ``add_parser``)."""
    parser = subparsers.add_parser("run", help="run a scenario's closed loops and write one .npz per law", **kwargs)
    parser.add_argument("scenario", help="a bundled scenario name (comparisons/scenarios/, see `qpvfs scenarios`) or a .toml path")
    parser.add_argument("--law", action="append", metavar="NAME",
                        help="run only this label or registry law name (repeatable; default: every run)")
    parser.add_argument("--out", type=Path, help="output directory (default: out/<scenario>)")
    parser.add_argument("--iterations", type=positive_int, help="horizon (default: the scenario's control.iterations)")
    parser.set_defaults(func=run_command)
    return parser


def add_scenarios_parser(subparsers, **kwargs) -> argparse.ArgumentParser:
    """``qpvfs scenarios`` (``kwargs`` go to ``add_parser``)."""
    parser = subparsers.add_parser("scenarios", help="list the bundled scenarios (comparisons/scenarios/*.toml)", **kwargs)
    parser.set_defaults(func=scenarios_command)
    return parser


def run_command(args: argparse.Namespace, console: Console | None = None) -> list:
    """Run the scenario, write ``OUT/<label>.npz`` and print one summary line per law;
    ``OUT`` is checked writable before the first run."""
    console = console or Console()
    scenario = load_scenario(args.scenario)
    out = args.out or Path("out") / scenario.name
    labels = args.law
    n_runs = len(scenario.select(labels))
    horizon = args.iterations or scenario.iterations
    with Progress(console=console, transient=True, disable=n_runs * horizon <= PROGRESS_ITERATIONS) as progress:
        tasks = {}

        def on_step(label, done):
            if label not in tasks:
                tasks[label] = progress.add_task(label, total=horizon)
            progress.update(tasks[label], completed=done)

        results = run_scenario(scenario, out, labels, args.iterations, on_step)
    table = Table(title=escape(scenario.name), title_justify="left")
    table.add_column("run (law)", overflow="fold")
    table.add_column("status", no_wrap=True)
    for column in ("iterations", "iters to tol", "final ||e||"):
        table.add_column(column, justify="right", no_wrap=True)
    for r in results:
        style = {"converged": "green", "diverged": "red"}.get(r.status, "yellow")
        name = r.label if r.label == r.law else f"{r.label} ({r.law})"
        settled = convergence(r.trajectory, scenario.tolerance)["iterations_to_tol"]
        table.add_row(name, f"[{style}]{r.status}[/]", str(r.iterations), "–" if settled is None else str(settled),
                      f"{r.final_error:.2e}")
    console.print(table)
    for r in results:
        if r.message:
            console.print(f"[red]{r.label}[/]: {escape(r.message)}")
    console.print(escape(f"trajectories: {out}/<run>.npz"))
    return results


def scenarios_command(args: argparse.Namespace, console: Console | None = None) -> list[tuple[str, str]]:
    """Print every bundled scenario with its one-line description."""
    console = console or Console()
    rows = bundled_scenarios()
    table = Table(title="bundled scenarios (qpvfs run NAME)", title_justify="left")
    table.add_column("name")
    table.add_column("description")
    for name, description in rows:
        table.add_row(escape(name), escape(description))
    console.print(table)
    return rows
