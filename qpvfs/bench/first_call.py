"""Cost of the first call, measured in fresh interpreters: ``import qpvfs``, then one
iteration of every closed-loop case of the bench and two wls commands on proxsuite (which
compile or load the numba kernels and load the solver's extension; the second takes the
compiled path of the kept ProxQP object, whose kernels the first does not reach).

The numba cache lives in a temporary ``NUMBA_CACHE_DIR``: the first interpreter finds it
empty (cold: every kernel compiled), the second finds what the first wrote (warm). The
user's own cache is neither read nor written.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from time import perf_counter

__all__ = ["CHILD", "first_call_bench"]

#: The child interpreter's program: prints {"import_s", "first_calls_s"}.
CHILD = """\
import json, time
t0 = time.perf_counter()
import qpvfs
t1 = time.perf_counter()
from qpvfs.bench.closed_loop import BENCH_CASES
from qpvfs.scenario import load_scenario
from qpvfs.simulate import ClosedLoop
for _, source, label in BENCH_CASES:
    scenario = load_scenario(source) if isinstance(source, str) else source()
    ClosedLoop(scenario, scenario.run(label), iterations=1).step(0)
import numpy as np
from qpvfs.laws import get_law
law = get_law("classical", "wls", "proxsuite")
law.command(np.eye(8, 6), np.ones(8))
law.command(np.eye(8, 6), 2.0 * np.ones(8))
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_calls_s": t2 - t1}))
"""


def _child(env: dict) -> dict:
    start = perf_counter()
    done = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=False)
    wall = perf_counter() - start
    if done.returncode:
        raise RuntimeError(f"the first-call child failed ({done.returncode}): {done.stderr.strip()[-500:]}")
    out = json.loads(done.stdout.strip().splitlines()[-1])
    return {**out, "total_s": out["import_s"] + out["first_calls_s"], "process_s": wall}


def first_call_bench() -> list[dict]:
    """Rows ``"first call, cold cache"`` and ``"first call, warm cache"``: ``import_s``,
    ``first_calls_s``, their sum ``total_s`` (s, measured in the child) and ``process_s``
    (the child's wall time, interpreter start-up included)."""
    with tempfile.TemporaryDirectory(prefix="qpvfs-numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        return [{"name": f"first call, {which} cache", **_child(env)} for which in ("cold", "warm")]
