"""The peers report, ``DIR/peers/``: qpvfs's laws and formulations against pink on the four
bundled peer comparisons (:data:`PEER_COMPARISONS`), from their documents of one ``qpvfs
report`` run.

Per comparison, each run's continuity, secondary-task freedom and convergence
(``report.md``, ``metrics.json``), and its median µs per call with the ratios of pink's
cost to it and of it to the closed form's, all from that one run (``timings.md``,
``timings.json`` and the figure ``cost.png``: machine-dependent). A run's pink
(closed-form) reference is the pink (closed-form) run of the same law with the same
parameters, else the first of that law.
The robot's kinematics update is counted in neither cost (``docs/peers.md``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from qpvfs.comparison import load_comparison
from qpvfs.output import inside, staged_folder
from qpvfs.report.comparison import TIE_RTOL
from qpvfs.report.io import json_text
from qpvfs.report.tables import markdown_table, page_header, timings_header

__all__ = ["NOT_RUN", "PEER_COMPARISONS", "cost_figure", "cost_rows", "reference", "run_rows", "write_peers_report"]

#: The bundled comparisons of qpvfs against its peers, in the report's order.
PEER_COMPARISONS = ("peers_exp1", "peers_exp1_panda", "peers_case2", "peers_case2_panda")

#: Peers not run, with the reason (checked with ``pip install --dry-run``, docs/peers.md).
NOT_RUN = (
    ("TSID", "`tsid` 1.10.0 requires `libtsid` 1.10.0, of which only the source distribution exists; "
             "building it needs CMake and network access"),
    ("placo", "0.10.2 installs only by downgrading pin 4.1.0 to 3.8.0 and numpy 2.4.6 to 2.3.5, and takes "
              "custom tasks only in C++ (an image-point task with per-row activation cannot be written in Python)"),
)


def reference(runs: dict[str, dict], label: str, formulation: str) -> str | None:
    """The run of ``formulation`` with the law of run ``label``: the first with its
    parameters, else the first of that law; None if there is none."""
    law, params = runs[label]["law"], runs[label]["params"]
    same = [other for other, m in runs.items() if m["formulation"] == formulation and m["law"] == law]
    return next((other for other in same if runs[other]["params"] == params), same[0] if same else None)


def _has_events(document: dict) -> bool:
    return any(m["continuity"]["events"] for m in document["runs"].values())


def run_rows(document: dict, arm: bool) -> tuple[list[str], list[list]]:
    """Header (with units) and rows of a comparison's runs: peak accel (and at events, in a
    comparison with events: None for a run without any), chattering, freedom, convergence."""
    events = _has_events(document)
    unit = "rad/s²" if arm else "twist/s"
    header = ["run", "law", "formulation", "backend", f"peak accel ({unit})",
              *([f"peak accel at events ({unit})"] * events), "chattering (reversals)", "iters g realised",
              "max ‖Pg‖/‖g‖ (1)", "converged", "iters to tol", "final ‖e‖ (1)"]
    rows = []
    for label, m in document["runs"].items():
        c = m["continuity"]
        at_events = [c["event_peak_acceleration"] if c["events"] else None] * events
        rows.append([label, m["law"], m["formulation"], m["backend"], c["peak_acceleration"], *at_events,
                     c["chattering"], m["freedom"]["iterations_realised"], m["freedom"]["realised_ratio_max"],
                     m["convergence"]["converged"], m["convergence"]["iterations_to_tol"],
                     m["convergence"]["final_error"]])
    return header, rows


def cost_rows(document: dict) -> tuple[list[str], list[list]]:
    """Header and rows of a comparison's costs: each run's median µs per call, pink's
    reference run, pink's median over the run's, the run's over its closed form's."""
    runs = document["runs"]
    median = {label: m["cost"]["median_us"] if m.get("cost") else None for label, m in runs.items()}

    def ratio(numerator, denominator):
        a, b = median.get(numerator), median.get(denominator)
        return a / b if a is not None and b else None

    header = ["run", "law", "formulation", "backend", "median µs", "pink run", "pink ÷ run (×)",
              "run ÷ closed form (×)"]
    rows = []
    for label, m in runs.items():
        pink, closed = reference(runs, label, "pink"), reference(runs, label, "closed_form")
        rows.append([label, m["law"], m["formulation"], m["backend"], median[label], pink or "–",
                     ratio(pink, label), ratio(label, closed)])
    return header, rows


def _text(value) -> str:
    return "–" if value is None else f"{value:.3g}"


def _close(a, b) -> bool:
    """Equal within :data:`TIE_RTOL` (relative) or 1e-9 (absolute, the resolution of 0)."""
    return a == b or (a is not None and b is not None and abs(a - b) <= max(TIE_RTOL * max(abs(a), abs(b)), 1e-9))


def _findings(document: dict) -> tuple[str, str]:
    """One sentence and its short form for the index: each pink run against qpvfs's wls of
    the same law and parameters (else the closed form; it matches when peak accel,
    iterations to tolerance and max ‖Pg‖/‖g‖ agree within :data:`TIE_RTOL`), pink's
    smoothest against (43), pink's freedom against (29)/(31)."""
    runs = document["runs"]
    peak = {label: m["continuity"]["peak_acceleration"] for label, m in runs.items()}
    pink = [label for label, m in runs.items() if m["formulation"] == "pink"]
    if not pink:
        return "no pink run", "no pink run"
    parts, matched = [], 0
    for label in pink:
        other = reference(runs, label, "wls")
        if other is None or runs[other]["params"] != runs[label]["params"]:
            other = reference(runs, label, "closed_form")
        if other is None:
            continue
        a, b = runs[label], runs[other]
        pairs = (("peak accel", peak[label], peak[other]),
                 ("iterations to tolerance", *(m["convergence"]["iterations_to_tol"] for m in (a, b))),
                 ("max ‖Pg‖/‖g‖", *(m["freedom"]["realised_ratio_max"] for m in (a, b))))
        differ = [f"{name} {_text(x)} against {_text(y)}" for name, x, y in pairs if not _close(x, y)]
        matched += not differ
        parts.append(f"{label} differs from {other} ({', '.join(differ)})" if differ else
                     f"{label} matches {other} (peak accel {_text(peak[label])})")
    short = [f"pink matches qpvfs's counterpart in {matched}/{len(parts)} runs"] if parts else []
    smooth = [label for label, m in runs.items() if m["law"] == "continuous"]
    if smooth:
        best, c = min(pink, key=peak.get), min(smooth, key=peak.get)
        ratio = peak[best] / max(peak[c], 1e-300)
        parts.append(f"(43) ({c}) peaks at {peak[c]:.3g}, {ratio:.3g}x below pink's smoothest "
                     f"({best}, {peak[best]:.3g})")
        short.append(f"(43) {ratio:.3g}x smoother than pink's smoothest")
    free = {label: runs[label]["freedom"] for label in pink}
    projections = [label for label, m in runs.items() if m["law"].startswith("large_projection")]
    if projections and any(f["realised_ratio_max"] for f in free.values()):
        most = max(free, key=lambda label: free[label]["realised_ratio_max"])
        longest = max(projections, key=lambda label: runs[label]["freedom"]["iterations_realised"])
        share, count = free[most]["realised_ratio_max"], runs[longest]["freedom"]["iterations_realised"]
        parts.append(f"pink realises at most {share:.2%} of g ({most}, more than half for "
                     f"{free[most]['iterations_realised']} iterations) where "
                     + ", ".join(f"{label} does for {runs[label]['freedom']['iterations_realised']}"
                                 for label in projections))
        short.append(f"pink realises at most {share:.2%} of g, {longest} more than half for {count} iterations")
    return "; ".join(parts), ", ".join(short)


