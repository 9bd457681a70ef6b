"""The human-readable report of a sweep: ``report.md`` and its figures, from its tables.

``report.md`` states what was swept (N, S, horizon, the perturbations with their units,
the runs), one table per run from summary.csv, the paired comparisons from pairs.csv with
one sentence per pair significant at :data:`ALPHA` after Holm's adjustment, and the
figures with their captions. Numbers have 3 significant digits; nothing in it depends on
the machine, the engine or the date, so two identical sweeps write the same report.md
(the wall times are in timings.csv).

Figures (:data:`~qpvfs.report.figures.DPI`, fonts of at least
:data:`~qpvfs.report.figures.MIN_FONT` pt, a (colour, line style) per run):
:func:`ecdf_figure` (``peak_acceleration.png``) and :func:`success_figure`
(``success.png``). :func:`write_index` writes ``OUT/README.md``, one line per sweep folder
in ``OUT`` with its :func:`headline`.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from qpvfs.metrics import REALISED_THRESHOLD, tolerances
from qpvfs.output import inside, write_atomic
from qpvfs.report.figures import DPI, _styled, styles
from qpvfs.report.tables import markdown_table
from qpvfs.sweep.statistics import CONFIDENCE
from qpvfs.sweep.tables import SMOOTHNESS, SUMMARISED

__all__ = ["ALPHA", "DECADES", "ecdf_figure", "headline", "pair_sentence", "report_text", "success_figure",
           "write_index", "write_report"]

ALPHA = 0.05
"""Family-wise level of the paired comparisons: a pair is significant when its Holm p <= ALPHA."""
DECADES = 2.0
"""An ECDF's x axis is logarithmic when its positive values span more than this many decades."""
_PEAK = "continuity.peak_acceleration"
_NAMES = {"continuity.max_jump": "max ‖Δq̇‖", "continuity.peak_acceleration": "peak ‖Δq̇‖/dt",
          "continuity.event_peak_acceleration": "peak ‖Δq̇‖/dt at events",
          "continuity.noise_floor": "noise floor (median ‖Δq̇‖/dt away from events)",
          "continuity.event_peak_over_floor": "peak at events / noise floor",
          "continuity.chattering": "chattering", "continuity.chattering_at_events": "chattering at events",
          "freedom.iterations_realised": "iterations g realised", "freedom.realised_ratio_max": "max ‖Pg‖/‖g‖"}
_LINESTYLES = ("-", "--", ":", "-.")
_SMOOTHER = {"continuity.peak_acceleration": "peak acceleration",
             "continuity.event_peak_acceleration": "peak acceleration at the activation events",
             "continuity.event_peak_over_floor": "peak acceleration at the events over the run's noise floor"}


def _styles(count: int) -> list[tuple[tuple, str]]:
    """A (colour, line style) per run, the line style changing with every run (so that runs
    with the same curve stay apart); all different up to 20 runs."""
    return [(colour, _LINESTYLES[i % len(_LINESTYLES)]) for i, (colour, _) in enumerate(styles(count))]


def _units(arm: bool) -> dict[str, str]:
    """The unit of each column of :data:`SUMMARISED`: joint space on an arm, the camera twist otherwise."""
    speed, accel = ("rad/s", "rad/s²") if arm else ("m/s and rad/s in one norm", "m/s² and rad/s² in one norm")
    return {"continuity.max_jump": speed, "continuity.peak_acceleration": accel,
            "continuity.event_peak_acceleration": accel, "continuity.noise_floor": accel,
            "continuity.event_peak_over_floor": "ratio", "continuity.chattering": "count",
            "continuity.chattering_at_events": "count", "freedom.iterations_realised": "count",
            "freedom.realised_ratio_max": "ratio"}


def _g(value) -> str:
    """3 significant digits, ``–`` for a missing value."""
    return "–" if value is None else f"{value:.3g}"


def _percent(value) -> str:
    return "–" if value is None else f"{100 * value:.3g} %"


def _interval(value, low, high, percent: bool = False) -> str:
    """``value [low, high]`` (3 significant digits, as percentages if ``percent``)."""
    f = _percent if percent else _g
    return "–" if value is None else f"{f(value)} [{f(low)}, {f(high)}]"


# -- figures ---------------------------------------------------------------------------

