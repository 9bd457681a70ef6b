"""The compiled fast path: numba kernels, and the switch back to the numpy reference.

The hot loop (observe, activation, interaction matrix, law, log, integrate) runs through
kernels that numba compiles at first use and caches on disk (``cache=True``: next to the
module in ``__pycache__`` when that is writable, else in numba's user-wide cache, or in
``NUMBA_CACHE_DIR`` when set, so a read-only site-packages works). The pure numpy code
they replace stays the reference: ``QPVFS_KERNELS=numpy`` selects it for the process,
:func:`numpy_reference` for a block of code; the kernels are tested equal to it.

Known limit of numba's cache: a cached kernel is invalidated when its own source file
changes, not when a kernel it calls from another file does. An install (pip rewrites every
file) is safe; in a working copy, after editing ``qpvfs/kernels/linalg.py`` alone, delete
``qpvfs/kernels/__pycache__/*.nb[ic]`` (or set ``NUMBA_CACHE_DIR`` to a fresh folder).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from qpvfs.errors import DomainError

__all__ = ["COMPILING_MESSAGE", "KERNELS_ENV", "compiled", "jit", "numpy_reference"]

KERNELS_ENV = "QPVFS_KERNELS"
"""Environment variable choosing the kernels: ``numba`` (default) or ``numpy``."""
_CHOICES = ("numba", "numpy")


def _from_environment() -> bool:
    value = os.environ.get(KERNELS_ENV, "numba").strip().lower() or "numba"
    if value not in _CHOICES:
        raise DomainError(f"{KERNELS_ENV} must be one of {list(_CHOICES)}; got {value!r}")
    return value == "numba"


_state = {"compiled": _from_environment()}


def compiled() -> bool:
    """True when the compiled kernels are in use, False for the numpy reference."""
    return _state["compiled"]


@contextmanager
def numpy_reference() -> Iterator[None]:
    """Run the block on the numpy reference (objects built inside keep that choice)."""
    before, _state["compiled"] = _state["compiled"], False
    try:
        yield
    finally:
        _state["compiled"] = before


#: The line printed on stderr, once per process, when a kernel is compiled rather than
#: loaded from the cache (a first run, or a first run after an upgrade).
COMPILING_MESSAGE = "qpvfs: compiling kernels (first run only; later runs load them from the cache)"


def jit(function: Callable) -> Callable:
    """``numba.njit`` with the on-disk cache, for the kernels of the fast path; the first
    compilation of the process says so on stderr (:data:`COMPILING_MESSAGE`), terminal or not."""
    import numba

    _announce_compilation()
    return numba.njit(cache=True, nogil=True)(function)


def _announce_compilation() -> None:
    """Register, once, the listeners of numba's events: the first compile event (a cache
    miss: a load from the cache is no such event) prints :data:`COMPILING_MESSAGE`, and
    Ctrl-C is held while the compiler lock is (:class:`_HeldInterrupt`)."""
    if _state.get("listener") is not None:
        return
    from numba.core import event

    class FirstCompilation(event.Listener):
        said = False

        def on_start(self, data):
            if not self.said:
                self.said = True
                print(COMPILING_MESSAGE, file=sys.stderr, flush=True)

        def on_end(self, data):
            pass

    _state["listener"] = FirstCompilation()
    event.register("numba:compile", _state["listener"])
    event.register("numba:compiler_lock", _held_interrupt_listener(event.Listener))


def _held_interrupt_listener(base: type):
    """A listener of numba's compiler lock that holds Ctrl-C (SIGINT) while the main thread
    holds the lock, and delivers it once the lock is released. A KeyboardInterrupt raised
    inside numba's compilation can land in one of llvmlite's ctypes callbacks, which swallow
    it and leave a library without its object code: the interrupted call then failed with
    RuntimeError "no compiled object yet". Held, Ctrl-C stops the program right after the
    kernel compiles (a few seconds at most), and the next call works."""

    class HeldInterrupt(base):
        depth, previous, pending = 0, None, False

        def on_start(self, data):
            if threading.current_thread() is not threading.main_thread():
                return
            if self.depth == 0:  # a handler not set from Python (None) cannot be put back: left alone
                self.pending, self.previous = False, signal.getsignal(signal.SIGINT)
                if self.previous is not None:
                    signal.signal(signal.SIGINT, self._hold)
            self.depth += 1

        def on_end(self, data):
            if threading.current_thread() is not threading.main_thread() or self.depth == 0:
                return
            self.depth -= 1
            if self.depth == 0 and self.previous is not None:
                signal.signal(signal.SIGINT, self.previous)
                if self.pending:  # delivered to the handler put back (ignored if it was SIG_IGN)
                    signal.raise_signal(signal.SIGINT)

        def _hold(self, signum, frame):
            self.pending = True

    return HeldInterrupt()
