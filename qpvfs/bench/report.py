"""``qpvfs bench --report``: the bench, the cost's growth with the work and the memory of
a long run, written as ``report.md`` with its figures and ``results.json`` (every row,
sweep and check).

Sweeps (every figure a ratio to the calibration interleaved with it, fitted exponents =
least-squares slopes of log cost against log size):

- the number of features k: a free camera servoing on p points on a circle (k = 2p);
- the degrees of freedom n: the built-in 6- and 7-DOF arms and serial chains of more joints
  (:mod:`~qpvfs.bench.chain`), classical + posture task;
- the buffer rows b of law (43), whose continuous inverse sums 2^b subsets;
- the depth of a stack of tasks (the rows of the bench's hierarchy section);
- closed form, wls and hqp on each backend (the bench's solver grid);
- the peak memory (tracemalloc) of long runs: the log grows with the run.
"""

from __future__ import annotations

import dataclasses
import itertools
import subprocess
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path
from time import perf_counter

import numpy as np

from qpvfs.bench import SECTIONS, calibration_summary, run
from qpvfs.bench.chain import chain_scenario
from qpvfs.bench.closed_loop import free_camera_scenario, law_inputs, loop_row
from qpvfs.bench.operators import problem
from qpvfs.bench.solvers import DEFAULT_BACKENDS
from qpvfs.compiled import compiled
from qpvfs.errors import DomainError
from qpvfs.laws import get_law
from qpvfs.output import inside, out_folder, staged_folder
from qpvfs.report.io import json_text
from qpvfs.robots import pose_to_se3
from qpvfs.scenario import RobotSpec, load_scenario
from qpvfs.simulate import ClosedLoop, simulate
from qpvfs.timing import CALIBRATION, one_core, time_call
from qpvfs.validation import check_count

__all__ = ["DEFAULT", "FIGURE_DPI", "ReportConfig", "fit_exponent", "write_report"]

FIGURE_DPI = 150
_FONT = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
         "xtick.labelsize": 8, "ytick.labelsize": 8}
#: QP backends of the sweeps (the solver grid of the bench covers every backend).
_SWEEP_QP = (("wls", "proxsuite"), ("hqp", "proxsuite"))
#: The n sweep's servo: seed 003 Case 2 on an arm with its posture task, from a pose close
#: to the goal (the long chains' first iterations stay away from singular configurations).
_ARM_INITIAL = [-0.02, 0.02, 0.6, 0.0, 0.0, 0.1]


@dataclass(frozen=True)
class ReportConfig:
    """What ``--report`` measures: points (k = 2 per point), degrees of freedom, buffer rows
    (of ``buffer_points`` points), memory horizons (iterations), timing arguments of
    :func:`~qpvfs.timing.time_call`, and the bench sections run first."""

    points: tuple[int, ...] = (4, 6, 8, 12, 16, 24, 32, 48, 64)
    dofs: tuple[int, ...] = (6, 7, 12, 18, 24, 30)
    buffer: tuple[int, ...] = tuple(range(9))
    buffer_points: int = 8
    memory: tuple[int, ...] = (10_000, 100_000)
    timing: dict = field(default_factory=dict)
    sections: tuple = SECTIONS

    def __post_init__(self):
        for name in ("points", "dofs", "memory"):
            for value in getattr(self, name):
                check_count(name, value, 1)
        check_count("buffer_points", self.buffer_points, 1)
        for b in self.buffer:
            if not 0 <= check_count("buffer", b) < 2 * self.buffer_points:
                raise DomainError(f"buffer rows must lie in [0, {2 * self.buffer_points}) (2 buffer_points "
                                  f"rows); got {b}")


DEFAULT = ReportConfig()


