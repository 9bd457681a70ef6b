"""The bundled folders and finding their files by name.

``comparisons/`` holds the comparison files (:mod:`qpvfs.comparison`),
``comparisons/scenarios/`` the scenario files, ``comparisons/sweeps/`` the comparison files
made for ``qpvfs sweep`` alone (``qpvfs report`` does not run them); ``reports/`` (not here) the generated output.
"""

from __future__ import annotations

from pathlib import Path

from qpvfs.scenario.toml import find_toml, read_extended

__all__ = ["COMPARISONS_DIR", "SCENARIOS_DIR", "SWEEPS_DIR", "bundled_scenarios", "find_scenario"]


def _comparisons_dir() -> Path:
    package = Path(__file__).resolve().parents[1]
    installed = package / "comparisons"  # a wheel installs comparisons/ there
    return installed if installed.is_dir() else package.parent / "comparisons"


COMPARISONS_DIR = _comparisons_dir()
"""The bundled comparison files: ``comparisons/`` at the top of the repository (a
checkout) or ``qpvfs/comparisons`` (an installed wheel)."""
SCENARIOS_DIR = COMPARISONS_DIR / "scenarios"
"""The bundled scenario files: ``comparisons/scenarios/``."""
SWEEPS_DIR = COMPARISONS_DIR / "sweeps"
"""The bundled comparison files that only ``qpvfs sweep`` runs: ``comparisons/sweeps/``."""


def find_scenario(name) -> Path:
    """The path of a scenario file: ``name`` itself if it exists, else a bundled one."""
    return find_toml(name, SCENARIOS_DIR, "scenario")


def bundled_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every bundled scenario, sorted by name."""
    return [
        (path.stem, str(read_extended(path).get("description", "")).strip().split("\n", 1)[0])
        for path in sorted(SCENARIOS_DIR.glob("*.toml"))
    ]
