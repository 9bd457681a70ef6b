"""The sensitivity probe: how far rounding moves each committed metric, and the golden
tolerances it justifies.

A closed loop that chatters near a singular set (the norm law (8), a decrease QP) amplifies
any rounding difference: another BLAS kernel, the numpy reference kernels, an initial pose
one ulp away give other reversal counts, other final errors. :func:`probe` re-runs every
committed comparison (and the stack's Table I) under each :data:`VARIANTS` entry, each in a
fresh process (an OpenBLAS kernel is chosen when numpy loads), and measures each
quantity's *spread*: max - min over the committed value and every variant's.

The rule (``docs/golden.md``): a quantity whose spread exceeds its registered tolerance
(:func:`qpvfs.metrics.tolerances`) is *chaotic*; every quantity is pinned with
``max(registered, MARGIN x spread)``, so a chaotic one is golden to :data:`MARGIN` times
what rounding was seen to move it, and a verdict that rounding flips (a status, a boolean,
a value that is None in some variants) is not golden at all. A Table I verdict at a fixed
rate cut is golden only when its rate lies more than :data:`MARGIN` log-spreads from the
cut. What the probe found is ``reports/sensitivity.json`` (only the quantities it widened)
and its table ``reports/sensitivity.md``; :func:`golden_mismatches` and
:func:`table_mismatches` read it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

from qpvfs.errors import DomainError, UnknownNameError, WorkerError

__all__ = [
    "MARGIN",
    "ROUNDING_ENV",
    "SENSITIVITY_FILE",
    "STACK_TABLE",
    "TABLE_RATE_RTOL",
    "VARIANTS",
    "Variant",
    "available_variants",
    "committed_values",
    "golden_mismatches",
    "load_sensitivity",
    "measure",
    "measure_variant",
    "merge",
    "nudged",
    "probe",
    "quantities",
    "select_variants",
    "spread",
    "table_cells",
    "table_mismatches",
]

#: A widened quantity is pinned to MARGIN times its measured spread.
MARGIN = 10.0
#: The probe's findings, in the reports folder.
SENSITIVITY_FILE = "sensitivity.json"
#: The name under which the stack's Table I (``reports/stack_table1``) is probed.
STACK_TABLE = "stack_table1"
#: The registered relative tolerance of a stack Table I rate: the rates at the sweep's finest
#: steps (1e-12) carry rounding.
TABLE_RATE_RTOL = 1e-6
#: How long one variant's process may take (s), the whole suite of comparisons included.
VARIANT_TIMEOUT_S = 3600.0


@dataclass(frozen=True)
class Variant:
    """One way to round differently: ``env`` set in a fresh process, the initial pose's
    first translation moved by ``ulps`` units in the last place (:func:`nudged`);
    ``requires`` a CPU flag of /proc/cpuinfo (None: any CPU)."""

    name: str
    description: str
    env: Mapping[str, str] = field(default_factory=dict)
    ulps: int = 0
    requires: str | None = None


#: numpy's dispatched features above x86-64-v2 (its baseline), for the emulated CPUs.
_NO_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"
#: The environment variables that choose how a process rounds: a variant sets its own, the
#: others are unset (the default choice) whatever the caller's environment holds.
ROUNDING_ENV = ("OPENBLAS_CORETYPE", "QPVFS_KERNELS", "NPY_DISABLE_CPU_FEATURES", "NUMBA_CPU_NAME")
#: The probe's variants, in the order they are listed; ``requires`` names the x86 flag a
#: variant's kernel needs (``pni``: SSE3), so that an ARM machine runs only the first and the last.
VARIANTS: tuple[Variant, ...] = (
    Variant("numpy_kernels", "qpvfs's numpy reference instead of the numba kernels (QPVFS_KERNELS=numpy)",
            {"QPVFS_KERNELS": "numpy"}),
    Variant("openblas_prescott", "OpenBLAS's Prescott (SSE3) kernel (OPENBLAS_CORETYPE=Prescott)",
            {"OPENBLAS_CORETYPE": "Prescott"}, requires="pni"),
    Variant("openblas_haswell", "OpenBLAS's Haswell (AVX2) kernel (OPENBLAS_CORETYPE=Haswell)",
            {"OPENBLAS_CORETYPE": "Haswell"}, requires="avx2"),
    Variant("openblas_skylakex", "OpenBLAS's SkylakeX (AVX-512) kernel (OPENBLAS_CORETYPE=SkylakeX)",
            {"OPENBLAS_CORETYPE": "SkylakeX"}, requires="avx512f"),
    Variant("avx2_cpu", "a CPU without AVX-512: OpenBLAS's Haswell kernel, numpy without its AVX-512 loops "
            "(NPY_DISABLE_CPU_FEATURES), numba compiling for Haswell (NUMBA_CPU_NAME)",
            {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": _NO_AVX512, "NUMBA_CPU_NAME": "haswell"},
            requires="avx2"),
    Variant("initial_ulp", "the initial pose's x translation one ulp larger (np.nextafter)", ulps=1),
)


def available_variants(cpu_flags: Iterable[str] | None = None) -> tuple[Variant, ...]:
    """The :data:`VARIANTS` this CPU can run (``cpu_flags``: default, read from /proc/cpuinfo)."""
    flags = set(_cpu_flags() if cpu_flags is None else cpu_flags)
    return tuple(v for v in VARIANTS if v.requires is None or v.requires in flags)


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    return {flag for line in text.splitlines() if line.startswith("flags") for flag in line.split(":", 1)[1].split()}


def select_variants(names: Sequence[str] | None) -> tuple[Variant, ...]:
    """The variants named (default: every available one); an unknown name is an error."""
    available = {v.name: v for v in available_variants()}
    if names is None:
        return tuple(available.values())
    known = {v.name for v in VARIANTS}
    for name in names:
        if name not in known:
            raise UnknownNameError(f"variant {name!r}: expected one of {sorted(known)}")
        if name not in available:
            raise DomainError(f"variant {name!r} needs a CPU with {next(v for v in VARIANTS if v.name == name).requires}; "
                              f"this one has none")
    return tuple(available[name] for name in names)


# What is measured.

def quantities(run: Mapping) -> dict[str, object]:
    """The golden quantities of one run's metrics (a run of a metrics.json): ``status`` and
    every ``metric.key`` with a registered tolerance (booleans as they are, None kept)."""
    from qpvfs.metrics import tolerances

    values = {"status": run["status"]}
    for group, key in tolerances():
        values[f"{group}.{key}"] = (run.get(group) or {}).get(key)
    return values


def table_cells(measured: Mapping) -> dict[str, dict]:
    """The cells of a stack Table I (:func:`qpvfs.hierarchy.stack_table`) by
    ``"<formulation> | <method> | <case>"``: {"rate", "verdict"} ("failed" for a cell that errs)."""
    return {f"{formulation} | {label} | {case}": {"rate": cell.get("rate"), "verdict": cell.get("verdict", "failed")}
            for formulation, rows in measured.items() for label, row in rows.items() for case, cell in row.items()}


def nudged(comparison, ulps: int):
    """``comparison`` with its scenario's initial pose moved by ``ulps`` ulps along its
    first translation coordinate (``ulps`` = 0: the comparison itself)."""
    import numpy as np
    import pinocchio as pin

    if not ulps:
        return comparison
    initial = comparison.scenario.initial
    t = np.array(initial.translation, dtype=float)
    for _ in range(abs(ulps)):
        t[0] = np.nextafter(t[0], math.copysign(math.inf, ulps))
    return replace(comparison, scenario=replace(comparison.scenario, initial=pin.SE3(initial.rotation.copy(), t)))


def measure(names: Sequence[str], ulps: int = 0, on_name: Callable[[str], None] | None = None) -> dict:
    """In this process: {name: {label: :func:`quantities`}} for each comparison of ``names``
    (:data:`STACK_TABLE`: its cells, :func:`table_cells`; the initial pose does not enter it)."""
    from qpvfs.comparison import load_comparison, run_comparison, run_metrics

    out = {}
    for name in names:
        if on_name is not None:
            on_name(name)
        if name == STACK_TABLE:
            from qpvfs.hierarchy import stack_table

            out[name] = table_cells(stack_table())
            continue
        comparison = nudged(load_comparison(name), ulps)
        out[name] = {r.label: quantities(run_metrics(comparison, r)) for r in run_comparison(comparison)}
    return out


def measure_variant(variant: Variant, names: Sequence[str], timeout_s: float = VARIANT_TIMEOUT_S) -> dict:
    """:func:`measure` in a fresh process under ``variant`` (its environment set before numpy
    loads, every other :data:`ROUNDING_ENV` variable unset); a child that fails or outlives ``timeout_s`` is a :class:`WorkerError` with its
    last lines of stderr. A numba CPU other than the host's compiles into a cache of its own."""
    env = {**{k: v for k, v in os.environ.items() if k not in ROUNDING_ENV}, **variant.env}
    if "NUMBA_CPU_NAME" in variant.env:
        env["NUMBA_CACHE_DIR"] = str(Path(tempfile.gettempdir()) / f"qpvfs-numba-{variant.env['NUMBA_CPU_NAME']}")
    with tempfile.TemporaryDirectory() as tmp:
        result = Path(tmp) / "measured.json"
        command = [sys.executable, "-m", "qpvfs.sensitivity", *names, "--ulps", str(variant.ulps), "--out", str(result)]
        try:
            done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise WorkerError(f"variant {variant.name!r}: no answer within {timeout_s:.0f} s") from None
        if done.returncode != 0 or not result.is_file():
            tail = " | ".join(done.stderr.strip().splitlines()[-3:])
            raise WorkerError(f"variant {variant.name!r}: its process exited with status {done.returncode} ({tail})")
        return json.loads(result.read_text())