def fit_exponent(sizes, costs) -> float:
    """The least-squares slope of log(cost) against log(size): cost ~ size^slope."""
    x, y = np.asarray(sizes, dtype=float), np.asarray(costs, dtype=float)
    if x.size < 2 or np.unique(x).size < 2 or not (np.all(x > 0) and np.all(y > 0)):
        raise DomainError(f"fit_exponent needs two or more distinct positive sizes and positive costs; "
                          f"got sizes {x.tolist()} and costs {y.tolist()}")
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def _law_rows(sweep: str, size: int, J, e, h, g, timing: dict) -> list[dict]:
    """The law ``classical`` (``continuous`` for the b sweep) as the loop calls it, closed
    form and QPs, on (J, e, h, g) with e cycling through 32 seeded perturbations."""
    errors = itertools.cycle(e + 0.05 * np.abs(e).max() * np.random.default_rng(size).standard_normal((32, e.size)))
    name = "continuous" if sweep == "b" else "classical"
    rows = []
    for formulation, backend in (("closed_form", None), *_SWEEP_QP):
        law = get_law(name, formulation, backend)
        law.command_unchecked(J, e, h, g)  # the solver objects, outside the timing
        series = f"law {name}" + ("" if backend is None else f" {formulation} {backend}")
        rows.append({"sweep": sweep, "size": size, "series": series,
                     **time_call(lambda law=law: law.command_unchecked(J, next(errors), h, g), **timing)})
    return rows


def _loop_rows(sweep: str, size: int, scenario, timing: dict) -> list[dict]:
    loop = ClosedLoop(scenario, scenario.run("classical"), iterations=1)
    row = loop_row("closed loop classical", loop, **timing)
    return [{"sweep": sweep, "size": size, "series": row.pop("name"), **row},
            *_law_rows(sweep, size, *law_inputs(loop), timing)]


def _circle(p: int) -> np.ndarray:
    """p points on a circle of radius 0.1 m (object frame, z = 0)."""
    angle = 2 * np.pi * np.arange(p) / p
    return np.column_stack([0.1 * np.cos(angle), 0.1 * np.sin(angle), np.zeros(p)])


def features_sweep(config: ReportConfig = DEFAULT) -> list[dict]:
    """Cost against k = 2p features: seed 003 Case 1's servo on p points (all in view)."""
    rows = []
    for p in config.points:
        scenario = free_camera_scenario(_circle(p), [0, 0, 0.5, 0, 0, 0], [-0.1, 0.1, 1.0, 0, 0, 0],
                                        [{"label": "classical", "law": "classical", "params": {"gain": 0.5}}])
        rows += _loop_rows("k", 2 * p, scenario, config.timing)
    return rows


def dof_sweep(config: ReportConfig = DEFAULT) -> list[dict]:
    """Cost against n: the built-in arms for n = 6, 7, serial chains otherwise."""
    base = dataclasses.replace(load_scenario("seed003_case2_arm7_posture"), initial=pose_to_se3(_ARM_INITIAL))
    rows = []
    for n in config.dofs:
        builtin = {6: "arm6", 7: "arm7"}.get(n)
        scenario = dataclasses.replace(base, robot=RobotSpec(kind=builtin)) if builtin else chain_scenario(base, n)
        rows += _loop_rows("n", n, scenario, config.timing)
    return rows


def buffer_sweep(config: ReportConfig = DEFAULT) -> list[dict]:
    """Cost of law (43) against its b buffer rows (k = 2 ``buffer_points``, n = 6)."""
    rows = []
    for b in config.buffer:
        J, e, h, g = problem(k=2 * config.buffer_points, b=b)
        rows += _law_rows("b", b, J, e, h, g, config.timing)
    return rows


def memory_sweep(config: ReportConfig = DEFAULT) -> list[dict]:
    """Peak traced memory (bytes) of ``simulate`` over each horizon of ``config.memory``:
    seed 003 Case 1, ``classical``, never stopping at the tolerance."""
    scenario = load_scenario("seed003_case1")
    rows = []
    for iterations in config.memory:
        tracemalloc.start()
        try:
            start = perf_counter()
            simulate(scenario, scenario.run("classical"), iterations=iterations)
            seconds = perf_counter() - start
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        rows.append({"iterations": iterations, "peak_bytes": peak, "bytes_per_iteration": peak / iterations,
                     "traced_s": seconds})
    return rows


