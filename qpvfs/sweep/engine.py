"""Running a sweep: the samples of a comparison, in batches, serially, on joblib's worker
processes or on a Dask distributed cluster, resumable from the batches on disk.

A sweep of ``N`` samples is cut into batches of :data:`BATCH_SIZE` consecutive samples;
each batch runs every swept run on each of its samples (:func:`run_batch`, in a worker)
and is written atomically to ``DIR/batches/<first sample>.json`` as soon as it comes back.
A rerun with the same arguments (checked against ``DIR/sweep.json``) runs only the
batches not on disk, so an interrupted sweep (Ctrl-C, a killed worker) ends with the same
files as an uninterrupted one. A sample whose run fails is a row of status ``error`` with
the message; the sweep goes on. A worker process that dies (killed, out of memory) stops the
sweep with a :class:`~qpvfs.errors.WorkerError` saying how many samples are kept. The tables and the report are written once every batch is
in (:mod:`qpvfs.sweep.tables`, :mod:`qpvfs.sweep.report`).
"""

from __future__ import annotations

import json
import re
import threading
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from time import perf_counter

from qpvfs import __version__
from qpvfs.comparison import Comparison, run_metrics
from qpvfs.errors import DomainError, ScenarioError, WorkerError
from qpvfs.metrics import METRICS
from qpvfs.output import inside, out_folder, write_atomic
from qpvfs.robots import se3_to_pose
from qpvfs.scenario import RunSpec
from qpvfs.simulate import Perturbation, simulate
from qpvfs.sweep.samples import draw_sample, sample_scenario
from qpvfs.sweep.spec import MAX_SAMPLES, SweepSpec
from qpvfs.sweep.tables import write_tables
from qpvfs.validation import check_count

__all__ = ["BATCH_SIZE", "CONNECT_TIMEOUT", "Plan", "SweepResult", "plan_sweep", "run_batch", "run_sweep"]

BATCH_SIZE = 4
"""Samples per batch: the unit of work sent to a worker and of what is written to disk
(small, so that two workers finish within a batch of each other)."""
CONNECT_TIMEOUT = 10.0
"""Seconds to wait for a Dask scheduler to answer."""


@dataclass(frozen=True)
class Plan:
    """What a sweep runs: ``samples`` samples seeded by ``seed`` of ``spec`` on the
    ``runs`` of ``comparison``, over ``iterations``, in batches of ``batch_size``."""

    comparison: Comparison
    spec: SweepSpec
    samples: int
    seed: int
    runs: tuple[RunSpec, ...]
    iterations: int
    batch_size: int = BATCH_SIZE

    def batches(self) -> list[range]:
        """The sample indices of each batch, in order."""
        return [range(first, min(first + self.batch_size, self.samples))
                for first in range(0, self.samples, self.batch_size)]

    def manifest(self) -> dict:
        """What identifies the sweep's results (JSON): a rerun must match it to resume."""
        c = self.comparison
        return {
            "qpvfs": __version__, "comparison": c.name, "scenario": c.scenario.name,
            "initial": se3_to_pose(c.scenario.initial).tolist(), "tolerance": c.scenario.tolerance,
            "window": c.window, "samples": self.samples, "seed": self.seed, "iterations": self.iterations,
            "batch_size": self.batch_size, "spec": self.spec.as_dict(),
            "runs": [{"label": r.label, "law": r.law, "params": r.params, "formulation": r.formulation,
                      "backend": r.backend, "constraints": list(r.constraints)} for r in self.runs],
        }


def plan_sweep(comparison: Comparison, spec: SweepSpec, samples: int | None = None, seed: int | None = None,
               batch_size: int = BATCH_SIZE) -> Plan:
    """The plan of ``spec`` on ``comparison`` (with the spec's tolerance, if any);
    ``samples`` and ``seed`` override the spec's.
    Run labels of ``spec.runs`` not in the comparison are a :class:`ScenarioError`."""
    if not isinstance(comparison, Comparison):
        raise DomainError(f"comparison must be a qpvfs.comparison.Comparison (load_comparison); got {comparison!r}")
    if not isinstance(spec, SweepSpec):
        raise DomainError(f"spec must be a qpvfs.sweep.SweepSpec (parse_sweep); got {spec!r}")
    if samples is not None and check_count("samples", samples, 1) > MAX_SAMPLES:
        raise DomainError(f"samples must be an integer in [1, {MAX_SAMPLES}]; got {samples}")
    labels = [run.label for run in comparison.runs]
    unknown = [label for label in spec.runs or () if label not in labels]
    if unknown:
        raise ScenarioError(f"{comparison.name}: key 'sweep.runs': expected labels of the comparison's runs "
                            f"{labels}; found {unknown}")
    if spec.tolerance is not None:  # the closed loop's status and the metrics read it there
        comparison = replace(comparison, scenario=replace(comparison.scenario, tolerance=spec.tolerance))
    runs = comparison.runs if spec.runs is None else tuple(r for r in comparison.runs if r.label in spec.runs)
    iterations = spec.iterations or comparison.iterations or comparison.scenario.iterations
    return Plan(comparison, spec, spec.samples if samples is None else samples,
                spec.seed if seed is None else check_count("seed", seed), runs, iterations,
                check_count("batch_size", batch_size, 1))