# The rule.

def _number(value) -> float | None:
    return None if value is None or isinstance(value, str) else float(value)


def spread(values: Iterable) -> float | None:
    """max - min of ``values`` (booleans as 0/1); 0.0 when all are equal (strings and None
    compared as they are); None when they cannot be bounded: strings that differ, None
    beside a number, or a NaN."""
    values = list(values)
    if all(v == values[0] for v in values) and not any(isinstance(v, float) and math.isnan(v) for v in values):
        return 0.0
    numbers = [_number(v) for v in values]
    if any(x is None or math.isnan(x) for x in numbers):
        return None
    return max(numbers) - min(numbers)


def _registered(key: str, reference) -> float:
    """The registered tolerance of ``key`` at the value ``reference`` (status: exact)."""
    from qpvfs.metrics import tolerances

    group, _, name = key.partition(".")
    tol = tolerances().get((group, name))
    if tol is None or _number(reference) is None:
        return 0.0
    return tol.atol + tol.rtol * abs(float(reference))


def _entry(key: str, reference, values: Mapping[str, object]) -> dict | None:
    """The sensitivity entry of one quantity (None: its registered tolerance stands):
    ``reference`` (the committed value), each variant's ``values``, ``spread``, the
    ``tolerance`` pinned (None: not golden) and ``chaotic`` (spread above the registered)."""
    s = spread([reference, *values.values()])
    registered = _registered(key, reference)
    if s is not None and MARGIN * s <= registered:
        return None
    return {"reference": reference, "values": dict(values), "spread": s,
            "tolerance": None if s is None or key == "status" else max(registered, MARGIN * s),
            "chaotic": s is None or s > registered}