def _series(rows: list[dict], sweep: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out: dict[str, tuple[list, list]] = {}
    for row in rows:
        if row["sweep"] == sweep:
            sizes, ratios = out.setdefault(row["series"], ([], []))
            sizes.append(2.0 ** row["size"] if sweep == "b" else row["size"])
            ratios.append(row["ratio"])
    return {name: (np.array(x), np.array(y)) for name, (x, y) in out.items()}


_AXES = {
    "k": ("features k (2 per image point)", "cost_vs_features.png"),
    "n": ("degrees of freedom n (built-in 6-, 7-DOF arms; serial chains beyond)", "cost_vs_dof.png"),
    "b": ("subsets of the b buffer rows, 2^b", "cost_vs_buffer.png"),
    "depth": ("stack depth (levels of 2 rows, n = 7)", "cost_vs_depth.png"),
}


def _sweep_figure(series, sweep: str, svd_us: float):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context(_FONT):
        fig, ax = plt.subplots(figsize=(6.0, 4.0), layout="constrained")
        for name, (x, y) in series.items():
            slope = fit_exponent(x, y) if x.size > 1 else float("nan")
            ax.loglog(x, y, "o-", label=f"{name} (exponent {slope:.2f})")
        _plain_ticks(ax.yaxis)
        _plain_ticks(ax.xaxis, at=next(iter(series.values()))[0])
        ax.set_xlabel(_AXES[sweep][0])
        ax.set_ylabel(f"cost per call (x svd 8x6 = {svd_us:.0f} µs here)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    return fig


def _plain_ticks(axis, at=None) -> None:
    """Tick labels of a log axis as plain numbers (6, 10, 20): at the values ``at``, or at
    the decades and, where the axis spans under two decades, the minor ticks."""
    from matplotlib.ticker import FuncFormatter, LogFormatter, NullFormatter

    if at is None:
        axis.set_major_formatter(LogFormatter(labelOnlyBase=False))
        axis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(2, 0.5)))
        return
    axis.set_ticks(at)
    axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    axis.set_minor_formatter(NullFormatter())


_FORM_LAWS = ("classical", "continuous", "large_projection")
_FORM_COLORS = {"closed": "tab:gray", "wls": "tab:blue", "hqp": "tab:orange"}


def _formulation_rows(rows: list[dict]) -> dict[str, dict[str, float]]:
    """law -> {"closed form" or "<formulation> <backend>": ratio} from the solver grid."""
    out: dict[str, dict[str, float]] = {law: {} for law in _FORM_LAWS}
    for row in rows:
        if row.get("section") != "solvers":
            continue
        words = row["name"].split()
        if words[0] == "closed_form" and words[1] in out:
            out[words[1]]["closed form"] = row["ratio"]
        elif len(words) == 3 and words[0] in ("wls", "hqp") and words[1] in out:
            out[words[1]][f"{words[0]} {words[2]}"] = row["ratio"]
    return {law: cells for law, cells in out.items() if cells}


def _formulation_labels(table: dict[str, dict[str, float]]) -> list[str]:
    """Closed form, then wls, then hqp, each on the backends in the bench's order."""
    order = {"closed": 0, "wls": 1, "hqp": 2}
    backends = {name: i for i, name in enumerate(DEFAULT_BACKENDS)}
    keys = {key for cells in table.values() for key in cells}
    return sorted(keys, key=lambda k: (order[k.split()[0]], backends.get(k.split()[-1], len(backends)), k))


def _formulation_figure(table: dict[str, dict[str, float]], svd_us: float):
    import matplotlib.pyplot as plt

    labels = _formulation_labels(table)
    values = [v for cells in table.values() for v in cells.values()]
    with plt.rc_context(_FONT):
        fig, axes = plt.subplots(1, len(table), figsize=(3.0 * len(table) + 1.5, 0.25 * len(labels) + 1.5),
                                 sharey=True, layout="constrained", squeeze=False)
        for ax, (law, cells) in zip(axes[0], table.items()):
            y = np.arange(len(labels))
            left = 0.5 * min(values)
            ax.barh(y, [cells.get(label, np.nan) - left for label in labels], left=left,
                    color=[_FORM_COLORS[label.split()[0]] for label in labels])
            ax.set_xscale("log")
            _plain_ticks(ax.xaxis)
            ax.set_yticks(y, labels)
            ax.invert_yaxis()
            ax.set_title(f"law {law} (k=8, n=6, b=2, with g)")
            ax.set_xlabel(f"cost per call (x svd 8x6 = {svd_us:.0f} µs)")
            ax.grid(True, axis="x", which="both", alpha=0.3)
    return fig


