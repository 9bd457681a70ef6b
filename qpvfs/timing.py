"""Timing primitives of ``qpvfs bench``: per-call medians as ratios to a calibration call
timed interleaved with them, pinning to one core, and the numeric environment.

The machines the bench runs on swing by 1.5x from minute to minute, so an absolute time
means little: every row is timed in short batches alternating with batches of the
calibration :func:`calibration_call` (``numpy.linalg.svd`` of an 8x6 matrix), and its
``ratio`` is the median per-call time of its batches over the median of the calibration
batches interleaved with them.
"""

from __future__ import annotations

import os
import timeit
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from time import perf_counter

import numpy as np

from qpvfs.validation import check_count, check_positive

__all__ = ["BATCH_S", "CALIBRATION", "ROUNDS", "ROW_BUDGET_S", "SPEED_ENV", "calibration_call", "environment",
           "one_core", "time_call"]

#: Wall time of one batch of calls, s: long enough to swamp the timer (~0.1 µs), short enough
#: that few batches contain a switch to another process (on a loaded 2-core machine, 2 ms
#: batches were hit half the time, and their median swung by 2x; 0.1 ms ones by 5 %).
BATCH_S = 1e-4
#: Batches of a row (and as many of the calibration) per timing, at most.
ROUNDS = 101
#: Wall time of a row's rounds, s, at most: slow calls get fewer rounds (3 at least).
ROW_BUDGET_S = 0.5
#: What every ratio is relative to.
CALIBRATION = "numpy.linalg.svd of an 8x6 matrix (full_matrices=True, numpy's default)"
#: Environment variables that change numpy's or numba's speed, reported with the calibration.
SPEED_ENV = ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMBA_NUM_THREADS", "NUMBA_CACHE_DIR", "QPVFS_KERNELS")


def calibration_call() -> Callable[[], object]:
    """The calibration: one ``numpy.linalg.svd`` of a fixed seeded 8x6 matrix."""
    A = np.random.default_rng(0).standard_normal((8, 6))
    return lambda: np.linalg.svd(A)


def _per_call(timer: timeit.Timer, number: int) -> float:
    return timer.timeit(number) / number


def time_call(fn: Callable[[], object], *, setup: Callable[[], object] | None = None,
              reference: Callable[[], object] | None = None, rounds: int = ROUNDS,
              batch_s: float = BATCH_S, clock: Callable[[], float] = perf_counter) -> dict:
    """Per-call time of ``fn`` interleaved with the calibration ``reference`` (default
    :func:`calibration_call`).

    Each of ``rounds`` rounds (fewer, 3 at least, when they would outlast
    :data:`ROW_BUDGET_S`) runs ``setup()`` (untimed: e.g. a closed loop back to its initial
    state), one batch of ``fn`` and one batch of ``reference``, alternating which goes
    first. A batch lasts about ``batch_s`` s (its call count is fixed beforehand from the
    fastest of three single calls) and follows one untimed call of its function (after a
    row of 10 ms calls, a cold calibration batch was 2x slower).

    Returns ``{"median_us", "p95_us", "n_calls", "svd_us", "ratio"}``: ``fn``'s median and
    95th percentile per call (µs), its timed calls, the calibration's median per call (µs)
    and ``median_us / svd_us``.
    """
    rounds, batch_s = check_count("rounds", rounds, 1), check_positive("batch_s", batch_s)
    reference = calibration_call() if reference is None else reference
    functions = (fn, reference)
    timers = [timeit.Timer(f, timer=clock) for f in functions]
    if setup is not None:
        setup()
    once = [max(min(t.repeat(repeat=3, number=1)), 1e-9) for t in timers]
    numbers = [max(1, int(batch_s / t)) for t in once]
    rounds = min(rounds, max(3, int(ROW_BUDGET_S / sum((n + 1) * t for n, t in zip(numbers, once)))))
    samples: tuple[list[float], list[float]] = ([], [])
    for i in range(rounds):
        if setup is not None:
            setup()
        for j in (0, 1) if i % 2 == 0 else (1, 0):
            functions[j]()  # untimed: the batch starts warm, whatever ran before it
            samples[j].append(_per_call(timers[j], numbers[j]))
    ours, calib = (1e6 * np.array(s) for s in samples)
    median, svd = float(np.median(ours)), float(np.median(calib))
    return {"median_us": median, "p95_us": float(np.percentile(ours, 95)), "n_calls": numbers[0] * rounds,
            "svd_us": svd, "ratio": median / svd}


@contextmanager
def one_core() -> Iterator[int | None]:
    """Pin this process to one of its CPUs for the duration (Linux): the one it runs on
    (where the scheduler put it, so that concurrent benchmarks do not all crowd the first
    CPU), else the lowest allowed; yields the CPU, or None where the OS has no affinity
    call. The previous affinity is restored."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    allowed = os.sched_getaffinity(0)
    cpu = _current_cpu()
    cpu = cpu if cpu in allowed else min(allowed)
    os.sched_setaffinity(0, {cpu})
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, allowed)


def _current_cpu() -> int | None:
    """The CPU this process last ran on (field 39 of /proc/self/stat), or None."""
    try:
        with open("/proc/self/stat") as stat:
            return int(stat.read().rsplit(")", 1)[1].split()[36])
    except (OSError, IndexError, ValueError):
        return None


def environment() -> dict:
    """What the calibration depends on: numpy's version, BLAS/LAPACK and SIMD build
    configuration (``numpy.show_config``), the OpenBLAS core type chosen at run time (when
    numpy's OpenBLAS is found) and the speed-related environment variables."""
    config = np.show_config(mode="dicts")
    build = config.get("Build Dependencies", {})
    return {
        "numpy": np.__version__,
        "blas": {key: build.get(key, {}).get("openblas configuration", build.get(key, {}).get("name"))
                 for key in ("blas", "lapack")},
        "simd": config.get("SIMD Extensions", {}),
        "openblas_runtime": _openblas_runtime(),
        "env": {name: os.environ.get(name) for name in SPEED_ENV},
    }


def _openblas_runtime() -> dict | None:
    """The core type and thread count the loaded OpenBLAS chose (Linux, numpy's wheels), or None."""
    import ctypes

    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.rsplit("/", 1)[-1]}
        numpy_dir = os.path.dirname(os.path.dirname(np.__file__))  # numpy's wheel: site-packages/numpy.libs
        path = min(paths, key=lambda p: (not p.startswith(os.path.join(numpy_dir, "numpy")), p))
        lib = ctypes.CDLL(path)
    except (OSError, ValueError):
        return None
    out = {"library": os.path.basename(path)}
    for key, stem in (("core", "get_corename"), ("threads", "get_num_threads")):
        names = [f"{prefix}_{stem}{suffix}" for prefix in ("scipy_openblas", "openblas") for suffix in ("64_", "")]
        function = next((getattr(lib, name) for name in names if hasattr(lib, name)), None)
        if function is not None:
            function.restype = ctypes.c_char_p if key == "core" else ctypes.c_int
            value = function()
            out[key] = value.decode() if isinstance(value, bytes) else value
    return out
