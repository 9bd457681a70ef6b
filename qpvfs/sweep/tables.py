"""The tables of a sweep, as CSV files in its folder.

- ``samples.csv``: one row per sample x run: sample, run label, law, formulation,
  backend, status ("converged", "max_iterations", "diverged" or "error"), message,
  iterations and every reproducible metric of :data:`qpvfs.metrics.METRICS`
  (``<metric>.<key>``); identical whatever the engine;
- ``perturbations.csv``: one row per sample: its initial-pose offsets (m, rad), depth
  and intrinsics factors and delay (the pixel noise, drawn per iteration, is left out);
- ``timings.csv``: the machine-dependent columns apart (the law's µs per call, the run's
  wall time, s);
- ``summary.csv``: per run, the success rate (converged, no error) with its Wilson
  interval, the median and 95th percentile of each metric of :data:`SUMMARISED` (the
  continuity metrics, then the secondary task's freedom) with seeded bootstrap intervals;
- ``pairs.csv``: per column of :data:`SMOOTHNESS` and pair of runs, the paired fraction of
  samples where each is smoother (the column lower beyond the regression tolerance), each
  with its Wilson interval, the sign test's p-value and its Holm adjustment over the pairs.
"""

from __future__ import annotations

import csv
import io
import zlib
from dataclasses import replace
from itertools import combinations
from pathlib import Path

import numpy as np

from qpvfs.metrics import tolerances
from qpvfs.output import inside, write_atomic
from qpvfs.sweep.samples import draw_sample
from qpvfs.sweep.statistics import bootstrap_interval, holm, paired, sign_test, wilson_interval

__all__ = ["CONTINUITY", "SMOOTHNESS", "SUMMARISED", "pair_rows", "perturbation_rows", "summary_rows", "write_csv", "write_tables"]

CONTINUITY = ("continuity.max_jump", "continuity.peak_acceleration", "continuity.event_peak_acceleration",
              "continuity.noise_floor", "continuity.event_peak_over_floor", "continuity.chattering",
              "continuity.chattering_at_events")
"""The continuity columns of samples.csv summarised by their median and 95th percentile."""
SUMMARISED = (*CONTINUITY, "freedom.iterations_realised", "freedom.realised_ratio_max")
"""Every samples.csv column summarised: continuity, then the secondary task's freedom."""
SMOOTHNESS = ("continuity.peak_acceleration", "continuity.event_peak_acceleration",
              "continuity.event_peak_over_floor")
"""The columns compared between runs (the lower, the smoother): overall, at the activation
events, and at the events relative to the run's noise floor (the fair comparison under
pixel noise); each its own family of tests for Holm's adjustment."""
_PAIR_COLUMNS = ("run_a", "run_b", "metric", "pairs", "a_smoother", "a_smoother_low", "a_smoother_high",
                 "b_smoother", "b_smoother_low", "b_smoother_high", "ties", "p_value", "p_holm")
_INITIAL = ("initial.tx", "initial.ty", "initial.tz", "initial.rx", "initial.ry", "initial.rz")
_INTRINSICS = ("intrinsics_scale.px", "intrinsics_scale.py", "intrinsics_scale.u0", "intrinsics_scale.v0")
_QUANTILES = {"median": np.median, "p95": lambda x, axis=None: np.percentile(x, 95, axis=axis)}


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def write_csv(path: Path, rows: list[dict], header: tuple[str, ...] = ()) -> Path:
    """``rows`` as a CSV file (atomically): the ``header`` columns, then the others in order
    of first appearance; floats written exactly (``repr``), a missing value as an empty cell."""
    columns = list(dict.fromkeys([*header, *(key for row in rows for key in row)]))
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([_cell(row.get(key)) for key in columns] for row in rows)
    return write_atomic(path, text.getvalue())


def _values(rows: list[dict], column: str) -> np.ndarray:
    return np.array([row[column] for row in rows if row["status"] != "error" and row.get(column) is not None],
                    dtype=float)