def _table_entry(reference: Mapping, values: Mapping[str, Mapping], cut: float) -> dict | None:
    """The sensitivity entry of one stack Table I cell (None: exact verdict, rate to its
    registered rtol): ``log_spread`` of its rate (decades), ``rate_rtol`` pinned,
    ``verdict_golden`` (every variant's verdict the same and the rate more than
    :data:`MARGIN` log-spreads from ``cut``)."""
    rates = [reference["rate"], *(v["rate"] for v in values.values())]
    verdicts = {reference["verdict"], *(v["verdict"] for v in values.values())}
    if any(r is None for r in rates):
        return None if len(verdicts) == 1 and all(r is None for r in rates) else {
            "reference": dict(reference), "values": {k: dict(v) for k, v in values.items()}, "log_spread": None,
            "rate_rtol": None, "verdict_golden": False}
    logs = [math.log10(max(r, 1e-300)) for r in rates]
    log_spread = max(logs) - min(logs)
    relative = (max(rates) - min(rates)) / max(abs(reference["rate"]), 1e-300)
    distance = abs(math.log10(max(reference["rate"], 1e-300)) - math.log10(cut))
    golden = len(verdicts) == 1 and distance > MARGIN * log_spread
    if golden and MARGIN * relative <= TABLE_RATE_RTOL:
        return None
    return {"reference": dict(reference), "values": {k: dict(v) for k, v in values.items()},
            "log_spread": log_spread, "rate_rtol": max(TABLE_RATE_RTOL, MARGIN * relative), "verdict_golden": golden}


