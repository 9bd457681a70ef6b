"""Where qpvfs writes: output folders, the names of the files in them, atomic writes.

Every file qpvfs writes (run trajectories, reports, figures, index files) is named by
:func:`inside`, so it lies directly in its output folder whatever the name it is given;
run labels, which become file names, are checked earlier by :func:`is_label` (at load
time, naming the TOML key). Files are written to a temporary name and renamed into place
(:func:`write_atomic`, :func:`staged_folder`), so an interrupted run (Ctrl-C) leaves the
previous file or folder intact and no partial one.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from qpvfs.errors import DomainError

__all__ = [
    "LABEL_MAX_LENGTH", "LABEL_PATTERN", "LABEL_RULE",
    "inside", "is_label", "out_folder", "staged_folder", "write_atomic",
]

LABEL_MAX_LENGTH = 100
"""Longest run label (characters); a label is a file name, ``<label>.npz``."""
LABEL_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+=-]*")
"""A run label: ASCII letters, digits and ``_ . + = -``, not starting with ``.``, ``+``,
``=`` or ``-``, and without ``..``: a file name on every system, never a path."""
LABEL_RULE = (f"a run label of 1 to {LABEL_MAX_LENGTH} characters among letters, digits and _ . + = - "
              "(not starting with . + = -, no '..'), used as a file name")


def is_label(value) -> bool:
    """True for a string following :data:`LABEL_PATTERN`, :data:`LABEL_MAX_LENGTH` at most."""
    return (isinstance(value, str) and len(value) <= LABEL_MAX_LENGTH
            and LABEL_PATTERN.fullmatch(value) is not None and ".." not in value)


def inside(folder, name: str) -> Path:
    """``folder / name``, with ``name`` one file name (no separator, NUL, ``.`` or ``..``),
    so the path lies directly in ``folder``; else :class:`DomainError`."""
    if (not isinstance(name, str) or name in ("", ".", "..")
            or any(c in name for c in ("/", "\\", "\0"))):
        raise DomainError(f"file name {name!r} in {folder}: expected one file name "
                          "(no '/', '\\', NUL, and not '.' or '..')")
    return Path(folder) / name


def out_folder(folder, name: str = "out") -> Path:
    """``folder``, created if missing and checked writable before any work is done; a file
    in its place or a folder that cannot be created or written to is a :class:`DomainError`
    naming the argument ``name``."""
    path = Path(folder)
    if path.exists() and not path.is_dir():
        raise DomainError(f"{name} {str(path)!r}: expected a folder; found a file")
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as err:
        raise DomainError(f"{name} {str(path)!r}: cannot create or write to this folder "
                          f"({err.strerror or err})") from None
    return path


def write_atomic(path: Path, write: Callable[[IO[bytes]], None] | str) -> Path:
    """Write ``path`` through a temporary file renamed into place: ``write`` is the text
    (UTF-8) or a function given the open binary file. The temporary file is removed if the
    write fails or is interrupted."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as file:
            if isinstance(write, str):
                file.write(write.encode())
            else:
                write(file)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@contextmanager
def staged_folder(final: Path) -> Iterator[Path]:
    """A staging folder that replaces ``final`` on success; on failure ``final`` is untouched."""
    final.parent.mkdir(parents=True, exist_ok=True)
    staging, old = final.with_name(f".{final.name}.partial"), final.with_name(f".{final.name}.old")
    for leftover in (staging, old):
        shutil.rmtree(leftover, ignore_errors=True)
    staging.mkdir()
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if final.exists():
        final.rename(old)
    staging.rename(final)
    shutil.rmtree(old, ignore_errors=True)
