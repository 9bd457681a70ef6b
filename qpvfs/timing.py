"""Timing primitives of ``qpvfs bench``: per-call medians and pinning to one core."""

from __future__ import annotations

import os
import timeit
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np

__all__ = ["BATCH_S", "one_core", "time_call"]

#: Wall time of one batch of calls, s: long enough to swamp the timer, short enough to repeat.
BATCH_S = 2e-3


def time_call(fn: Callable[[], object], repeats: int = 15, batch_s: float = BATCH_S) -> dict:
    """Median and 95th percentile of the per-call time of ``fn``, in µs, and the number of
    timed calls: ``{"median_us", "p95_us", "n_calls"}``."""
    timer = timeit.Timer(fn)
    once = min(timer.repeat(repeat=3, number=1))
    number = max(1, int(batch_s / max(once, 1e-9)))
    if once > 0.05:  # calls slower than 50 ms: fewer samples
        repeats = 3
    per_call = np.array(timer.repeat(repeat=repeats, number=number)) / number * 1e6
    return {
        "median_us": float(np.median(per_call)),
        "p95_us": float(np.percentile(per_call, 95)),
        "n_calls": number * repeats,
    }


@contextmanager
def one_core() -> Iterator[int | None]:
    """Pin this process to one of its CPUs for the duration (Linux); yields the CPU, or
    None where the OS has no affinity call. The previous affinity is restored."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    allowed = os.sched_getaffinity(0)
    cpu = min(allowed)
    os.sched_setaffinity(0, {cpu})
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, allowed)
