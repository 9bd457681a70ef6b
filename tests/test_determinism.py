"""Bitwise reproducibility: a run's result depends only on its inputs, not on the process.

Regression tests of issue 12: two regenerations of the reports differed in the hqp proxsuite
runs of ``seed003_case2_arm7_posture``. ProxQP's vectorised builds rounded by the heap address
of a solver object's storage (``qpvfs.backends.proxsuite_.portable_proxqp``), so the same QP
on a fresh object gave one of two answers, by what the process had allocated before. The
heap is moved here by 16-byte steps (malloc's alignment) between fresh solves or runs.
"""

import json
import os
import subprocess
import sys

import numpy as np

from qpvfs.backends import QP, get_backend

#: a child process: the hqp proxsuite runs of the comparison, each repeated after moving the
#: heap by 16 bytes, printed as {label: [hex digests of the trajectory's qdot and e]}
CHILD = """
import hashlib, json, sys
from qpvfs.comparison import load_comparison
from qpvfs.simulate import simulate
comparison = load_comparison("seed003_case2_arm7_posture")
iterations, shift = int(sys.argv[1]), int(sys.argv[2])
junk, digests = [], {}
for run in comparison.runs:
    if run.backend == "proxsuite":
        for k in range(4):
            junk.append(bytearray(1024 + 16 * (shift + k)))
            log = simulate(comparison.scenario, run, iterations).trajectory
            data = log["qdot"].tobytes() + log["e"].tobytes()
            digests.setdefault(run.label, []).append(hashlib.sha256(data).hexdigest())
print(json.dumps(digests))
"""


def heap_shifted_solutions(qp: QP, repeats: int = 8) -> set[bytes]:
    """The bytes of x from fresh proxsuite backends on ``qp``, the heap moved 16 bytes each."""
    junk, out = [], set()
    for k in range(repeats):
        junk.append(bytearray(1024 + 16 * k))
        out.add(get_backend("proxsuite").solve(qp).x.tobytes())
    return out


def test_a_fresh_proxsuite_solve_does_not_depend_on_the_heap():
    rng = np.random.default_rng(12)
    for _ in range(10):  # 19 in 20 such QPs had two answers on the AVX-512 build
        M = rng.standard_normal((7, 7))
        qp = QP(M.T @ M + np.eye(7), rng.standard_normal(7), rng.standard_normal((6, 7)),
                rng.standard_normal(6))
        assert len(heap_shifted_solutions(qp)) == 1


def child_digests(shift: int, **env) -> dict[str, list[str]]:
    """:data:`CHILD`'s digests over 20 iterations in a fresh process."""
    done = subprocess.run([sys.executable, "-c", CHILD, "20", str(shift)], capture_output=True,
                          text=True, env={**os.environ, **env}, check=True, timeout=300)
    return json.loads(done.stdout)


def test_the_arm7_posture_hqp_runs_are_bitwise_reproducible_across_processes():
    first = child_digests(0)
    other = child_digests(1, OPENBLAS_NUM_THREADS="1")  # another heap, single-threaded BLAS
    assert sorted(first) == ["classical.hqp.proxsuite", "large_projection.hqp.proxsuite"]
    for label, digests in first.items():
        assert len(set(digests)) == 1, label  # within one process
        assert other[label] == digests, label  # across processes
