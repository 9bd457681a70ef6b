"""Comparison definitions: a scenario, the laws x formulations x backends to run on it,
the figures wanted; and their metrics.

A comparison file ``comparisons/<name>.toml`` reads::

    description = "one line: what the comparison shows"
    scenario = "seed000_exp1"            # bundled scenario name (comparisons/scenarios/), or a
                                         # path relative to this file
    figures = ["image", "velocity", "acceleration", "error", "activation", "secondary",
               "levels", "joints", "jumps"]     # the last three: stack comparisons only
    iterations = 800                     # optional: horizon (default: the scenario's)
    window = 5                           # optional: iterations added on each side of a buffer transit

    [[variants]]                         # optional, repeatable: the scenario's runs re-solved
    formulation = "wls"                  # "wls" or "hqp"
    backends = ["proxsuite", "osqp"]     # any of qpvfs.backends.available_backends()
    runs = ["no_approx", "continuous"]   # labels of scenario runs (default: all)
    params = { eps = 1e-6 }              # formulation parameters (optional)

    [[runs]]                             # optional: runs added to the scenario's (same format)
    label = "clf"
    law = "decrease"
    formulation = "hqp"

    [sweep]                              # optional: what ``qpvfs sweep`` perturbs (qpvfs.sweep.spec)

Every run of the scenario is kept as it is; each variant adds one run per listed run and
backend, labelled ``<label>.<formulation>.<backend>``. A scenario file given instead is the
comparison of its own runs with every figure (:func:`scenario_comparison`). The format,
the figures and what a report holds: ``docs/comparisons.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from qpvfs.errors import QpvfsError, ScenarioError, UnknownNameError
from qpvfs.metrics import summarize, timings
from qpvfs.scenario import COMPARISONS_DIR, RunSpec, Scenario, find_scenario, load_scenario, parse_runs
from qpvfs.simulate import RunResult, simulate
from qpvfs.scenario.toml import TomlTable, find_toml, is_file, read_toml

__all__ = [
    "COMPARISONS_DIR",
    "FIGURE_NAMES",
    "Comparison",
    "bundled_comparisons",
    "find_comparison",
    "load_comparison",
    "run_comparison",
    "run_metrics",
    "scenario_comparison",
]

FIGURE_NAMES = ("image", "velocity", "acceleration", "error", "activation", "secondary", "levels", "joints", "jumps")


@dataclass(frozen=True)
class Comparison:
    """A loaded comparison: its scenario and the expanded list of runs."""

    name: str
    description: str
    scenario: Scenario
    runs: tuple[RunSpec, ...]
    figures: tuple[str, ...]
    iterations: int | None
    window: int


def find_comparison(name) -> Path:
    """The path of a comparison file: ``name`` itself if it exists, else a bundled one."""
    return find_toml(name, COMPARISONS_DIR, "comparison")


def bundled_comparisons() -> list[tuple[str, str]]:
    """(name, description) of every bundled comparison, sorted by name."""
    return [
        (path.stem, str(read_toml(path).get("description", "")))
        for path in sorted(COMPARISONS_DIR.glob("*.toml"))
    ]


def _variant_runs(table: TomlTable, scenario: Scenario) -> list[RunSpec]:
    from qpvfs.backends import available_backends
    from qpvfs.formulations import FORMULATIONS

    table.check_keys({"formulation", "backends", "runs", "params"})
    formulation = table.string("formulation", tuple(FORMULATIONS))
    backends = table.get("backends", f"a list of backend names from {available_backends()}",
                         lambda v: isinstance(v, list) and v and all(b in available_backends() for b in v))
    labels = [run.label for run in scenario.runs]
    chosen = table.get("runs", f"a list of run labels from {labels}",
                       lambda v: isinstance(v, list) and all(label in labels for label in v), labels)
    extra = dict(table.table("params", {}).data)
    runs = []
    for label in chosen:
        base = scenario.run(label)
        for backend in backends:
            run = replace(base, label=f"{label}.{formulation}.{backend.replace(':', '-')}",
                          params={**base.params, **extra}, formulation=formulation, backend=backend)
            try:
                run.build_law()
            except QpvfsError as err:
                raise table.fail("params", f"parameters valid for {formulation} {base.law!r} ({err})", extra) from None
            runs.append(run)
    return runs


def scenario_comparison(scenario: Scenario) -> Comparison:
    """The default comparison of a scenario: its runs, every figure, its horizon."""
    return Comparison(name=scenario.name, description=f"Scenario {scenario.name}: its runs, default figures",
                      scenario=scenario, runs=scenario.runs, figures=FIGURE_NAMES, iterations=None, window=5)


def load_comparison(source) -> Comparison:
    """A comparison from a bundled name or a ``.toml`` path; errors name the key.

    A scenario file (a bundled scenario name, or a file without a ``scenario`` key that
    loads as a scenario) gives :func:`scenario_comparison`; any other file without a
    ``scenario`` key is a :class:`ScenarioError` saying how to write a comparison file.
    """
    try:
        path = find_comparison(source)
    except UnknownNameError as err:
        try:
            scenario_path = find_scenario(source)
        except UnknownNameError:
            raise err from None
        return scenario_comparison(load_scenario(scenario_path))
    data = read_toml(path)
    if "scenario" not in data:
        try:
            return scenario_comparison(load_scenario(path))
        except QpvfsError as err:
            raise ScenarioError(
                f"{path.name}: expected a comparison file (with a 'scenario' key naming the scenario to run, "
                f"e.g. scenario = \"seed000_exp1\" or a path relative to the file; see docs/comparisons.md) "
                f"or a scenario file; it is neither ({_one_line(err)})") from None
    top = TomlTable(data, "", path.name)
    top.check_keys({"description", "scenario", "figures", "iterations", "window", "variants", "runs", "sweep"})
    scenario_name = top.string("scenario")
    local = path.parent / scenario_name
    scenario = load_scenario(local if is_file(local) else find_scenario(scenario_name))
    runs = list(scenario.runs)
    if "runs" in data:
        runs += parse_runs(data, path.name, tuple(spec.name for spec in scenario.levels))
    variants = top.get("variants", "an array of [[variants]] tables",
                       lambda v: isinstance(v, list) and all(isinstance(x, dict) for x in v), [])
    for i, variant in enumerate(variants):
        runs += _variant_runs(TomlTable(variant, f"variants[{i}].", path.name), scenario)
    figures = top.get("figures", f"a list of figure names from {list(FIGURE_NAMES)}",
                      lambda v: isinstance(v, list) and all(f in FIGURE_NAMES for f in v), list(FIGURE_NAMES))
    is_count = lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1  # noqa: E731
    return Comparison(
        name=path.stem,
        description=top.string("description", default=""),
        scenario=scenario,
        runs=tuple(runs),
        figures=tuple(figures),
        iterations=top.get("iterations", "an integer >= 1", is_count, None),
        window=top.get("window", "an integer >= 1", is_count, 5),
    )


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def run_comparison(comparison: Comparison, on_run=None) -> list[RunResult]:
    """Simulate every run of ``comparison``; ``on_run(label)`` is called before each."""
    results = []
    for run in comparison.runs:
        if on_run is not None:
            on_run(run.label)
        results.append(simulate(comparison.scenario, run, comparison.iterations))
    return results


def run_metrics(comparison: Comparison, result: RunResult) -> dict:
    """The metrics of one run, JSON-ready: the run (a stack run's ``law`` is ``stack:<method>``,
    with its ``levels``), then :func:`~qpvfs.metrics.summarize` and
    :func:`~qpvfs.metrics.timings` (the machine-dependent ones, e.g. ``cost`` in µs)."""
    run = next(r for r in comparison.runs if r.label == result.label)
    stack = comparison.scenario.stack_levels(run) if comparison.scenario.levels else ()
    return {
        "law": f"stack:{run.law}" if stack else run.law,  # a stack's method is no single-task law
        **({"levels": [spec.name for spec in stack]} if stack else {}),
        "params": run.params,
        "formulation": run.formulation,
        "backend": run.backend or "",
        **({"constraints": [dict(c) for c in run.constraints]} if run.constraints else {}),
        "status": result.status,
        "iterations": result.iterations,
        **summarize(result.trajectory, comparison.scenario.tolerance, comparison.window),
        **timings(result.trajectory, comparison.scenario.tolerance, comparison.window),
        **({"message": result.message} if result.message else {}),
    }