@_styled
def ecdf_figure(values: Mapping[str, np.ndarray], xlabel: str) -> Figure:
    """Empirical CDF of each run's ``values`` (label -> 1-D array; empty for a run without a
    sample), as steps; log x axis when the positive values span more than :data:`DECADES`
    decades."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    pooled = np.concatenate([np.asarray(x, dtype=float) for x in values.values()] + [np.zeros(0)])
    for (label, x), (colour, ls) in zip(values.items(), _styles(len(values))):
        x = np.sort(np.asarray(x, dtype=float))
        ax.step(x, np.arange(1, x.size + 1) / max(x.size, 1), where="post", lw=1.2, color=colour, ls=ls,
                label=f"{label} (n = {x.size})")
    if pooled.size and pooled.min() > 0 and np.log10(pooled.max() / pooled.min()) > DECADES:
        ax.set_xscale("log")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of samples (0 to 1)")
    ax.grid(True, which="major", lw=0.4, color="0.85")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)  # outside: curves span the axes
    return fig


@_styled
def success_figure(summary: list[dict]) -> Figure:
    """Each run's success rate (%) with its Wilson interval as error bars (summary.csv's rows)."""
    fig, ax = plt.subplots(figsize=(max(3.2, 1.0 + 0.9 * len(summary)), 3.4))
    for i, (row, (colour, ls)) in enumerate(zip(summary, _styles(len(summary)))):
        rate = 100 * row["success_rate"]
        bars = ax.errorbar([i], [rate], yerr=[[rate - 100 * row["success_low"]], [100 * row["success_high"] - rate]],
                           fmt="o", ms=5, capsize=4, lw=1.2, color=colour, label=row["run"])
        bars[2][0].set_linestyle(ls)
    ax.set_xticks(range(len(summary)), [row["run"] for row in summary], rotation=20, ha="right")
    ax.set_xlim(-0.5, len(summary) - 0.5)
    ax.set_ylim(-3.0, 103.0)
    ax.set_xlabel("run")
    ax.set_ylabel(f"success rate (%, {100 * CONFIDENCE:g} % Wilson interval)")
    ax.grid(True, axis="y", lw=0.4, color="0.85")
    return fig


def _save(fig: Figure, path: Path) -> None:
    """``fig`` as a PNG at :data:`DPI`, written atomically, then closed."""
    try:
        write_atomic(path, lambda file: fig.savefig(file, format="png", dpi=DPI, metadata={"Software": None}))
    finally:
        plt.close(fig)


# -- report.md -------------------------------------------------------------------------

def pair_sentence(pair: dict, alpha: float = ALPHA) -> str | None:
    """The finding of one row of pairs.csv when its Holm p is at most ``alpha`` (else None):
    which run is smoother, in what fraction of the paired samples with its Wilson interval."""
    if pair["p_holm"] is None or pair["p_holm"] > alpha or not pair["pairs"]:
        return None
    n, a, b = pair["pairs"], pair["a_smoother"], pair["b_smoother"]
    if a == b:
        return None
    winner, loser, side = (pair["run_a"], pair["run_b"], "a") if a > b else (pair["run_b"], pair["run_a"], "b")
    share, low, high = (pair[f"{side}_smoother{end}"] for end in ("", "_low", "_high"))
    return (f"{winner} is smoother than {loser} ({_SMOOTHER.get(pair['metric'], pair['metric'])}) in "
            f"{_interval(share, low, high, percent=True)} of {n} paired samples (Holm p = {_g(pair['p_holm'])}).")


def _swept(plan) -> list[str]:
    """What was swept: N, S, horizon, tolerance, each perturbation with its unit."""
    spec, scenario = plan.spec, plan.comparison.scenario
    t, r = spec.initial[:3], np.degrees(spec.initial[3:])
    lines = [f"- samples N = {plan.samples}, seed S = {plan.seed} (sample i drawn from (S, i) alone; every run "
             "sees the same samples)",
             f"- horizon: {plan.iterations} iterations of dt = {_g(scenario.dt)} s "
             f"({_g(plan.iterations * scenario.dt)} s); converged when ‖e‖ <= {_g(scenario.tolerance)} by then",
             f"- initial pose offsets, uniform in ± (tx, ty, tz) = ({', '.join(map(_g, t))}) m and "
             f"± (θux, θuy, θuz) = ({', '.join(map(_g, r))}) deg",
             "- pixel noise: " + (f"Gaussian, std {_g(spec.pixel_noise)} px on each measured image coordinate, "
                                  "every iteration" if spec.pixel_noise else "none"),
             "- depth in L: " + (f"each point's Z times 1 + U(-a, a), a = {_g(spec.depth_error)} (relative), once per "
                                 "sample" if spec.depth_error else "exact"),
             "- intrinsics of the law (px, py, u0, v0): " + (
                 f"each times 1 + U(-a, a), a = {_g(spec.intrinsics_error)} (relative), once per sample"
                 if spec.intrinsics_error else "exact"),
             f"- one-period command delay: {'on' if spec.delay else 'off'}"]
    return lines


def _runs_table(plan) -> str:
    return markdown_table(["run", "law", "formulation", "backend"],
                          [[r.label, r.law, r.formulation, r.backend or "–"] for r in plan.runs])


def _run_section(row: dict, units: dict[str, str]) -> list[str]:
    """The table of one row of summary.csv."""
    head = (f"{row['successes']} of {row['samples']} samples converged: "
            f"{_interval(row['success_rate'], row['success_low'], row['success_high'], percent=True)} "
            f"(Wilson {100 * CONFIDENCE:g} % interval); {row['errors']} errors.")
    rows = [[f"{_NAMES[c]} ({units[c]})", *(_interval(row[f"{c}.{q}"], row[f"{c}.{q}_low"], row[f"{c}.{q}_high"])
                                          for q in ("median", "p95"))] for c in SUMMARISED]
    table = markdown_table(["metric", "median [95 %]", "95th percentile [95 %]"], rows, [str] * 3)
    return [f"### {row['run']}", "", head, "", table, ""]


def _tolerance(column: str) -> str:
    """The tie tolerance of ``column`` in words."""
    tol = tolerances()[tuple(column.split(".", 1))]
    return f"{_g(100 * tol.rtol)} % + {_g(tol.atol)}"


def _pairs_table(pairs: list[dict]) -> str:
    rows = [[p["run_a"], p["run_b"], p["pairs"],
             *(_interval(p[f"{x}_smoother"], p[f"{x}_smoother_low"], p[f"{x}_smoother_high"], percent=True)
               for x in "ab"), p["ties"], _g(p["p_value"]), _g(p["p_holm"])] for p in pairs]
    return markdown_table(["a", "b", "pairs", "a smoother [95 %]", "b smoother [95 %]", "ties", "sign-test p",
                           "Holm p"], rows, [str] * 8)


def report_text(plan, summary: list[dict], pairs: list[dict], figures: Mapping[str, str]) -> str:
    """The text of report.md: ``summary`` and ``pairs`` the rows of summary.csv and
    pairs.csv, ``figures`` file name -> caption."""
    c, arm = plan.comparison, plan.comparison.scenario.robot.kind != "free_camera"
    units = _units(arm)
    lines = [f"# Sweep of {c.name}: {plan.samples} perturbed samples of {c.scenario.name}", "",
             "## What was swept", "", *_swept(plan), "", _runs_table(plan), "",
             "## Runs", "",
             "Success: status converged (by the horizon, without error). Quantiles over the samples without "
             f"error, with {100 * CONFIDENCE:g} % percentile-bootstrap intervals; peak ‖Δq̇‖/dt at events is "
             "taken over the buffer transits of the features, the noise floor is the median ‖Δq̇‖/dt away from "
             "them (under pixel noise, the noise's own), and their ratio reads an event's peak against that "
             "background; chattering counts the reversals of q̇; g realised: ‖part of q̇ due to g‖ >= "
             f"{REALISED_THRESHOLD:g} ‖g‖.", ""]
    for row in summary:
        lines += _run_section(row, units)
    lines += ["## Paired comparisons", ""]
    for metric in SMOOTHNESS:
        family = [p for p in pairs if p["metric"] == metric]
        if not family:
            continue
        found = [s for s in map(pair_sentence, family) if s]
        lines += [f"### {_SMOOTHER[metric]}", "",
                  f"On the samples where both runs have a value (no error): the fraction where each is smoother "
                  f"(lower {_NAMES[metric]}, by more than {_tolerance(metric)}: closer values are a tie) with its "
                  f"Wilson interval, the exact sign test (ties dropped) and Holm's adjustment over the "
                  f"{len(family)} pairs.", "", _pairs_table(family), "",
                  *(found or [f"No pair differs at {100 * ALPHA:g} % after Holm's adjustment."]), ""]
    if not pairs:
        lines += ["One run: nothing to compare.", ""]
    lines += ["## Figures", ""]
    for number, (name, text) in enumerate(figures.items(), 1):
        lines += [f"![{name}]({name})", "", f"*Figure {number}. {text}*", ""]
    return "\n".join(lines)


def write_report(folder: Path, plan, rows: list[dict], summary: list[dict], pairs: list[dict]) -> Path:
    """Write the figures and report.md of the sweep ``plan`` into ``folder`` from the rows
    of samples.csv, summary.csv and pairs.csv; return report.md's path."""
    arm = plan.comparison.scenario.robot.kind != "free_camera"
    peaks = {run.label: np.array([r[_PEAK] for r in rows if r["run"] == run.label and r["status"] != "error"
                                  and r.get(_PEAK) is not None], dtype=float) for run in plan.runs}
    _save(ecdf_figure(peaks, f"peak ‖Δq̇‖/dt ({_units(arm)[_PEAK]})"), inside(folder, "peak_acceleration.png"))
    _save(success_figure(summary), inside(folder, "success.png"))
    figures = {
        "peak_acceleration.png": "Empirical CDF of each run's peak ‖Δq̇‖/dt over the samples without error (n in "
                                 "the legend): the height at x is the fraction of samples whose peak is at most x; "
                                 "a curve to the left is a smoother run. Log x axis when the values span more than "
                                 f"{DECADES:g} decades.",
        "success.png": f"Success rate of each run (converged by the horizon, without error) with its "
                       f"{100 * CONFIDENCE:g} % Wilson interval as error bars.",
    }
    return write_atomic(inside(folder, "report.md"), report_text(plan, summary, pairs, figures))