_NOTES = {
    "k": "p points on a circle of radius 0.1 m, all in view (h = 1), seed 003 Case 1's poses and camera; the "
         "laws on the loop's first inputs.",
    "n": "Seed 003 Case 2's target with the posture task g = -0.5 (q - q_mid), from a pose near the goal. At "
         "n = 6 the task has full rank: hqp's second level (the secondary motion) has nothing left and is "
         "skipped, one QP instead of a cascade.",
    "b": "Law (43) on a seeded task (k = 16, n = 6, b rows in the buffer, one row off, with g). The exponent "
         "against 2^b is 1 when the subsets the continuous inverse (40) sums dominate the cost, below 1 while "
         "the fixed cost does.",
    "depth": "A stack of tasks (qpvfs.hierarchy, docs/hierarchy.md): depth levels of 2 rows (one in the buffer, the "
             "last level at activation 0.7, with g), each method in closed form and on its QP formulations (the bench "
             "section 'hierarchy').",
}


def _markdown(result: dict, exponents: dict, table: dict) -> str:
    cal, machine = result["calibration"], result["machine"]
    env = cal["environment"]
    lines = [
        "# Performance: cost per iteration as a ratio to numpy.linalg.svd (8x6)",
        "",
        f"Generated by `qpvfs bench --report` in {result['wall_s']:.0f} s (Python {machine['python']}, "
        f"{machine['cpu']}, pinned to CPU {machine['pinned_cpu']}). Every figure is a ratio of medians to the "
        f"calibration, {CALIBRATION}, timed in short batches interleaved with the row's own batches on one "
        "core: the machine is shared with other jobs and swings by 1.5x or more from minute to minute, so "
        "absolute µs mean little; the ratios repeat within about 10 % from one run to the next (a few rows "
        "more). Compare ratios within one run.",
        "",
        f"Code measured: commit {result['commit'] or 'unknown (not a git checkout)'}, with the kernel switch "
        f"`QPVFS_KERNELS` on {'numba' if result['compiled'] else 'numpy (the reference)'}.",
        "",
        "## Calibration",
        "",
        f"- {CALIBRATION}: median {cal['median_us']:.1f} µs over the interleaved calibrations of the rows "
        f"and sweeps (their medians range from {cal['min_us']:.1f} to {cal['max_us']:.1f} µs)",
        f"- numpy {env['numpy']}, BLAS/LAPACK build: {env['blas']['blas']}",
        f"- OpenBLAS at run time: {env['openblas_runtime']}",
        f"- SIMD: {env['simd']}",
        f"- environment: {env['env']}",
        "",
        "## Targets (issue 11)",
        "",
        "| target | measured | target | verdict |",
        "| --- | ---: | ---: | --- |",
    ]
    for c in result["targets"]:
        value = "not measured" if c["value"] is None else f"{c['value']:.2f} {c['unit']}"
        verdict = ("met" if c["met"] else "missed") + (" (stretch, not checked)" if c["stretch"] else "")
        bound = f"{c['bound']:g}{' s' if c['unit'] == 's' else 'x'}"
        lines.append(f"| {c['target'].strip()} | {value} | {'>=' if c['at_least'] else '<='} {bound} | {verdict} |")
    first = [row for row in result["rows"] if "total_s" in row]
    if first:
        lines += ["", "## First call (fresh interpreter, s)", "",
                  "`import qpvfs`, then one iteration of each closed-loop case of the bench and one wls QP on "
                  "proxsuite (numba kernels compiled into an empty cache, then loaded from it; interpreter "
                  "start-up in \"process\").", "",
                  "| | import qpvfs | first iterations | total | process |", "| --- | ---: | ---: | ---: | ---: |"]
        lines += [f"| {row['name']} | {row['import_s']:.2f} | {row['first_calls_s']:.2f} | {row['total_s']:.2f} | "
                  f"{row['process_s']:.2f} |" for row in first]
    for sweep, (label, png) in _AXES.items():
        if sweep not in exponents:
            continue
        lines += ["", f"## Cost against {label.split(' (')[0]}", "", f"![cost against {sweep}]({png})", "",
                  "| series | fitted exponent | " + " | ".join(f"{sweep}={x:g}" for x in exponents[sweep]["sizes"])
                  + " |",
                  "| --- | ---: |" + " ---: |" * len(exponents[sweep]["sizes"])]
        for name, (slope, ratios) in exponents[sweep]["series"].items():
            lines.append(f"| {name} | {slope:.2f} | " + " | ".join(f"{r:.2f}" for r in ratios) + " |")
        lines += ["", _NOTES[sweep]]
    if table:
        labels = _formulation_labels(table)
        lines += ["", "## Closed form, wls and hqp on each backend (k = 8, n = 6, b = 2, with g; x svd)", "",
                  "![formulations](formulations.png)", "", "| | " + " | ".join(table) + " |",
                  "| --- |" + " ---: |" * len(table)]
        lines += [f"| {label} | " + " | ".join(f"{cells[label]:.2f}" if label in cells else "–"
                                               for cells in table.values()) + " |" for label in labels]
    memory = result["memory"]
    if memory:
        lines += ["", "## Peak memory of a long run (tracemalloc)", "",
                  "seed 003 Case 1, `classical`, through `simulate` (the log, the derived trajectory arrays and "
                  "everything else the run allocates).", "",
                  "| iterations | peak MB | bytes per iteration |", "| ---: | ---: | ---: |"]
        lines += [f"| {m['iterations']:,} | {m['peak_bytes'] / 1e6:.1f} | {m['bytes_per_iteration']:.0f} |"
                  for m in memory]
        if len(memory) > 1:
            slope = (memory[-1]["peak_bytes"] - memory[0]["peak_bytes"]) / (memory[-1]["iterations"]
                                                                          - memory[0]["iterations"])
            lines += ["", f"Growth between the two horizons: {slope:.0f} bytes per iteration."]
    lines += ["", "Regenerate with `qpvfs bench --report` (a few minutes on a 2-core machine); "
              "`qpvfs bench --check` exits 1 when a target is missed.", ""]
    return "\n".join(lines)