def summary_rows(plan, rows: list[dict]) -> list[dict]:
    """One row per run of ``plan``: success rate and the quantiles of :data:`SUMMARISED`,
    each bootstrap seeded by (seed, run label, column)."""
    out = []
    for run in plan.runs:
        mine = [row for row in rows if row["run"] == run.label]
        successes = sum(row["status"] == "converged" for row in mine)
        low, high = wilson_interval(successes, len(mine))
        entry = {"run": run.label, "law": run.law, "formulation": run.formulation, "backend": run.backend or "",
                 "samples": len(mine), "errors": sum(row["status"] == "error" for row in mine),
                 "successes": successes, "success_rate": successes / len(mine),
                 "success_low": low, "success_high": high}
        for column in SUMMARISED:
            x = _values(mine, column)
            for name, statistic in _QUANTILES.items():
                seed = np.random.SeedSequence([plan.seed, zlib.crc32(f"{run.label}/{column}/{name}".encode())])
                interval = bootstrap_interval(x, statistic, seed) if x.size else (None, None)
                entry[f"{column}.{name}"] = float(statistic(x)) if x.size else None
                entry[f"{column}.{name}_low"], entry[f"{column}.{name}_high"] = interval
        out.append(entry)
    return out


def pair_rows(plan, rows: list[dict], column: str) -> list[dict]:
    """One row per pair (a, b) of runs of ``plan``, on the samples where both have a value
    of ``column`` (no error): fractions where a and b are smoother (``column`` lower), each
    with its Wilson interval, the sign test p-value and Holm's adjustment over every pair.
    Values within the column's regression tolerance (:func:`qpvfs.metrics.tolerances`: what
    two machines may differ by) are a tie."""
    tolerance = tolerances()[tuple(column.split(".", 1))]
    by_run = {run.label: {row["sample"]: row for row in rows if row["run"] == run.label
                          and row["status"] != "error" and row.get(column) is not None} for run in plan.runs}
    out = []
    for a, b in combinations(by_run, 2):
        both = [i for i in by_run[a] if i in by_run[b]]
        wins, losses, ties = paired([by_run[a][i][column] for i in both], [by_run[b][i][column] for i in both],
                                    tolerance.rtol, tolerance.atol)
        fractions = [(k / len(both), *wilson_interval(k, len(both))) if both else (None,) * 3 for k in (wins, losses)]
        out.append(dict(zip(_PAIR_COLUMNS, (a, b, column, len(both), *fractions[0], *fractions[1], ties,
                                             sign_test(wins, losses)))))
    for entry, adjusted in zip(out, holm([entry["p_value"] for entry in out])):
        entry["p_holm"] = float(adjusted)
    return out


def perturbation_rows(plan) -> list[dict]:
    """One row per sample of ``plan``: what :func:`~qpvfs.sweep.samples.draw_sample` drew
    (the streams are independent, so leaving the pixel noise out changes nothing else)."""
    spec = replace(plan.spec, pixel_noise=0.0)
    points = len(plan.comparison.scenario.points)
    out = []
    for index in range(plan.samples):
        sample = draw_sample(spec, plan.seed, index, points, plan.iterations)
        out.append({"sample": index, **dict(zip(_INITIAL, sample.initial.tolist())),
                    **{f"depth_scale.{j}": x for j, x in enumerate(sample.depth_scale.tolist())},
                    **dict(zip(_INTRINSICS, sample.intrinsics_scale.tolist())), "delay": sample.delay})
    return out


def write_tables(folder: Path, plan, rows: list[dict], timings: list[dict]) -> tuple[list[dict], list[dict]]:
    """Write samples.csv, perturbations.csv, timings.csv, summary.csv and pairs.csv;
    return the summary and pair rows."""
    summary, pairs = summary_rows(plan, rows), [p for column in SMOOTHNESS for p in pair_rows(plan, rows, column)]
    tables = (("samples", rows), ("perturbations", perturbation_rows(plan)), ("timings", timings),
              ("summary", summary), ("pairs", pairs))
    for name, table in tables:
        write_csv(inside(folder, f"{name}.csv"), table, _PAIR_COLUMNS if name == "pairs" else ())
    return summary, pairs