def _cost_finding(rows: list[list]) -> str:
    """One sentence from the rows of :func:`cost_rows`: pink's median over each run's of the
    same law, from one run's timings."""
    text = [f"{row[0]} {row[6]:.2g}x" for row in rows if row[2] != "pink" and row[6] is not None]
    return "pink's median over the run's: " + (", ".join(text) if text else "no other run of its laws")


#: Marker of each formulation in the cost figure.
_MARKERS = {"closed_form": "o", "wls": "s", "hqp": "^", "pink": "D"}


def cost_figure(documents: Sequence[dict], arms: dict[str, bool]):
    """Median µs per call against peak accel, one point per run, log axes; a panel per
    robot (peak accel's unit differs), a colour per comparison, a marker per formulation."""
    import matplotlib.pyplot as plt

    from qpvfs.report.figures import styles

    robots = [arm for arm in (False, True) if any(arms[d["comparison"]] is arm for d in documents)]
    with plt.rc_context({"font.size": 9, "legend.fontsize": 8, "figure.constrained_layout.use": True}):
        fig, axes = plt.subplots(1, len(robots), figsize=(5.0 * len(robots), 4.0), squeeze=False)
        for ax, arm in zip(axes[0], robots):
            chosen = [d for d in documents if arms[d["comparison"]] is arm]
            for document, (colour, _) in zip(chosen, styles(len(chosen))):
                for formulation, marker in _MARKERS.items():
                    points = [(m["continuity"]["peak_acceleration"], m["cost"]["median_us"])
                              for m in document["runs"].values() if m["formulation"] == formulation and m.get("cost")]
                    if points:
                        x, y = zip(*points)
                        ax.scatter(x, y, s=24, marker=marker, color=colour, alpha=0.8,
                                   label=f"{document['comparison']}, {formulation}")
            ax.set(xscale="log", yscale="log", xlabel=f"peak accel ({'rad/s²' if arm else 'camera twist, per s'})",
                   ylabel="median µs per call", title="Franka Panda" if arm else "free camera")
            ax.grid(True, which="major", lw=0.4, color="0.85")
            ax.legend(loc="best", frameon=False)
    return fig


