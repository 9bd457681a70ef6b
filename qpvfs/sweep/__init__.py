"""Monte-Carlo sweeps of a comparison: every conclusion a distribution with its interval.

``spec.py`` parses the comparison file's ``[sweep]`` table (what is perturbed);
``samples.py`` draws each sample's perturbations from (seed, sample index) alone;
``engine.py`` runs the samples in batches, serially, on joblib's worker processes or on a
Dask distributed cluster, resumable from the batches on disk; ``statistics.py`` holds the
intervals and tests; ``tables.py`` writes samples.csv, timings.csv, summary.csv and
pairs.csv; ``report.py`` report.md and its figures; ``command.py`` is ``qpvfs sweep``.
The loop perturbations themselves (noise, depth and intrinsics errors, delay) are
:class:`qpvfs.simulate.Perturbation`.
"""

from qpvfs.sweep.engine import BATCH_SIZE, Plan, SweepResult, plan_sweep, run_batch, run_sweep
from qpvfs.sweep.samples import Sample, draw_sample, sample_scenario
from qpvfs.sweep.spec import SweepSpec, parse_sweep

__all__ = [
    "BATCH_SIZE",
    "Plan",
    "Sample",
    "SweepResult",
    "SweepSpec",
    "draw_sample",
    "parse_sweep",
    "plan_sweep",
    "run_batch",
    "run_sweep",
    "sample_scenario",
]