# The probe.

def committed_values(out: Path, name: str) -> dict:
    """The committed values of ``name`` in the reports folder ``out``, as :func:`measure` gives them."""
    path = out / name / "metrics.json"
    if not path.is_file():
        raise DomainError(f"{path}: expected the committed report of {name!r} (run 'qpvfs report {name}' first)")
    document = json.loads(path.read_text())
    if name == STACK_TABLE:
        return table_cells(document["measured"])
    return {label: quantities(run) for label, run in document["runs"].items()}


def probe(names: Sequence[str], out: Path = Path("reports"), variants: Sequence[str] | None = None, jobs: int = 2,
          on_variant: Callable[[str, float], None] | None = None) -> dict:
    """Measure ``names`` under each variant (default: every available one; ``jobs`` at once)
    against the committed reports in ``out``; return the sensitivity document of those names
    (``variants``: what ran; ``comparisons``: name -> label -> key -> entry; ``stack_table1``:
    cell -> entry). ``on_variant(name, seconds)`` is called as each variant ends."""
    import time

    from qpvfs.classify import CONTINUITY_THRESHOLD

    chosen = select_variants(variants)
    committed = {name: committed_values(out, name) for name in names}

    def run(variant: Variant) -> dict:
        start = time.perf_counter()
        measured = measure_variant(variant, names)
        if on_variant is not None:
            on_variant(variant.name, time.perf_counter() - start)
        return measured

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        measured = dict(zip((v.name for v in chosen), pool.map(run, chosen)))
    document = {"variants": {v.name: v.description for v in chosen}, "comparisons": {}}
    for name in names:
        reference = committed[name]
        if name == STACK_TABLE:
            entries = {cell: _table_entry(ref, {v: measured[v][name][cell] for v in measured}, CONTINUITY_THRESHOLD)
                       for cell, ref in reference.items()}
            document[STACK_TABLE] = {cell: entry for cell, entry in entries.items() if entry}
            continue
        runs = {}
        for label, values in reference.items():
            entries = {key: _entry(key, ref, {v: measured[v][name][label][key] for v in measured})
                       for key, ref in values.items()}
            if widened := {key: entry for key, entry in entries.items() if entry}:
                runs[label] = widened
        document["comparisons"][name] = runs
    return document


