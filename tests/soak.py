"""Soak: long closed loops, repeated, must neither leak memory nor produce NaN.

Each case (a bundled scenario and one of its laws, closed form or QP) runs for
``--iterations`` iterations (default 10,000, not stopping at the tolerance) ``--repeats``
times (default 5) under tracemalloc. The traced peak of runs 2..R must stay within
``--slack-mb`` (default 1 MB) of run 2's (run 1 fills the caches: solver objects, lazy
imports), and every logged array must be finite. Each line gives the last peak per
iteration (the log's growth included: ~1.1 kB on the free camera). Run by ``.ci/run`` after the tests::

    python tests/soak.py [--iterations N] [--repeats R]

Exits 1 with one line per failed case.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import tracemalloc

import numpy as np

from qpvfs.scenario import RunSpec, load_scenario
from qpvfs.simulate import simulate

#: (scenario, law, formulation, backend): closed forms of both papers on the free camera,
#: a cascade on the 6-DOF arm (persistent proxsuite objects), a persistent osqp solver
CASES = (
    ("seed000_exp1", "continuous", "closed_form", None),
    ("seed003_case2", "large_projection", "closed_form", None),
    ("seed000_exp2_arm6", "no_approx", "hqp", "proxsuite"),
    ("seed003_case2", "classical", "wls", "osqp"),
)


def soak_case(scenario_name, law, formulation, backend, iterations: int, repeats: int):
    """The traced peak (bytes) of each repeat and whether every logged value was finite."""
    scenario = dataclasses.replace(load_scenario(scenario_name), stop_at_tolerance=False)
    run = RunSpec(label="soak", law=law, params={}, formulation=formulation, backend=backend)
    peaks, finite = [], True
    for _ in range(repeats):
        tracemalloc.start()
        result = simulate(scenario, run, iterations=iterations)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        finite &= result.iterations == iterations and all(
            np.isfinite(a).all() for a in result.trajectory.values() if a.dtype.kind == "f")
        del result
    return peaks, finite


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--slack-mb", type=float, default=1.0)
    args = parser.parse_args(argv)
    failures = []
    for case in CASES:
        start = time.perf_counter()
        peaks, finite = soak_case(*case, args.iterations, args.repeats)
        mb = [p / 2**20 for p in peaks]
        drift = max(abs(p - mb[1]) for p in mb[1:]) if len(mb) > 1 else 0.0
        ok = finite and drift <= args.slack_mb
        print(f"{'ok  ' if ok else 'FAIL'} {'/'.join(c or '-' for c in case)}: peaks "
              f"{', '.join(f'{p:.2f}' for p in mb)} MB (drift {drift:.3f} MB after run 2, "
              f"{peaks[-1] / args.iterations:.0f} B per iteration), "
              f"finite={finite}, {time.perf_counter() - start:.1f} s", flush=True)
        if not ok:
            failures.append(case)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