# -- the index of a folder of sweeps ---------------------------------------------------

def _dominant(pairs: list[dict], metric: str, alpha: float) -> str | None:
    """The sentence naming the run smoother than every other one on ``metric`` (each pair
    significant at ``alpha`` after Holm) but those it ties with in most samples (its twin
    formulations), with its smallest share; None if there is none."""
    family = [p for p in pairs if p["metric"] == metric and p["pairs"]]
    for run in dict.fromkeys(r for p in family for r in (p["run_a"], p["run_b"])):
        wins, twins = [], []
        for p in family:
            if run not in (p["run_a"], p["run_b"]):
                continue
            side, other = ("a", "b") if p["run_a"] == run else ("b", "a")
            if p["ties"] / p["pairs"] > 0.5:
                twins.append(f"{p[f'run_{other}']} in {_percent(p['ties'] / p['pairs'])}")
            elif p["p_holm"] <= alpha and p[f"{side}_smoother"] > p[f"{other}_smoother"]:
                wins.append((p[f"{side}_smoother"], p[f"{side}_smoother_low"], p[f"{side}_smoother_high"], p["p_holm"]))
            else:
                break
        else:
            if wins:
                share, low, high, _ = min(wins)
                tied = f" (tied with {', '.join(twins)} of the samples)" if twins else ""
                return (f"smoothest ({_SMOOTHER[metric]}): {run}{tied}, smoother than each other run in at least "
                        f"{_interval(share, low, high, percent=True)} of the paired samples "
                        f"(Holm p <= {_g(max(w[3] for w in wins))})")
    return None