def merge(old: Mapping | None, new: Mapping) -> dict:
    """``new`` merged into the sensitivity document ``old``: its comparisons (and table)
    replace theirs; the variants must be the same."""
    if not old or not old.get("variants"):  # nothing probed yet
        return dict(new)
    if old["variants"] != new["variants"]:
        raise DomainError(f"variants {sorted(new['variants'])}: the committed probe ran {sorted(old['variants'])}; "
                          f"probe every comparison again (qpvfs sensitivity without names)")
    merged = {**old, "comparisons": {**old["comparisons"], **new["comparisons"]}}
    if STACK_TABLE in new:
        merged[STACK_TABLE] = new[STACK_TABLE]
    return merged


def load_sensitivity(out: Path = Path("reports")) -> dict:
    """The sensitivity document of the reports folder ``out`` (empty where none was written)."""
    path = out / SENSITIVITY_FILE
    return json.loads(path.read_text()) if path.is_file() else {"variants": {}, "comparisons": {}}


# The golden checks.

def _within(fresh, reference, allowed: float | None) -> bool:
    if allowed is None:
        return True
    a, b = _number(fresh), _number(reference)
    if a is None or b is None:
        return fresh == reference
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= allowed


def golden_mismatches(name: str, fresh: Mapping[str, Mapping], committed: Mapping[str, Mapping],
                      sensitivity: Mapping) -> list[str]:
    """The golden quantities of comparison ``name`` where the fresh runs leave the committed
    ones (both: label -> :func:`quantities`), one line each: the run, the key, both values and
    what was allowed (the registered tolerance, or the probe's from ``sensitivity``)."""
    if list(fresh) != list(committed):
        return [f"{name}: runs {list(fresh)}, committed {list(committed)}"]
    widened = sensitivity.get("comparisons", {}).get(name, {})
    lines = []
    for label, old in committed.items():
        for key, reference in old.items():
            entry = widened.get(label, {}).get(key)
            allowed = _registered(key, reference) if entry is None else entry["tolerance"]
            if not _within(fresh[label].get(key), reference, allowed):
                source = "registered" if entry is None else f"{MARGIN:g} x the probe's spread {entry['spread']:.3g}"
                lines.append(f"{name} {label} {key}: {fresh[label].get(key)!r}, committed {reference!r} "
                             f"(allowed +-{allowed:.3g}, {source})")
    return lines


def table_mismatches(new: Mapping[str, Mapping], old: Mapping[str, Mapping], sensitivity: Mapping) -> list[str]:
    """The cells of a stack Table I (both :func:`table_cells`, fresh then committed) whose
    verdict or rate leaves the committed one, one line each."""
    if list(new) != list(old):
        return [f"{STACK_TABLE}: cells {sorted(set(new) ^ set(old))} are in one table only"]
    widened = sensitivity.get(STACK_TABLE, {})
    lines = []
    for cell, reference in old.items():
        entry = widened.get(cell, {"verdict_golden": True, "rate_rtol": TABLE_RATE_RTOL})
        got = new[cell]
        if entry["verdict_golden"] and got["verdict"] != reference["verdict"]:
            lines.append(f"{STACK_TABLE} {cell}: verdict {got['verdict']}, committed {reference['verdict']}")
        rtol = entry["rate_rtol"]
        if reference["rate"] is not None and rtol is not None:
            allowed = rtol * abs(reference["rate"])
            if not _within(got["rate"], reference["rate"], allowed):
                lines.append(f"{STACK_TABLE} {cell}: rate {got['rate']!r}, committed {reference['rate']!r} "
                             f"(allowed +-{allowed:.3g}, rtol {rtol:.3g})")
    return lines


def _worker(argv: Sequence[str]) -> None:
    """``python -m qpvfs.sensitivity NAME... --ulps N --out FILE``: :func:`measure` as JSON."""
    parser = argparse.ArgumentParser(prog="python -m qpvfs.sensitivity")
    parser.add_argument("names", nargs="+")
    parser.add_argument("--ulps", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    from qpvfs.output import write_atomic

    write_atomic(args.out, json.dumps(measure(args.names, args.ulps)))


if __name__ == "__main__":
    _worker(sys.argv[1:])