def write_report(out=Path("reports/performance"), config: ReportConfig = DEFAULT) -> dict:
    """Run the bench sections of ``config``, the sweeps and the memory runs; write
    ``out/report.md``, its figures (PNG, 150 dpi) and ``out/results.json`` (replacing ``out``
    once everything is written); returns the bench's result with ``sweeps``, ``memory``
    and ``wall_s``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = out_folder(out)  # a folder (created), writable: checked before the long run
    start = perf_counter()
    result = run(config.sections)
    with one_core():
        sweeps = features_sweep(config) + dof_sweep(config) + buffer_sweep(config)
    result.update(sweeps=sweeps, memory=memory_sweep(config), wall_s=perf_counter() - start,
                  calibration=calibration_summary(result["rows"] + sweeps), commit=_commit(), compiled=compiled())
    svd_us = result["calibration"]["median_us"]
    exponents, table = {}, _formulation_rows(result["rows"])
    with staged_folder(out) as folder:
        depth = [row for row in result["rows"] if row.get("sweep") == "depth"]  # the hierarchy section's
        for sweep, (_, png) in _AXES.items():
            series = _series(sweeps + depth, sweep)
            if not series:
                continue
            sizes = next(iter(series.values()))[0]
            exponents[sweep] = {"sizes": np.log2(sizes) if sweep == "b" else sizes,
                                "series": {name: (fit_exponent(x, y) if x.size > 1 else float("nan"), y)
                                           for name, (x, y) in series.items()}}
            fig = _sweep_figure(series, sweep, svd_us)
            fig.savefig(inside(folder, png), dpi=FIGURE_DPI)
            plt.close(fig)
        if table:
            fig = _formulation_figure(table, svd_us)
            fig.savefig(inside(folder, "formulations.png"), dpi=FIGURE_DPI)
            plt.close(fig)
        result["exponents"] = {sweep: {name: slope for name, (slope, _) in e["series"].items()}
                               for sweep, e in exponents.items()}
        (folder / "report.md").write_text(_markdown(result, exponents, table))
        (folder / "results.json").write_text(json_text(result))
    return result


def _commit() -> str | None:
    """The git commit of the measured code (a dirty tree marked), or None outside a checkout."""
    try:
        done = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).parent,
                              capture_output=True, text=True, check=False, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return (done.stdout.strip() or None) if done.returncode == 0 else None