def _one_line(error: BaseException) -> str:
    return f"{type(error).__name__}: {' '.join(str(error).split())}"


def _flat(metrics: dict, reproducible: bool) -> dict:
    """``{"metric.key": value}`` of the metrics of :data:`METRICS` that are (or are not) reproducible."""
    return {f"{name}.{key}": value for name, values in metrics.items()
            if name in METRICS and METRICS[name].reproducible == reproducible and isinstance(values, dict)
            for key, value in values.items()}


def _head(index: int, run: RunSpec, status: str, message: str) -> dict:
    return {"sample": index, "run": run.label, "law": run.law, "formulation": run.formulation,
            "backend": run.backend or "", "status": status, "message": message}


def _sample_rows(plan: Plan, index: int) -> tuple[list[dict], list[dict]]:
    """The rows (metrics) and timing rows of every run of ``plan`` on sample ``index``."""
    sample = draw_sample(plan.spec, plan.seed, index, len(plan.comparison.scenario.points), plan.iterations)
    try:
        scenario = sample_scenario(plan.comparison.scenario, sample)
    except Exception as err:  # noqa: BLE001 (a pose out of range: every run of the sample is an error row)
        return [_head(index, run, "error", _one_line(err)) for run in plan.runs], []
    # without loop perturbations, the unperturbed (compiled) loop
    perturbation = Perturbation(sample.pixel_noise, sample.depth_scale, sample.intrinsics_scale,
                                sample.delay) if plan.spec.loop_perturbations else None
    rows, timings = [], []
    for run in plan.runs:
        start = perf_counter()
        try:
            metrics = run_metrics(plan.comparison, simulate(scenario, run, plan.iterations, perturbation=perturbation))
        except Exception as err:  # noqa: BLE001 (a failing sample is recorded and the sweep goes on)
            rows.append(_head(index, run, "error", _one_line(err)))
            continue
        rows.append({**_head(index, run, metrics["status"], metrics.get("message", "")),
                     "iterations": metrics["iterations"], **_flat(metrics, True)})
        timings.append({"sample": index, "run": run.label, **_flat(metrics, False),
                        "wall_s": perf_counter() - start})
    return rows, timings


def run_batch(plan: Plan, first: int, stop: int) -> dict:
    """Samples ``first`` to ``stop - 1`` of ``plan``: ``{"samples": [first, stop], "rows",
    "timings"}`` (what a batch file holds). Runs in a worker process."""
    rows, timings = [], []
    for index in range(first, stop):
        r, t = _sample_rows(plan, index)
        rows += r
        timings += t
    return {"samples": [first, stop], "rows": rows, "timings": timings}


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: its ``folder``, the ``rows`` of samples.csv and the tables."""

    folder: Path
    rows: list[dict]
    summary: list[dict]
    pairs: list[dict]


def _batch_path(folder: Path, plan: Plan, batch: range) -> Path:
    return inside(folder, f"{batch.start:0{len(str(plan.samples))}d}.json")


def _check_manifest(folder: Path, plan: Plan) -> None:
    """Write ``sweep.json``, or check that the one there is this sweep's."""
    path, manifest = inside(folder, "sweep.json"), json.loads(json.dumps(plan.manifest()))
    if not path.exists():
        if any(folder.joinpath("batches").glob("*.json")):
            raise DomainError(f"out {str(folder)!r}: expected sweep.json next to batches/; found batches alone "
                              "(remove the folder or use another --out)")
        write_atomic(path, json.dumps(manifest, indent=1))
        return
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise DomainError(f"{path}: not a readable sweep manifest ({err})") from None
    changed = sorted(key for key in manifest.keys() | old.keys() if manifest.get(key) != old.get(key))
    if changed:
        key = changed[0]
        raise DomainError(f"out {str(folder)!r}: expected the sweep begun there (rerun with its arguments to resume, "
                          f"or use another --out); {key!r} was {old.get(key)!r}, now {manifest.get(key)!r}")


