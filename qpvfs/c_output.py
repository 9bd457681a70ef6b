"""What C and C++ libraries write straight to a file descriptor, kept off the terminal.

Some solver and parser libraries print diagnostics on file descriptors 1 or 2 themselves
(urdfdom on a bad URDF, qpOASES its banner), below Python's ``sys.stdout`` and
``sys.stderr``; redirecting those objects does not catch them. :func:`captured_fd`
points the descriptor at a temporary file for the duration of a block and keeps the text.
"""

from __future__ import annotations

import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

__all__ = ["Captured", "captured_fd"]

_LIBC = ctypes.CDLL(None)


@dataclass
class Captured:
    """The text written on the descriptor inside the block (set when the block ends)."""

    text: str = ""


@contextmanager
def captured_fd(fd: int = 2) -> Iterator[Captured]:
    """Redirect file descriptor ``fd`` (1: stdout, 2: stderr) to a temporary file inside
    the block; yields a :class:`Captured` whose ``text`` holds what was written, even if
    the block raises. Python's and C's buffers are flushed on both sides. The redirection
    is process-wide: what other threads write on ``fd`` meanwhile is captured too."""
    captured = Captured()
    stream = {1: sys.stdout, 2: sys.stderr}.get(fd)
    if stream is not None:
        stream.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as sink:
        try:
            os.dup2(sink.fileno(), fd)
            yield captured
        finally:
            if stream is not None:
                stream.flush()
            _LIBC.fflush(None)  # C stdio buffers (stdout is fully buffered once redirected)
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            captured.text = sink.read().decode("utf-8", "replace")