def write_peers_report(documents: Sequence[dict], out: Path, env: dict) -> dict:
    """``out/peers/`` from the comparison documents of one run (the peer comparisons
    among them; one missing is named as skipped): ``report.md`` and ``metrics.json``, the
    costs in ``timings.md`` and ``timings.json``."""
    found = {d["comparison"]: d for d in documents if d["comparison"] in PEER_COMPARISONS}
    present = [name for name in PEER_COMPARISONS if name in found]
    missing = [name for name in PEER_COMPARISONS if name not in found]
    arms = {name: load_comparison(name).scenario.robot.kind != "free_camera" for name in present}
    findings = {name: _findings(found[name]) for name in present}
    skipped = [f"skipped (not in this run): {', '.join(missing)}"] if missing else []
    document = {"comparison": "peers", "versions": env["versions"], "comparisons": present, "skipped": missing,
                "description": "qpvfs's laws and formulations against pink (and the peers not run), from the "
                               + ", ".join(PEER_COMPARISONS) + " comparisons of one run",
                "findings": {name: sentence for name, (sentence, _) in findings.items()},
                "finding": "; ".join([f"{name}: {short}" for name, (_, short) in findings.items()] + skipped)}
    tables = {name: run_rows(found[name], arms[name]) for name in present}
    costs = {name: cost_rows(found[name]) for name in present}
    document["tables"] = {name: {"header": h, "rows": r} for name, (h, r) in tables.items()}
    lines = page_header("Peers: qpvfs against pink", env) + [
        "qpvfs's laws and formulations against pink (`formulation = \"pink\"`, [docs/peers.md](../../docs/peers.md)) "
        "on the free camera and the Franka Panda, from the comparisons of one `qpvfs report` run. Peak accel is "
        "max ‖Δq̇‖/dt (at events: over the widened buffer transits; – : a run without any), in joint space on "
        "the arm (rad/s²), of the camera twist on the free camera (twist/s: m/s² and rad/s² in one norm); "
        "chattering counts the reversals of q̇; g counts as realised when ‖Pg‖/‖g‖ > 0.5; final ‖e‖ in "
        "normalised image coordinates. Each comparison's report defines them. In a finding, a pink run matches "
        f"qpvfs's wls run of the same law and parameters (else the closed form) when their peak accel, iterations "
        f"to tolerance and max ‖Pg‖/‖g‖ agree within {TIE_RTOL:.0%}. Cost (machine-dependent): "
        "[timings.md](timings.md).", "",
        *[f"- **{name}: skipped**, not in this run (`qpvfs report {' '.join(PEER_COMPARISONS)}` runs them all)."
          for name in missing], *([""] if missing else []),
    ]
    for name in present:
        header, rows = tables[name]
        lines += [f"## [{name}](../{name}/report.md)", "", found[name]["description"], "",
                  f"**Finding.** {findings[name][0]}.", "", markdown_table(header, rows), ""]
    lines += ["## Not run", "", *[f"- **{peer}**: {why}." for peer, why in NOT_RUN], ""]
    timing_lines = timings_header("Peers: cost per call", env) + [
        "The median µs per call over each run (the call that returns the command from the loop's J and e), "
        "all from the same `qpvfs report` run on this machine: the ratios are the comparable part. The robot's "
        "kinematics update is counted in neither qpvfs's nor pink's cost (docs/peers.md). pink run: the pink "
        "run of the same law (same parameters if there is one); pink ÷ run: its median over the run's; run ÷ "
        "closed form: the run's median over the closed form's of the same law. Metrics: [report.md](report.md).",
        "", *[f"- **{name}: skipped**, not in this run." for name in missing], *([""] if missing else [])]
    for name in present:
        header, rows = costs[name]
        timing_lines += [f"## {name}", "", _cost_finding(rows) + ".", "", markdown_table(header, rows), ""]
    if present:
        timing_lines += ["![cost](cost.png)", "", "*Median µs per call against peak accel, one point per run, log "
                         "axes: a colour per comparison, a marker per formulation.*", ""]
    with staged_folder(inside(out, "peers")) as folder:
        if present:
            from qpvfs.report.figures import save

            save(cost_figure([found[name] for name in present], arms), inside(folder, "cost.png"))
        inside(folder, "metrics.json").write_text(json_text(document))
        inside(folder, "report.md").write_text("\n".join(lines))
        inside(folder, "timings.json").write_text(json_text(
            {"environment": env, "comparisons": {name: {"header": h, "rows": r} for name, (h, r) in costs.items()}}))
        inside(folder, "timings.md").write_text("\n".join(timing_lines))
    return document