def headline(summary: list[dict], pairs: list[dict], alpha: float = ALPHA) -> str:
    """One line of findings of a sweep from its summary.csv and pairs.csv rows: each run's
    success rate with its interval, then the run smoother than all others at the events
    (else overall), or the run that realises g longest when no run is."""
    rates = ", ".join(f"{r['run']} {_interval(r['success_rate'], r['success_low'], r['success_high'], percent=True)}"
                      for r in summary)
    found = _dominant(pairs, SMOOTHNESS[1], alpha) or _dominant(pairs, SMOOTHNESS[0], alpha)
    if found is None:
        key = "freedom.iterations_realised.median"
        best = max(summary, key=lambda r: -1.0 if r.get(key) is None else r[key])
        found = (f"no run is smoother than all others; g realised longest by {best['run']} (median "
                 f"{_interval(best[key], best[key + '_low'], best[key + '_high'])} iterations)"
                 if best.get(key) else "no run is smoother than all others")
    return f"converged: {rates}; {found}"


def _table(path: Path) -> list[dict]:
    """The rows of a sweep's CSV table, numbers as floats and empty cells as None."""
    def cell(text: str):
        if text == "":
            return None
        try:
            return float(text)
        except ValueError:
            return text
    with open(path, newline="", encoding="utf-8") as file:
        return [{key: cell(value) for key, value in row.items()} for row in csv.DictReader(file)]


def write_index(out: Path) -> Path:
    """``out/README.md``: one line per finished sweep in ``out`` (a folder with summary.csv
    and pairs.csv): its report, N and :func:`headline`."""
    lines = ["# qpvfs sweeps", "", "Generated by `qpvfs sweep COMPARISON --out` this folder; each sweep folder holds "
             "report.md, samples.csv, summary.csv, pairs.csv, perturbations.csv, timings.csv and figures "
             "(docs/comparisons.md).", "", "| sweep | samples | finding |", "|---|---|---|"]
    for folder in sorted(p for p in Path(out).iterdir() if (p / "summary.csv").is_file() and (p / "pairs.csv").is_file()):
        summary = _table(folder / "summary.csv")
        lines.append(f"| [{folder.name}]({folder.name}/report.md) | {int(summary[0]['samples'])} | "
                     f"{headline(summary, _table(folder / 'pairs.csv'))} |")
    return write_atomic(inside(Path(out), "README.md"), "\n".join(lines) + "\n")