def _load_batch(path: Path, batch: range) -> dict | None:
    """The batch file ``path`` of ``batch``, or None when it is not there yet."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        valid = isinstance(data, dict) and data.get("samples") == [batch.start, batch.stop]
    except (OSError, ValueError):
        valid = False
    if not valid:
        raise DomainError(f"{path}: expected the batch file of samples {batch.start} to {batch.stop - 1}; "
                          "found another file (remove it to recompute the batch)")
    return data


def _serial(plan: Plan, pending: list[range]) -> Iterator[dict]:
    for batch in pending:
        yield run_batch(plan, batch.start, batch.stop)


def _joblib(plan: Plan, pending: list[range], jobs: int | None) -> Iterator[dict]:
    from joblib import Parallel, delayed
    from joblib.externals.loky.process_executor import TerminatedWorkerError

    parallel = Parallel(n_jobs=-1 if jobs is None else jobs, backend="loky", return_as="generator_unordered")
    results = parallel(delayed(run_batch)(plan, b.start, b.stop) for b in pending)
    try:
        for data in results:  # not ``yield from``: an interruption closes ``results`` below
            yield data
    except TerminatedWorkerError as err:
        codes = re.search(r"exit codes of the workers are (\{[^}]*\})", str(err))
        raise WorkerError("a joblib worker process died while running a batch (killed, out of memory or a "
                          f"crash; exit codes {codes.group(1) if codes else 'unknown'})") from None
    finally:
        with warnings.catch_warnings():  # joblib warns that closing cancels the batches under way
            warnings.filterwarnings("ignore", "(?s).*still being processed by the workers", UserWarning)
            results.close()


def _connect(Client, address: str):
    """A Dask client of the scheduler at ``address``, connected within CONNECT_TIMEOUT s (a
    server that accepts and never answers is given up on 5 s later: the connection is made
    in a daemon thread, which is left behind); whatever else fails (refused, an answer that
    is not Dask's, garbage read as a huge frame) is a DomainError naming the address."""
    box = {}

    def connect():
        try:
            box["client"] = Client(address, timeout=CONNECT_TIMEOUT)
        except BaseException as err:  # noqa: BLE001 (whatever the wire gave: MemoryError from garbage too)
            box["error"] = err

    thread = threading.Thread(target=connect, daemon=True, name="qpvfs-dask-connect")
    thread.start()
    thread.join(CONNECT_TIMEOUT + 5.0)
    if "client" in box:
        return box["client"]
    why = f" ({_one_line(box['error'])})" if "error" in box else ""
    raise DomainError(f"scheduler {address!r}: no Dask scheduler answered at {address} within "
                      f"{CONNECT_TIMEOUT:g} s{why}")


def _dask(plan: Plan, pending: list[range], address: str) -> Iterator[dict]:
    try:
        from distributed import Client, KilledWorker, as_completed
    except ImportError:
        raise DomainError(f"scheduler {address!r}: needs dask.distributed (pip install 'qpvfs[dask]')") from None
    if not isinstance(address, str) or not address:
        raise DomainError(f"scheduler must be the address of a Dask scheduler (tcp://host:port); got {address!r}")
    with _connect(Client, address) as client:
        futures = [client.submit(run_batch, plan, b.start, b.stop, pure=False) for b in pending]
        try:
            for future in as_completed(futures):
                yield future.result()
        except KilledWorker as err:  # the scheduler gave the batch up after it killed several workers
            raise WorkerError(f"Dask workers died while running a batch ({_one_line(err)})") from None
        finally:
            client.cancel(futures)


def run_sweep(plan: Plan, out, jobs: int | None = None, scheduler: str | None = None,
              on_batch: Callable[[int, int], None] | None = None) -> SweepResult:
    """Run the batches of ``plan`` not yet in ``out`` and write the tables there.

    Parameters
    ----------
    out : path
        The sweep's folder: ``sweep.json``, ``batches/``, then ``samples.csv``,
        ``perturbations.csv``, ``timings.csv``, ``summary.csv``, ``pairs.csv``, then
        ``report.md`` and its figures (:mod:`qpvfs.sweep.report`), rewritten on resume.
    jobs : int, optional
        Worker processes of joblib (default: every core); 1 runs in this process.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:port``) that runs the
        batches instead (``jobs`` is then unused).
    on_batch : callable(done, total), optional
        Called with the samples already on disk, then after each batch is written.
    """
    if not isinstance(plan, Plan):
        raise DomainError(f"plan must be a qpvfs.sweep.Plan (plan_sweep); got {plan!r}")
    folder = out_folder(out)
    _check_manifest(folder, plan)
    batches_dir = out_folder(folder / "batches")
    batches = plan.batches()
    done = {b.start: data for b in batches if (data := _load_batch(_batch_path(batches_dir, plan, b), b))}
    pending = [b for b in batches if b.start not in done]
    count = sum(len(b) for b in batches if b.start in done)
    if on_batch is not None:
        on_batch(count, plan.samples)
    if pending:
        if scheduler is not None:
            results = _dask(plan, pending, scheduler)
        elif jobs is not None and check_count("jobs", jobs, 1) == 1:
            results = _serial(plan, pending)
        else:
            results = _joblib(plan, pending, jobs)
        try:
            for data in results:
                first, stop = data["samples"]
                text = json.dumps(data)
                write_atomic(_batch_path(batches_dir, plan, range(first, stop)), text)
                done[first] = json.loads(text)  # the tables read what a resumed sweep reads
                count += stop - first
                if on_batch is not None:
                    on_batch(count, plan.samples)
        except WorkerError as err:
            raise WorkerError(f"{err}; the {count} of {plan.samples} samples done are kept in {folder}: rerun the "
                              "same command to resume") from None
    ordered = [done[b.start] for b in batches]
    rows = [row for data in ordered for row in data["rows"]]
    timings = [row for data in ordered for row in data["timings"]]
    summary, pairs = write_tables(folder, plan, rows, timings)
    from qpvfs.sweep.report import write_report  # here: the workers need not import matplotlib

    write_report(folder, plan, rows, summary, pairs)
    return SweepResult(folder, rows, summary, pairs)
