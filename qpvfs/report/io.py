"""What every report records and how it is written: the environment of its header and
its JSON text. Files are placed and written by :mod:`qpvfs.output` (``inside``,
``staged_folder``, ``write_atomic``)."""

from __future__ import annotations

import json
import os
import platform
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

from qpvfs import __version__

__all__ = ["PACKAGES", "environment", "json_text"]

#: Distributions whose versions a report's header gives (with qpvfs and Python).
PACKAGES = ("numpy", "scipy", "pin", "proxsuite", "osqp", "qpsolvers", "casadi", "matplotlib")


def environment() -> dict:
    """qpvfs and solver versions, date (UTC) and CPU, for a report's header."""
    versions = {"qpvfs": __version__, "python": platform.python_version()}
    for package in PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    return {"versions": versions, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "cpu": _cpu()}


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({os.cpu_count()} cores)"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} ({os.cpu_count()} cores)"


def json_text(document) -> str:
    """``document`` as indented JSON with a final newline; numpy scalars and arrays as numbers and lists."""
    return json.dumps(document, indent=2, default=_json_default) + "\n"


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
